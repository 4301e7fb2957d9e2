"""Property: config files no one wrote. Scenario, training and imitation YAMLs, drawn valid and broken (wrong types,
NaN and infinity, huge counts, unknown keys, deep nesting, lists where mappings belong, empty, binary and malformed
files), each run through the command that reads it: every draw either runs (a short evaluation, training or imitation
run that writes its outputs) or ends in one ``comocavs: error:`` line with exit status 2 and nothing written. Sweep
grids, drawn the same way, are read whole or refused in one line.

The draws start from a tiny valid config of each kind and break it where they land (one to three changes); the fast
tier draws a dozen of each kind (40 grids), the long tier 350 of each (1,000 grids). Reproducible (derandomized).
"""

from __future__ import annotations

import contextlib
import copy
import datetime
import io
import math
import tempfile
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.paths import DATA_ROOT
from comocavs_sumo.cli.main import main
from comocavs_sumo.learning.sweep import load_grid

pytestmark = pytest.mark.sumo  # the valid draws run SUMO

BASES: dict[str, dict[str, Any]] = {
    "scenario": {"scenario": {"n_cavs": 2, "n_slow": 1, "dt": 0.1, "cav": {"v_max": 1.0}, "slow": {"speed_max": 0.4}}},
    "training": {
        "seed": 3,
        "ppo": {
            "n_iters": 1,
            "frames_per_batch": 32,
            "num_epochs": 1,
            "minibatch_size": 32,
            "n_workers": 0,
            "checkpoint_every": 1,
            "net_arch": [8],
            "lr": 1.0e-4,
        },
        "env": {"max_steps": 20, "scenario": {"n_cavs": 2, "n_slow": 1}},
    },
    "imitation": {
        "seed": 1,
        "rounds": 1,
        "episodes_per_round": 1,
        "episode_steps": 20,
        "n_workers": 1,
        "teacher_share_decay": 0.5,
        "traffic": {"n_cavs": [2, 3], "n_slow": [0, 1], "slow_speed": [0.2, 0.4]},
        "fit": {"epochs": 1, "batch_size": 64},
    },
}
"""A tiny valid config of each kind (each runs in seconds), which the draws change."""


def _argv(kind: str, config: Path, out: Path) -> list[str]:
    """The command that reads a config of ``kind``, writing only under ``out``."""
    if kind == "scenario":
        run = ["evaluate", "--controller", "rule", "--seeds", "0", "--steps", "5", "--json", str(out / "r.json")]
    elif kind == "training":
        run = ["train-expert", "--lane", "0", "--total-steps", "32", "--out", str(out / "run")]
    else:
        run = ["imitate", "--out", str(out / "run")]
    return [*run, "--config", str(config), "--no-progress"]


def _wrote(kind: str, out: Path) -> bool:
    """Whether a run's outputs are there: the evaluation's JSON, the training's or the imitation's policies."""
    if kind == "scenario":
        return (out / "r.json").is_file()
    if kind == "training":
        return (out / "run" / "model.zip").is_file()
    return (out / "run" / "expert_lane0" / "model.zip").is_file() and any((out / "run").glob("gate_*/model.zip"))


def _deep(depth: int) -> Any:
    value: Any = 1
    for i in range(depth):
        value = [value] if i % 2 else {"k": value}
    return value


JUNK: tuple[Any, ...] = (
    None, True, False, "", "text", "transformer", -1, 0, 1, 0.5, -0.0, 10**12, 10**30, 1e308, math.nan, math.inf,
    -math.inf, [], [[1, 2], [3]], [1.5, "a"], {}, {"a": 1}, datetime.date(2026, 1, 1), _deep(80),
)  # fmt: skip
"""What a change puts where a value was: other types, non-finite and huge numbers, lists where mappings belong,
mappings where numbers belong, a date, a nesting deeper than any config."""

RAW: tuple[bytes, ...] = (
    bytes(range(256)),
    "seed: 1 # caf\xe9\n".encode("latin-1"),
    b"[" * 3000 + b"]" * 3000,
    b"- 1\n- 2\n",
    b"42\n",
    b"\tseed: 1\n",
    b"seed: 1\nseed: 2\n",
    b"seed: 1\x00\n",
    b"a: [1, 2\n",
    b"scenario: [[1, 2], [3]]\n",
    b"env: [[1, 2]]\n",
    b"presets: [1]\n",
)
"""Whole files no editor would save as a config: binary, another encoding, deep brackets, a list or a number at the
top, tabs, a key twice, a NUL, an unclosed list, lists where the sections belong."""


def _places(data: Any, path: tuple = ()) -> list[tuple]:
    """Every place in a config (the whole, each key's value, each list item)."""
    places = [path]
    if isinstance(data, dict):
        for key, value in data.items():
            places += _places(value, (*path, key))
    elif isinstance(data, list):
        for index, value in enumerate(data):
            places += _places(value, (*path, index))
    return places


