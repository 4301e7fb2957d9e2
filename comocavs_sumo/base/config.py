"""Typed scenario configuration (lab metres, seconds, radians), loadable from YAML.

Every number a scenario needs lives here with its default; YAML files override any subset.
Validation names the bad key, its value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.paths import SCENARIO_DIR


@dataclass(frozen=True)
class VehicleParams:
    """CPM Lab vehicle (SigmaRL defaults) and the limits of the CAV kinematic bicycle model."""

    length: float = 0.22
    width: float = 0.107
    lf: float = 0.075
    """Centre of gravity to front axle (m)."""
    lr: float = 0.075
    """Centre of gravity to rear axle (m)."""
    v_min: float = 0.0
    v_max: float = 1.0
    steer_max: float = math.radians(31.0)
    """Steering command range is [-steer_max, +steer_max] (rad)."""
    accel_limit: float | None = 5.0
    """|dv/dt| limit (m/s^2) between speed commands; null disables it."""
    steer_rate_limit: float | None = math.pi / 2.0
    """|d delta/dt| limit (rad/s); null disables it."""


@dataclass(frozen=True)
class SlowTrafficParams:
    """Background vehicles driven by SUMO with lane discipline."""

    speed_min: float = 0.2
    speed_max: float = 0.4
    length: float = 0.22
    width: float = 0.107
    accel: float = 0.5
    decel: float = 1.0
    emergency_decel: float = 5.0
    min_gap: float = 0.05
    """Standstill bumper gap SUMO's car-following keeps (m)."""
    tau: float = 1.0
    """SUMO car-following headway (s)."""
    side_by_side_gap: float = 1.0
    """At the start, slow vehicles on different lanes are at least this far apart along the ring (m)."""


@dataclass(frozen=True)
class SpawnParams:
    """How vehicles are placed at reset and re-spawn."""

    min_gap: float = 0.25
    """Smallest bumper-to-bumper gap to any vehicle in the same lane at spawn (m)."""
    max_offset_error: float = 0.0
    """CAVs start up to this far (m) from their lane centre line."""
    max_heading_error: float = 0.0
    """CAVs start with up to this heading error (rad) from the lane direction."""
    initial_speed: float = 0.0
    """CAV speed at spawn (m/s)."""


@dataclass(frozen=True)
class SumoParams:
    """Options of the SUMO simulation itself."""

    lateral_resolution: float | None = None
    """Sublane resolution (lab m). null (default) turns SUMO's sublane model off: about 1.6x faster
    steps; SUMO then places each vehicle on the lane of its centre, and its own collision check
    (a cross-check only) misses cross-lane contacts. 0.05 turns it on (SL2015 needs it)."""
    sumo_collision_check: bool = True
    """Ask SUMO for its own collision reports (cross-check only; the project's count is its own)."""
    move_match_radius: float = 2.0
    """Radius (lab m) in which moveToXY looks for the lane under a moved CAV. SUMO's default, 100 SUMO m
    (10 lab m), takes in the whole ring; 2 m makes a call about 30 % cheaper (measured 26 us instead of
    38 us) and chose the same SUMO lanes in 8 test runs of 1,500 steps. Below about 1 m SUMO's lane
    scoring changes (it normalises distances over the lanes it finds) and moved CAVs can get other lanes."""
    partial_lanes: bool = True
    """Register a moved CAV in every lane its turned box reaches into, as SUMO registers its own lane changers
    (a shadow lane: SUMO's vehicles in that lane follow it), in both phases of a lane change. false: SUMO sees a
    moved CAV only in the lane of its front bumper (a vehicle behind loses a merging CAV as soon as its front is
    across). See :meth:`comocavs_sumo.sim.sumo_sim.SumoSimulation.move`; up to ``dt`` = 0.2 s (SUMO crashed with
    it at longer steps; ``PARTIAL_LANES_MAX_DT`` there)."""


