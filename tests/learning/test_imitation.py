"""Imitation of the rule driver in CDGMP's loop (DAgger): real SUMO episodes, real SB3 policies, the evaluation."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError, ConfigError
from comocavs_sumo.base.paths import MAP_PATH
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.learning.checkpoints import load_model, read_metadata
from comocavs_sumo.learning.imitation import (
    DATA_DIR,
    LOG_FILE,
    SUMMARY_FILE,
    ImitationConfig,
    load_imitation_config,
    run_imitation,
)

TINY = """
seed: 1
rounds: 2
episodes_per_round: 2
episode_steps: 80
n_workers: 2
traffic: {n_cavs: [3, 5], n_slow: [1, 2], slow_speed: [0.2, 0.4]}
fit: {epochs: 2, batch_size: 128}
"""


def _config(tmp_path: Path, text: str = TINY, **overrides) -> ImitationConfig:
    path = tmp_path / "imitation.yaml"
    path.write_text(text)
    return load_imitation_config(path, **overrides)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("rounds: 0", "rounds = 0 is out of range; allowed: an integer from 1 to 100"),
        ("n_workers: 100000", "n_workers = 100000 is out of range; allowed: an integer from 1 to 256"),
        ("teacher_share_decay: 1.0", "teacher_share_decay = 1.0 is out of range; allowed: 0 <= d < 1"),
        (
            "traffic: {n_cavs: [6, 4]}",
            "traffic.n_cavs = [6, 4] is out of range; allowed: [low, high], 1 <= low <= high",
        ),
        ("traffic: {slow_speed: [0.0, 0.3]}", "traffic.slow_speed = [0.0, 0.3] is out of range"),
        ("fit: {lr: 0}", "fit.lr = 0.0 is out of range; allowed: > 0"),
        ("shield: {lane_change_check: nope}", "shield.lane_change_check = 'nope' is not a rule"),
        ("teacher: {approach_floor: 0}", "teacher.approach_floor = 0.0 is out of range; allowed: 0 < f <= 1"),
        ("epochs: 3", "unknown config key epochs"),
    ],
)
def test_a_bad_imitation_config_is_one_clear_error(tmp_path, text, message):
    with pytest.raises(ConfigError) as err:
        _config(tmp_path, text)
    assert message in str(err.value) and "\n" not in str(err.value)


def _policies(out: Path) -> dict[str, dict[str, torch.Tensor]]:
    files = sorted(out.glob("*/model.zip"))
    assert [f.parent.name for f in files] == ["expert_lane0", "expert_lane1", "gate_transformer_t1"]
    return {f.parent.name: load_model(f).policy.state_dict() for f in files}


def _same_policies(a: Path, b: Path) -> bool:
    pa, pb = _policies(a), _policies(b)
    return all(torch.equal(pa[name][key], pb[name][key]) for name in pa for key in pa[name])


def _same_data(a: Path, b: Path, r: int) -> bool:
    with np.load(a / DATA_DIR / f"round{r}.npz") as za, np.load(b / DATA_DIR / f"round{r}.npz") as zb:
        return sorted(za.files) == sorted(zb.files) and all(np.array_equal(za[k], zb[k]) for k in za.files)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[ImitationConfig, Path]:
    root = tmp_path_factory.mktemp("imitation")
    cfg = _config(root)
    out = root / "whole"
    report = run_imitation(cfg, out, progress=False, command="test", say=lambda _: None)
    assert report.gate == out / "gate_transformer_t1" / "model.zip"
    return cfg, out


@pytest.mark.sumo
def test_an_imitation_run_writes_a_cdgmp_variant_the_evaluation_runs(run):
    cfg, out = run
    rows = (out / LOG_FILE).read_text().splitlines()
    assert len(rows) == 1 + cfg.rounds and rows[0].startswith("round,teacher_share,")
    first, second = (dict(zip(rows[0].split(","), line.split(","), strict=True)) for line in rows[1:])
    assert float(first["teacher_share"]) == 1.0 and float(second["teacher_share"]) == 0.5
    assert int(second["samples"]) > int(first["samples"]) > 0  # the data of every round so far
    assert 0.0 <= float(second["gate_agreement"]) <= 1.0
    assert "| round | teacher share |" in (out / SUMMARY_FILE).read_text()
    gate = read_metadata(out / "gate_transformer_t1" / "model.zip", "gate")
    assert gate["imitation"]["teacher"] == "rule" and gate["imitation"]["round"] == 1
    assert Path(gate["config"]["env"]["experts_dir"]) == out.resolve()  # outside the repository: absolute
    assert (
        gate["config"]["env"]["shield"]
        == read_metadata(out / "expert_lane0" / "model.zip", "expert")["imitation"]["config"]["shield"]
    )
    assert read_metadata(out / "expert_lane1" / "model.zip", "expert")["lane"] == 1
    result = evaluate(
        "cdgmp",
        ScenarioConfig(n_cavs=4, n_slow=2),
        [0],
        60,
        ControllerOptions(checkpoint=out / "gate_transformer_t1" / "model.zip"),
        map_path=MAP_PATH,
        progress=False,
    )
    assert result.per_seed[0].steps == 60 and result.controller_overrides == []  # its own experts and shield


@pytest.mark.long
@pytest.mark.sumo
def test_a_stopped_imitation_run_resumes_to_the_same_policies(run, tmp_path):
    cfg, whole = run
    one = cfg.__class__(**{**cfg.__dict__, "rounds": 1})
    # Stopped after round 0 (its fit saved): --resume with the same config collects and fits round 1.
    part = tmp_path / "part"
    run_imitation(one, part, progress=False, say=lambda _: None)
    assert not _same_policies(part, whole)
    lines: list[str] = []
    run_imitation(cfg, part, resume=True, progress=False, say=lines.append)
    assert lines[0] == f"imitation: continuing {part} after round 0 of 2"
    assert _same_data(part, whole, 1) and _same_policies(part, whole)
    # Stopped after round 1's data was saved and before its fit: the resumed run fits it, to the same policies.
    between = tmp_path / "between"
    run_imitation(one, between, progress=False, say=lambda _: None)
    shutil.copy(whole / DATA_DIR / "round1.npz", between / DATA_DIR / "round1.npz")
    run_imitation(cfg, between, resume=True, progress=False, say=lambda _: None)
    assert _same_policies(between, whole)
    assert (between / LOG_FILE).read_text() == (whole / LOG_FILE).read_text()


@pytest.mark.sumo
def test_an_imitation_folder_is_not_reused_by_accident(run, tmp_path):
    cfg, whole = run
    with pytest.raises(ComocavsError, match="holds an imitation run; pass --resume to continue it, --overwrite"):
        run_imitation(cfg, whole, progress=False)
    with pytest.raises(ComocavsError, match="--resume: no round to continue from in"):
        run_imitation(cfg, tmp_path / "empty", resume=True, progress=False)
    other = cfg.__class__(**{**cfg.__dict__, "seed": 2})
    with pytest.raises(ComocavsError, match="was made with another imitation config"):
        run_imitation(other, whole, resume=True, progress=False)


@pytest.mark.sumo
def test_a_gate_is_taught_beside_kept_experts_in_its_own_folder(run, tmp_path):
    """experts_dir: the experts stay byte for byte, only the gate is taught (driving them), and its run lives in the
    gate's folder beside the earlier run's; its teacher-only round 0 sees what the whole run's round 0 saw."""
    cfg, whole = run
    beside = tmp_path / "beside"
    shutil.copytree(whole, beside, ignore=shutil.ignore_patterns("gate_*"))
    before = {p: p.read_bytes() for p in beside.rglob("*") if p.is_file()}
    gate_only = cfg.__class__(**{**cfg.__dict__, "experts_dir": str(beside), "backbone": "mlp"})
    report = run_imitation(gate_only, beside, progress=False, command="test", say=lambda _: None)
    home = beside / "gate_mlp_t1"
    assert report.gate == home / "model.zip" and report.experts == tuple(
        beside / f"expert_lane{lane}" / "model.zip" for lane in (0, 1)
    )
    assert {p: p.read_bytes() for p in before} == before  # the experts, the earlier run's data and log
    assert sorted(p.name for p in beside.iterdir() if p.name.startswith("gate_")) == ["gate_mlp_t1"]
    assert _same_data(home, whole, 0)
    gate = read_metadata(report.gate, "gate")
    assert Path(gate["config"]["env"]["experts_dir"]) == beside.resolve() and gate["backbone"] == "mlp"
    log = (home / LOG_FILE).read_text().splitlines()
    assert len(log) == 1 + cfg.rounds and ",,,," in log[1]  # no expert fit: its four columns stay empty
    assert "experts: kept as they are" in (home / SUMMARY_FILE).read_text()
    result = evaluate("cdgmp", ScenarioConfig(n_cavs=4, n_slow=2), [0], 40, ControllerOptions(checkpoint=report.gate),
                      map_path=MAP_PATH, progress=False)  # fmt: skip
    assert result.per_seed[0].steps == 40 and result.controller_overrides == []
    with pytest.raises(ComocavsError, match=r"have no expert_lane0/model.zip; allowed: a folder with expert_lane0/"):
        run_imitation(cfg.__class__(**{**gate_only.__dict__, "experts_dir": str(tmp_path)}), tmp_path / "x")