def _put(data: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    parent[path[-1]] = value
    return data


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _nearby(value: float) -> st.SearchStrategy:
    """A value a user might have meant: the number a little larger or smaller (often valid, sometimes not)."""
    if isinstance(value, int):
        return st.sampled_from((value - 1, value + 1, value * 2, -value))
    return st.sampled_from((value * 0.5, value * 1.5, -value, round(value + 0.1, 4)))


@st.composite
def config_file(draw: st.DrawFn, base: dict[str, Any]) -> bytes:
    """``base`` with one to three changes (a value replaced by junk or nudged, or a key that no config has added to a
    mapping), or one of the broken whole files."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.sampled_from(RAW))
    data = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        place = draw(st.sampled_from(_places(data)[1:]))  # whole files: RAW
        target = data
        for key in place:
            target = target[key]
        if isinstance(target, dict) and draw(st.booleans()):
            key = draw(st.sampled_from(("epochs", "Seed", "n-cavs", "1", "scenario")))
            target[key] = copy.deepcopy(draw(st.sampled_from(JUNK)))
        elif _is_number(target) and draw(st.booleans()):
            data = _put(data, place, draw(_nearby(target)))
        else:
            # A section emptied is that section's defaults: a valid config, but a full-size run (minutes) here.
            junk = [j for j in JUNK if not isinstance(target, dict) or j not in (None, {})]
            data = _put(data, place, copy.deepcopy(draw(st.sampled_from(junk))))
    return yaml.safe_dump(data).encode()


def _comocavs(argv: list[str]) -> tuple[int, str]:
    """``comocavs ARGV`` in this process (one SUMO at a time: every run closes its own); (exit status, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue()


def check_config(kind: str, content: bytes) -> bool:
    """Run the config's command; it ran and wrote its outputs, or it refused in one line and wrote nothing. Whether it
    ran."""
    with tempfile.TemporaryDirectory() as tmp:
        config, out = Path(tmp) / "config.yaml", Path(tmp) / "out"
        config.write_bytes(content)
        out.mkdir()
        rc, err = _comocavs(_argv(kind, config, out))
        if rc == 0:
            assert _wrote(kind, out), (kind, content[:300], "ran but wrote no output")
            return True
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and lines[0].startswith("comocavs: error: "), (kind, content[:300], err)
        assert not list(out.iterdir()), (kind, content[:300], "a refusal wrote", list(out.rglob("*")))
        return False


def _settings(examples: int) -> settings:
    return settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


def _run(kind: str, data: st.DataObject) -> None:
    event("ran" if check_config(kind, data.draw(config_file(BASES[kind]), label="config")) else "refused")


@pytest.mark.parametrize("kind", list(BASES))
@_settings(12)
@given(data=st.data())
def test_configs_no_one_wrote_run_or_are_refused_in_one_line(kind, data):
    _run(kind, data)


LONG_DRAWS = 350
"""The long tier's draws of each kind: 1,050 in all."""


@pytest.mark.long
@pytest.mark.parametrize("kind", list(BASES))
@given(data=st.data())
@_settings(LONG_DRAWS)
def test_many_configs_no_one_wrote_run_or_are_refused_in_one_line(kind, data):
    _run(kind, data)


@pytest.mark.parametrize("kind", list(BASES))
def test_the_tiny_configs_run(kind):
    assert check_config(kind, yaml.safe_dump(BASES[kind]).encode())


GRID = yaml.safe_load((DATA_ROOT / "training" / "configs" / "sweeps" / "paper.yaml").read_text())
"""The default sweep grid: ``comocavs sweep`` reads a grid and builds (and checks) every trial's config with
:func:`load_grid` before Ray starts; a valid grid's sweep is hours of training, so the grid draws stop there."""


def check_grid(content: bytes) -> bool:
    """A sweep grid is read whole or refused in one line, writing nothing. Whether it was read."""
    with tempfile.TemporaryDirectory() as tmp:
        grid, out = Path(tmp) / "grid.yaml", Path(tmp) / "out"
        grid.write_bytes(content)
        try:
            load_grid(grid, out=out)
            read = True
        except ComocavsError as exc:
            assert "\n" not in str(exc) and str(exc), (content[:300], str(exc))
            read = False
        assert not out.exists(), (content[:300], "reading a grid wrote")
    return read


@_settings(40)
@given(data=st.data())
def test_sweep_grids_no_one_wrote_are_read_or_refused_in_one_line(data):
    event("read" if check_grid(data.draw(config_file(GRID), label="grid")) else "refused")


@pytest.mark.long
@_settings(1000)
@given(data=st.data())
def test_many_sweep_grids_no_one_wrote_are_read_or_refused_in_one_line(data):
    event("read" if check_grid(data.draw(config_file(GRID), label="grid")) else "refused")
