"""Property: every scenario config, drawn across (and a little beyond) every key's allowed range, either runs with
every controller or is refused in one ``comocavs: error:`` line for a reason the user can act on; never a
traceback.

The draws are reproducible (the ``ci`` profile, derandomized); ``HYPOTHESIS_PROFILE=explore`` draws 200 new ones.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, event, example, settings
from hypothesis import given as given_examples
from hypothesis import strategies as st

from comocavs_sumo.base.config import ScenarioConfig, from_dict
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.cli.main import main
from comocavs_sumo.evaluation.registry import CONTROLLERS

pytestmark = pytest.mark.sumo  # every example runs SUMO

settings.register_profile(
    "ci",
    max_examples=40,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("explore", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

STEPS = 30
LEARNED = {"cdgmp", "expert", "monolithic"}
"""Controllers with a trained policy, which refuse a time step or vehicle they were not trained for."""
REFUSALS = {
    "any": (r"do not fit on the ring", r"n_cavs = 0: there is no CAV", r"n_cavs \+ n_slow = 0 is out of range"),
    "learned": (r"was trained for another time step or vehicle",),
}
"""The one-line refusals a valid config may get: too many vehicles for the ring, no CAV to drive (or no vehicle at
all, with the expert's default of no slow vehicles), and (learned controllers) a time step or vehicle outside the
policy's contract."""


def _number(low: float, high: float) -> st.SearchStrategy:
    return st.floats(low, high, allow_nan=False).map(lambda x: round(x, 4))


def _or_null(strategy: st.SearchStrategy) -> st.SearchStrategy:
    return st.one_of(st.none(), strategy)


POSITIVE_BAD = (0.0, -0.5)
"""Out-of-range values of a key that must be > 0."""
# Per key: (a strategy over its allowed range, values outside it). Each example leaves about half the keys at their
# defaults, draws the others in range, and breaks at most one key; cross-key rules (lf + lr <= length, v_min <
# v_max, slow vehicles slower than CAVs, ...) are broken now and then by the draws themselves.
KEYS: dict[str, tuple[st.SearchStrategy, tuple[Any, ...]]] = {
    "n_cavs": (st.integers(1, 16), (0, -1)),
    "n_slow": (st.integers(0, 8), (-1,)),
    "dt": (_number(0.02, 1.0), (0.0, 1.5)),
    "seed": (st.integers(0, 10_000), (-3,)),
    "cav.length": (_number(0.15, 0.3), POSITIVE_BAD),
    "cav.width": (_number(0.07, 0.149), (0.0, 0.2)),
    "cav.lf": (_number(0.04, 0.075), POSITIVE_BAD),
    "cav.lr": (_number(0.04, 0.075), POSITIVE_BAD),
    "cav.v_min": (_number(0.0, 0.3), (-0.1,)),
    "cav.v_max": (_number(0.7, 1.5), POSITIVE_BAD),
    "cav.steer_max": (_number(0.2, 1.5), (0.0, 1.6)),
    "cav.accel_limit": (_or_null(_number(0.5, 10.0)), POSITIVE_BAD),
    "cav.steer_rate_limit": (_or_null(_number(0.5, 5.0)), POSITIVE_BAD),
    "slow.speed_min": (_number(0.05, 0.3), (0.0,)),
    "slow.speed_max": (_number(0.3, 0.65), (0.01, 2.0)),
    "slow.length": (_number(0.15, 0.3), POSITIVE_BAD),
    "slow.width": (_number(0.07, 0.149), (0.0, 0.2)),
    "slow.accel": (_number(0.1, 3.0), POSITIVE_BAD),
    "slow.decel": (_number(0.1, 4.0), POSITIVE_BAD),
    "slow.emergency_decel": (_number(0.1, 8.0), POSITIVE_BAD),
    "slow.min_gap": (_number(0.0, 0.3), (-0.05,)),
    "slow.tau": (_number(0.1, 2.0), POSITIVE_BAD),
    "slow.side_by_side_gap": (_number(0.0, 1.5), (-0.1,)),
    "spawn.min_gap": (_number(0.0, 0.5), (-0.05,)),
    "spawn.max_offset_error": (_number(0.0, 0.075), (0.09, -0.01)),
    "spawn.max_heading_error": (_number(0.0, 0.785), (0.9, -0.1)),
    "spawn.initial_speed": (_number(0.0, 0.6), (-0.1, 2.0)),
    "sumo.lateral_resolution": (_or_null(_number(0.005, 0.15)), (0.0, 0.2)),
    "sumo.sumo_collision_check": (st.booleans(), ("yes please",)),
    "sumo.move_match_radius": (_number(1.0, 10.0), (0.5, 12.0)),
    "sumo_driver.accel": (_number(0.1, 4.0), POSITIVE_BAD),
    "sumo_driver.decel": (_number(0.1, 5.0), POSITIVE_BAD),
    "sumo_driver.emergency_decel": (_number(0.1, 9.0), POSITIVE_BAD),
    "sumo_driver.tau": (_number(0.1, 2.0), POSITIVE_BAD),
    "sumo_driver.min_gap": (_number(0.0, 0.3), (-0.05,)),
    "sumo_driver.max_speed_lat": (_number(0.05, 1.0), POSITIVE_BAD),
    "sumo_driver.lane_change_duration": (_number(0.1, 3.0), POSITIVE_BAD),
    "sumo_driver.sl2015_lateral_resolution": (_number(0.005, 0.15), (0.0, 0.2)),
}


@st.composite
def scenario_yaml(draw: st.DrawFn) -> dict[str, Any]:
    """A scenario YAML mapping: each key set (in range) or left out, and at most one key out of its range."""
    broken = draw(st.sampled_from(list(KEYS))) if draw(st.integers(0, 2)) == 0 else None  # a third are broken
    data: dict[str, Any] = {}
    for key, (allowed, bad) in KEYS.items():
        if key == broken:
            value = draw(st.sampled_from(bad))
        elif draw(st.booleans()):
            value = draw(allowed)
        else:
            continue
        section, _, name = key.rpartition(".")
        (data.setdefault(section, {}) if section else data)[name] = value
    v_min = data.get("cav", {}).get("v_min", 0.0)
    if broken not in ("cav.v_min", "spawn.initial_speed") and v_min > data.get("spawn", {}).get("initial_speed", 0.0):
        data.setdefault("spawn", {})["initial_speed"] = v_min  # the one cross-key rule most draws would break
    return data


def _comocavs(*argv: str) -> tuple[int, str]:
    """``comocavs ARGV`` in this process (one SUMO at a time: every run closes its own); (exit status, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(list(argv))
    return rc, err.getvalue()


def _controller_args(name: str) -> list[str]:
    return ["--lane", "0"] if name == "expert" else []


@pytest.mark.long
@given_examples(data=scenario_yaml())
@example(data={})  # the default scenario
@example(data={"dt": 0.0})  # invalid: refused by the config check
@example(data={"slow": {"speed_min": 0.5, "speed_max": 0.6}})  # background nearly as fast as the CAVs
@example(data={"dt": 0.2, "n_cavs": 12, "n_slow": 8})  # learned policies refuse the time step; the others run
@example(data={"n_cavs": 11, "dt": 0.8438, "spawn": {"min_gap": 0.0}})  # a SUMO-driven CAV re-spawned at a junction
def test_every_drawn_scenario_runs_with_every_controller_or_is_refused_in_one_line(data):
    try:
        from_dict(ScenarioConfig, data)
        valid = True
        event("valid")
    except ConfigError as exc:
        valid = False
        assert "\n" not in str(exc)
        event(f"invalid: {str(exc).split(' ', 1)[0]}")
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "scenario.yaml"
        config.write_text(yaml.safe_dump(data))
        for name in CONTROLLERS:
            argv = ["evaluate", "--controller", name, *_controller_args(name), "--config", str(config)]
            rc, err = _comocavs(*argv, "--seeds", "0", "--steps", str(STEPS), "--no-progress")
            lines = err.strip().splitlines()
            if rc == 0:
                assert valid, f"{name} ran an invalid config: {data}"
                continue
            assert rc == 2 and len(lines) == 1 and lines[0].startswith("comocavs: error: "), (name, data, err)
            if valid:
                allowed = REFUSALS["any"] + (REFUSALS["learned"] if name in LEARNED else ())
                assert any(re.search(p, lines[0]) for p in allowed), f"{name} refused a valid config {data}: {err}"
                if re.search(REFUSALS["learned"][0], lines[0]):
                    # Asked to, the policy runs outside its contract too (without a traceback).
                    rc, err = _comocavs(
                        *argv, "--allow-mismatch", "--seeds", "0", "--steps", str(STEPS), "--no-progress"
                    )
                    assert rc == 0, (name, data, err)
            assert not list(Path(tmp).glob("*.json")), "nothing is written on a refusal"