@dataclass(frozen=True)
class SumoDriverParams:
    """How SUMO drives the CAVs in the ``sumo-lc2013`` / ``sumo-sl2015`` baselines (lab units).

    Car following is SUMO's Krauss model (sigma 0) with the same speed limit (``cav.v_max``) and
    dimensions as the bicycle-model CAVs, and headway and gaps like the ``rule`` driver's IDM; the
    lane-change model's own parameters stay at SUMO's defaults.
    """

    accel: float = 1.5
    decel: float = 2.0
    emergency_decel: float = 5.0
    tau: float = 0.5
    """Car-following headway (s)."""
    min_gap: float = 0.10
    """Standstill bumper gap (m)."""
    max_speed_lat: float = 0.2
    """Largest lateral speed while changing lanes (m/s; SL2015)."""
    lane_change_duration: float = 0.75
    """Time a LC2013 lane change takes (s); SUMO's default (0) would jump across in one step. (LC2013 runs
    without the sublane model whatever ``sumo.lateral_resolution`` says: SUMO does not combine them.)"""
    sl2015_lateral_resolution: float = 0.05
    """Sublane resolution used for SL2015 when ``sumo.lateral_resolution`` is null (m)."""
    lc_speed_gain: float | None = None
    """The lane-change model's own parameters (SUMO's ``lcSpeedGain``, ``lcAssertive``, ``lcCooperative``,
    ``lcSpeedGainLookahead``); null keeps SUMO's default. ``sumo-lc2013-tuned`` sets them."""
    lc_assertive: float | None = None
    lc_cooperative: float | None = None
    lc_speed_gain_lookahead: float | None = None
    """s."""

    def lane_change_parameters(self) -> dict[str, float]:
        """The lane-change model's parameters that are set, by SUMO's names."""
        given = {
            "lcSpeedGain": self.lc_speed_gain,
            "lcAssertive": self.lc_assertive,
            "lcCooperative": self.lc_cooperative,
            "lcSpeedGainLookahead": self.lc_speed_gain_lookahead,
        }
        return {name: value for name, value in given.items() if value is not None}


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that fixes a scenario; ``seed`` fixes positions, lanes and speeds of all vehicles."""

    n_cavs: int = 6
    n_slow: int = 3
    dt: float = 0.1
    seed: int = 0
    cav: VehicleParams = field(default_factory=VehicleParams)
    slow: SlowTrafficParams = field(default_factory=SlowTrafficParams)
    spawn: SpawnParams = field(default_factory=SpawnParams)
    sumo: SumoParams = field(default_factory=SumoParams)
    sumo_driver: SumoDriverParams = field(default_factory=SumoDriverParams)

    def __post_init__(self) -> None:
        validate_scenario(self)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> ScenarioConfig:
        return dataclasses.replace(self, **changes)


def _require(ok: bool, name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{name} = {value!r} is out of range; allowed: {allowed}")


MAX_SEED = 2**32 - 1
"""The largest training seed: numpy's and SB3's seeding take 0 to 2**32 - 1."""


def check_count(name: str, value: int, low: int, high: int | None = None, why: str = "") -> None:
    """Raise unless ``low <= value`` (``<= high``): a count of a config, named as the YAML writes it. Counts have an
    upper bound where a larger one cannot run (it would not fit in memory or would spawn a process per unit); ``why``
    says which."""
    if low <= value and (high is None or value <= high):
        return
    allowed = f"an integer >= {low}" if high is None else f"an integer from {low} to {high:,}"
    raise ConfigError(f"{name} = {value} is out of range; allowed: {allowed}{f' ({why})' if why else ''}")


def validate_scenario(cfg: ScenarioConfig) -> None:
    """Range checks that do not need the track; capacity is checked against the ring at placement."""
    _require(cfg.n_cavs >= 0, "n_cavs", cfg.n_cavs, "an integer >= 0")
    _require(cfg.n_slow >= 0, "n_slow", cfg.n_slow, "an integer >= 0")
    _require(cfg.n_cavs + cfg.n_slow >= 1, "n_cavs + n_slow", cfg.n_cavs + cfg.n_slow, "at least 1 vehicle")
    _require(0.0 < cfg.dt <= 1.0, "dt", cfg.dt, "0 < dt <= 1.0 seconds")
    _require(cfg.seed >= 0, "seed", cfg.seed, "an integer >= 0")
    c = cfg.cav
    for name in ("length", "width", "lf", "lr", "v_max", "steer_max"):
        _require(getattr(c, name) > 0.0, f"cav.{name}", getattr(c, name), "> 0")
    _require(c.lf + c.lr <= c.length, "cav.lf + cav.lr", c.lf + c.lr, f"<= cav.length ({c.length})")
    _require(0.0 <= c.v_min < c.v_max, "cav.v_min", c.v_min, f"0 <= v_min < v_max ({c.v_max})")
    _require(c.steer_max < math.pi / 2.0, "cav.steer_max", c.steer_max, "< pi/2 rad")
    _require(c.width < 0.15, "cav.width", c.width, "< 0.15 m (the lane width)")
    for name in ("accel_limit", "steer_rate_limit"):
        value = getattr(c, name)
        _require(value is None or value > 0.0, f"cav.{name}", value, "> 0, or null to disable")
    s = cfg.slow
    _require(
        0.0 < s.speed_min <= s.speed_max, "slow.speed_min", s.speed_min, f"0 < speed_min <= speed_max ({s.speed_max})"
    )
    _require(
        s.speed_max < c.v_max,
        "slow.speed_max",
        s.speed_max,
        f"< cav.v_max ({c.v_max}): slow vehicles are slower than CAVs",
    )
    for name in ("length", "width", "accel", "decel", "emergency_decel", "tau"):
        _require(getattr(s, name) > 0.0, f"slow.{name}", getattr(s, name), "> 0")
    _require(s.width < 0.15, "slow.width", s.width, "< 0.15 m (the lane width)")
    _require(s.min_gap >= 0.0, "slow.min_gap", s.min_gap, ">= 0")
    _require(s.side_by_side_gap >= 0.0, "slow.side_by_side_gap", s.side_by_side_gap, ">= 0")
    p = cfg.spawn
    _require(p.min_gap >= 0.0, "spawn.min_gap", p.min_gap, ">= 0")
    _require(
        0.0 <= p.max_offset_error <= 0.075, "spawn.max_offset_error", p.max_offset_error, "0 to 0.075 m (half a lane)"
    )
    _require(0.0 <= p.max_heading_error <= math.pi / 4, "spawn.max_heading_error", p.max_heading_error, "0 to pi/4 rad")
    _require(
        c.v_min <= p.initial_speed <= c.v_max,
        "spawn.initial_speed",
        p.initial_speed,
        f"cav.v_min..cav.v_max ({c.v_min}..{c.v_max})",
    )
    r = cfg.sumo.lateral_resolution
    _require(r is None or 0.005 <= r <= 0.15, "sumo.lateral_resolution", r, "0.005 to 0.15 m, or null")
    _require(
        1.0 <= cfg.sumo.move_match_radius <= 10.0, "sumo.move_match_radius", cfg.sumo.move_match_radius, "1 to 10 m"
    )
    d = cfg.sumo_driver
    for name in ("accel", "decel", "emergency_decel", "tau", "max_speed_lat", "lane_change_duration"):
        _require(getattr(d, name) > 0.0, f"sumo_driver.{name}", getattr(d, name), "> 0")
    _require(d.min_gap >= 0.0, "sumo_driver.min_gap", d.min_gap, ">= 0")
    r = d.sl2015_lateral_resolution
    _require(0.005 <= r <= 0.15, "sumo_driver.sl2015_lateral_resolution", r, "0.005 to 0.15 m")
    for name, low, allowed in (
        ("lc_speed_gain", 0.0, ">= 0, or null (SUMO's default)"),
        ("lc_speed_gain_lookahead", 0.0, ">= 0 s, or null (SUMO's default)"),
        ("lc_assertive", 1e-9, "> 0, or null (SUMO's default)"),
    ):
        value = getattr(d, name)
        _require(value is None or value >= low, f"sumo_driver.{name}", value, allowed)
    c = d.lc_cooperative
    _require(c is None or 0.0 <= c <= 1.0, "sumo_driver.lc_cooperative", c, "0 to 1, or null (SUMO's default)")


def _coerce_tuple(value: Any, args: tuple[Any, ...], name: str) -> tuple[Any, ...]:
    """A YAML list as ``tuple[A, B]`` (that many values, e.g. a range) or ``tuple[X, ...]`` (any number of X, e.g. layer
    widths)."""
    if Ellipsis in args:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name} = {value!r} is not a list")
        return tuple(_coerce(v, args[0], f"{name}[{i}]") for i, v in enumerate(value))
    if not isinstance(value, (list, tuple)) or len(value) != len(args):
        raise ConfigError(f"{name} = {value!r} is not a list of {len(args)} values")
    return tuple(_coerce(v, a, f"{name}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))


def _coerce(value: Any, annotation: Any, name: str) -> Any:
    """Convert a YAML value to the annotated type, or raise ConfigError naming the key."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(annotation)
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(value, inner, name)
    if dataclasses.is_dataclass(annotation):
        return from_dict(annotation, value, prefix=f"{name}.")
    if origin is tuple:
        return _coerce_tuple(value, typing.get_args(annotation), name)
    if annotation is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{name} = {value!r} is not a boolean; allowed: true or false")
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} = {value!r} is not an integer")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{name} = {value!r} is not a finite number")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r} is not a string")
        return value
    return value


