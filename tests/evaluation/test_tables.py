"""`comocavs tables` end to end on tiny real checkpoints: both tables, the baselines, the paper's numbers, atomic
outputs."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from comocavs_sumo.evaluation.tables import PAPER_BY_BACKBONE, PAPER_BY_THRESHOLD

pytestmark = pytest.mark.sumo  # every test here runs SUMO

TINY_GATE = """
seed: 1
ppo: {n_iters: 1, frames_per_batch: 32, num_epochs: 1, minibatch_size: 16, n_workers: 1, checkpoint_every: 1,
  net_arch: [16]}
env:
  max_steps: 8
  scenario: {n_cavs: 2, n_slow: 1}
"""
TINY_MONOLITHIC = TINY_GATE.replace("net_arch: [16]", "net_arch: [16, 16]")


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "comocavs_sumo.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> Path:
    """Every gate of the two tables (one tiny trained gate per backbone, thresholds copied) and a tiny monolithic
    policy."""
    root = tmp_path_factory.mktemp("tables")
    (root / "gate.yaml").write_text(TINY_GATE)
    (root / "mono.yaml").write_text(TINY_MONOLITHIC)
    ckpt = root / "checkpoints"
    for backbone in PAPER_BY_BACKBONE:
        res = cli(
            "train-gate",
            "--backbone",
            backbone,
            "--config",
            str(root / "gate.yaml"),
            "--out",
            str(ckpt / f"gate_{backbone}_t1"),
            "--no-progress",
        )
        assert res.returncode == 0, res.stderr
    for threshold in PAPER_BY_THRESHOLD:
        if threshold != 1.0:
            shutil.copytree(ckpt / "gate_transformer_t1", ckpt / f"gate_transformer_t{threshold:g}")
    res = cli(
        "train-monolithic", "--config", str(root / "mono.yaml"), "--out", str(ckpt / "monolithic"), "--no-progress"
    )
    assert res.returncode == 0, res.stderr
    return ckpt


def test_tables_evaluate_every_row_and_write_markdown_json_and_plot(checkpoints, tmp_path):
    out = tmp_path / "reports"
    res = cli(
        "tables",
        "--seeds",
        "0",
        "1",
        "--steps",
        "30",
        "--workers",
        "2",
        "--checkpoints",
        str(checkpoints),
        "--out-dir",
        str(out),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    md = (out / "tables.md").read_text()
    assert "## Collisions by gate backbone" in md and "## Collisions by safety threshold" in md
    for label in (
        "CDGMP, transformer gate",
        "CDGMP, lstm gate",
        "CDGMP, mlp gate",
        "CDGMP, threshold 0.5 m",
        "CDGMP, threshold 2 m",
    ):
        assert f"| {label} |" in md
    assert md.count("| sumo-lc2013 |") == 2 and md.count("| monolithic |") == 2
    assert "| 6.67 / 1.64 / 2 |" in md and "| 2.67 / 3.20 / 0 |" in md
    data = json.loads((out / "tables.json").read_text())
    assert data["seeds"] == [0, 1] and data["steps"] == 30
    # 6 gates (the Transformer at 1.0 m is in both tables but runs once) + 4 baselines.
    assert len(data["results"]) == 6 + 4
    rows = {r["label"]: r for r in data["by_threshold"]}
    assert rows["CDGMP, threshold 1 m"]["key"] == data["by_backbone"][0]["key"]
    for r in data["by_backbone"] + data["by_threshold"]:
        result = data["results"][r["key"]]
        assert r["summary"] == result["summary"] and len(result["per_seed"]) == 2
    assert data["results"]["cdgmp/lstm/t1"]["backbone"] == "lstm"
    assert (out / "tables.png").stat().st_size > 10_000 and (out / "gate_training_rewards.png").stat().st_size > 10_000
    assert not list(out.glob("*.tmp*"))


def test_tables_refuse_missing_checkpoints_before_running(checkpoints, tmp_path):
    partial = tmp_path / "ckpt"
    shutil.copytree(checkpoints, partial)
    shutil.rmtree(partial / "gate_mlp_t1")
    res = cli("tables", "--checkpoints", str(partial), "--out-dir", str(tmp_path / "r"))
    assert res.returncode == 2 and "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "gate_mlp_t1/model.zip (comocavs train-gate --backbone mlp --safety-threshold 1" in res.stderr
    assert not (tmp_path / "r" / "tables.md").exists()