def test_the_imitate_command_says_bad_input_in_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("rounds: -1\n")
    res = subprocess.run(
        [sys.executable, "-m", "comocavs_sumo.cli", "imitate", "--config", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [
        "comocavs: error: rounds = -1 is out of range; allowed: an integer from 1 to 100 (episode k of round r runs "
        "scenario seed base + 100,000 seed + 1,000 r + k)"
    ]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("experts", "message"),
    [
        ("seeds", "--experts {d} has no seed4/ for training seed 4; it has: seed0 seed2"),
        (
            "empty",
            "experts {d} have no expert_lane0/model.zip; allowed: a folder with expert_lane0/ and expert_lane1/ "
            "(what imitate or train-expert writes)",
        ),
    ],
)
def test_imitate_with_experts_names_the_folder_it_lacks(tmp_path, experts, message):
    folder = tmp_path / experts
    for seed in (2, 0) if experts == "seeds" else ():
        (folder / f"seed{seed}" / "expert_lane0").mkdir(parents=True)
    folder.mkdir(exist_ok=True)
    res = subprocess.run(
        [sys.executable, "-m", "comocavs_sumo.cli", "imitate", "--preset", "smoke", "--experts", str(folder),
         "--seeds", "0", "4", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [f"comocavs: error: {message.format(d=folder)}"]
    assert not (tmp_path / "o").exists()