def from_dict(cls: type, data: Any, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a (nested) mapping; unknown keys and wrong types are ConfigErrors."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{prefix.rstrip('.') or 'config'} must be a mapping of keys to values, got {type(data).__name__}"
        )
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown config key {prefix}{unknown[0]}; allowed keys: {', '.join(prefix + n for n in names)}"
        )
    kwargs = {k: _coerce(v, hints[k], prefix + k) for k, v in data.items()}
    return cls(**kwargs)


class _DuplicateKey(yaml.YAMLError):
    pass


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the last silently: a user who
    wrote ``dt`` twice meant one of them)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if not isinstance(key, typing.Hashable):
                continue  # PyYAML's own construction refuses it, in its words
            if key in seen:
                raise _DuplicateKey(f"key {key!r} is given twice (line {key_node.start_mark.line + 1})")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


MAX_NESTING = 64
"""The deepest a config's mappings and lists may nest (the project's need 4; Python's recursion limit is ~1,000)."""


def _depth(node: yaml.Node) -> int:
    """The nesting depth of a composed YAML node, iteratively (a recursive walk is what a deep file would break)."""
    deepest, stack = 0, [(node, 1)]
    while stack:
        current, depth = stack.pop()
        deepest = max(deepest, depth)
        if isinstance(current, yaml.SequenceNode):
            stack.extend((child, depth + 1) for child in current.value)
        elif isinstance(current, yaml.MappingNode):
            stack.extend((child, depth + 1) for pair in current.value for child in pair)
    return deepest


def _too_deep(path: Path) -> ConfigError:
    return ConfigError(f"config file {path} nests deeper than {MAX_NESTING} levels; allowed: a config's keys")


def load_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping; missing, unreadable, malformed or too deeply nested files and keys given twice are
    ConfigErrors."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        text = path.read_text()
        loader = _StrictLoader(text)
        try:
            node = loader.get_single_node()
            if node is not None and _depth(node) > MAX_NESTING:
                raise _too_deep(path)
            data = None if node is None else loader.construct_document(node)
        finally:
            loader.dispose()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} cannot be read: {exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path} is not valid YAML: {str(exc).splitlines()[0]}") from None
    except RecursionError:  # the composer itself recurses over nesting
        raise _too_deep(path) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping of keys to values, got {type(data).__name__}")
    return data


def load_preset_data(path: Path, preset: str | None = None) -> dict[str, Any]:
    """A training YAML's mapping, with one of its named presets (under ``presets:``) merged over the top level."""
    data = dict(load_yaml(path))
    presets = data.pop("presets", {}) or {}
    if not isinstance(presets, dict):
        raise ConfigError(
            f"presets in {path} must be a mapping of preset names to settings, got {type(presets).__name__}"
        )
    if preset is not None:
        if not isinstance(preset, str) or preset not in presets:
            allowed = ", ".join(sorted(map(str, presets))) or "(none)"
            raise ConfigError(f"preset {preset!r} is not in {path}; allowed: {allowed}")
        if not isinstance(presets[preset], dict):
            raise ConfigError(
                f"preset {preset!r} in {path} must be a mapping of keys to values, got {type(presets[preset]).__name__}"
            )
        data = deep_merge(data, presets[preset])
    return data


def load_training_config(cls: type, path: Path | None, preset: str | None = None) -> Any:
    """Read the YAML (optionally a named preset under ``presets:``, merged over the top level) as ``cls``."""
    if path is None:
        if preset is not None:
            raise ConfigError(f"preset {preset!r} needs a --config file that defines it")
        return cls()
    return from_dict(cls, load_preset_data(path, preset))


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over``'s keys; a dict in both is merged key by key (how presets and overrides apply)."""
    merged = dict(base)
    for key, value in (over or {}).items():
        merged[key] = (
            deep_merge(merged[key], value) if isinstance(value, dict) and isinstance(merged.get(key), dict) else value
        )
    return merged


def scenario_names(directory: Path = SCENARIO_DIR) -> list[str]:
    """The named scenarios (``<name>.yaml`` in ``directory``), sorted."""
    return sorted(p.stem for p in Path(directory).glob("*.yaml"))


SCENARIO_SUFFIXES = (".yaml", ".yml")


def scenario_path(scenario: str, directory: Path = SCENARIO_DIR) -> Path:
    """The file of a named scenario, or ``scenario`` itself where it is a scenario YAML of one's own (a path ending
    in .yaml or .yml); an unknown name or a missing file is a ConfigError saying what is allowed."""
    if scenario.endswith(SCENARIO_SUFFIXES):
        path = Path(scenario)
        if not path.is_file():
            raise ConfigError(f"scenario file {scenario} does not exist; allowed: a named scenario or a scenario YAML")
        return path
    path = Path(directory) / f"{scenario}.yaml"
    if not path.is_file():
        raise ConfigError(
            f"unknown scenario {scenario!r}; allowed: {', '.join(scenario_names(directory))}, or a scenario YAML "
            "(a path ending in .yaml)"
        )
    return path


def scenario_label(scenario: str) -> str:
    """How results name a scenario: its name, or its YAML file's name without the suffix."""
    return Path(scenario).stem if scenario.endswith(SCENARIO_SUFFIXES) else scenario


def load_scenario(path: Path | None = None, **overrides: Any) -> ScenarioConfig:
    """Scenario from an optional YAML file (key ``scenario`` or the top level), then CLI overrides."""
    data: dict[str, Any] = {}
    if path is not None:
        raw = load_yaml(path)
        section = raw.get("scenario", raw)
        if not isinstance(section, dict):
            raise ConfigError(f"scenario in {path} must be a mapping of keys to values, got {type(section).__name__}")
        data = dict(section)
    data.update({k: v for k, v in overrides.items() if v is not None})
    return from_dict(ScenarioConfig, data)
