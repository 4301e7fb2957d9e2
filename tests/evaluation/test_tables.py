"""`comocavs tables` end to end on tiny real checkpoints: both tables with the four families of gates (the paper's
setting, this project's taught gates with and without the shield, v1's), the baselines, the paper's numbers beside the
shield-off families' rows at the paper's thresholds, the statements against them, atomic outputs."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from comocavs_sumo.evaluation.tables import (
    BASELINES,
    PAPER_BY_BACKBONE,
    PAPER_BY_THRESHOLD,
    PAPER_SETTING,
    THIS_PROJECT,
    THIS_PROJECT_NO_SHIELD,
    V1,
)

pytestmark = [pytest.mark.sumo, pytest.mark.long]  # every test here runs SUMO, on gates it trains first (long)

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
    """One command (the first tables run takes about 4 min alone, twice that on a loaded 2-core machine)."""
    return subprocess.run(
        [sys.executable, "-m", "comocavs_sumo.cli", *args], capture_output=True, text=True, timeout=1800
    )


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> Path:
    """Every gate of the two tables (one tiny trained gate per backbone, copied to the other thresholds, to the
    paper setting's folders (two training seeds of its backbone rows) and to two training seeds of the taught
    families') and a tiny monolithic policy."""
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
    for setting in (PAPER_SETTING, V1):
        wanted = [(b, setting.backbone_threshold) for b in PAPER_BY_BACKBONE] + [
            ("transformer", t) for t in PAPER_BY_THRESHOLD
        ]
        for backbone, threshold in wanted:
            folder = setting.folder(ckpt, backbone, threshold)
            if folder.exists():
                continue
            several = setting.backbone_seeds is not None and threshold == setting.backbone_threshold
            for seed in (0, 1) if several else (None,):  # the paper's backbone rows: two training seeds each
                shutil.copytree(ckpt / f"gate_{backbone}_t1", folder if seed is None else folder / f"seed{seed}")
    for seed in (0, 1):
        for backbone in PAPER_BY_BACKBONE:
            for taught in (THIS_PROJECT, THIS_PROJECT_NO_SHIELD):
                shutil.copytree(
                    ckpt / f"gate_{backbone}_t1", ckpt / taught.seeds_dir / f"seed{seed}" / f"gate_{backbone}_t1"
                )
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
    for label, setting in (
        ("CDGMP, transformer gate, 2 m (2 training seeds)", "paper setting"),
        ("CDGMP, lstm gate, 2 m (2 training seeds)", "paper setting"),
        ("CDGMP, mlp gate, 2 m (2 training seeds)", "paper setting"),
        ("CDGMP, transformer gate, 1 m (2 training seeds)", "this project"),
        ("CDGMP, lstm gate, 1 m (2 training seeds)", "this project"),
        ("CDGMP, mlp gate, 1 m (2 training seeds)", "this project"),
        ("CDGMP, transformer gate, 1 m (2 training seeds)", "this project, shield off"),
        ("CDGMP, lstm gate, 1 m (2 training seeds)", "this project, shield off"),
        ("CDGMP, mlp gate, 1 m (2 training seeds)", "this project, shield off"),
        ("CDGMP, transformer gate, 1 m", "v1"),
        ("CDGMP, lstm gate, 1 m", "v1"),
        ("CDGMP, mlp gate, 1 m", "v1"),
    ):
        assert md.count(f"| {label} | {setting} |") == 1
    for threshold in ("0.5", "1", "1.5", "2"):
        for setting in ("paper setting", "v1"):
            seeds = " (2 training seeds)" if (threshold, setting) == ("2", "paper setting") else ""
            assert md.count(f"| CDGMP, threshold {threshold} m{seeds} | {setting} |") == 1
    # A taught gate has no threshold of its own: the taught family's one threshold row is its Transformer's.
    assert md.count("| CDGMP, threshold 1 m (2 training seeds) | this project |") == 1
    assert md.count("| CDGMP, threshold 1 m (2 training seeds) | this project, shield off |") == 1
    assert "| this project |" not in md.replace("1 m (2 training seeds) | this project |", "")
    for baseline in BASELINES:
        assert md.count(f"| {baseline} | baseline |") == 2, baseline
    # The paper's numbers stand beside the shield-off families' rows where the paper has one: its backbone table is at
    # 2.0 m (the paper setting's, and the taught shield-off family's backbone rows, which have no threshold term), its
    # threshold table has a 1 m row (the taught shield-off family's too).
    assert md.count("| 6.67 / 1.64 / 2 |") == 3 and md.count("| 2.67 / 3.20 / 0 |") == 2
    assert md.count("| 7.17 / 2.32 / 5 |") == 2 and md.count("| 8.17 / 2.32 / 6 |") == 2
    data = json.loads((out / "tables.json").read_text())
    assert data["seeds"] == [0, 1] and data["steps"] == 30
    # 6 + 3 + 3 + 6 gates (each family's Transformer at its backbone threshold is in both tables but runs once) + 7
    # baselines.
    assert len(BASELINES) == 8 and len(data["results"]) == 6 + 3 + 3 + 6 + 8
    paper_rows = [r for r in data["by_backbone"] + data["by_threshold"] if r["setting"] == "paper setting"]
    assert all(r["paper"] for r in paper_rows) and len(paper_rows) == 3 + 4
    with_paper = [(r["setting"], r["label"]) for r in data["by_backbone"] + data["by_threshold"] if r["paper"]]
    shield_off = "this project, shield off"
    assert [x for x in with_paper if x[0] != "paper setting"] == [
        (shield_off, f"CDGMP, {b} gate, 1 m") for b in ("transformer", "lstm", "mlp")
    ] + [(shield_off, "CDGMP, threshold 1 m")]
    # One statement per (gate, paper row) pair (the paper setting's Transformer at 2 m once; the taught shield-off
    # Transformer beside its backbone's row and its threshold's), computed from its interval.
    against = data["against_paper"]
    statements = [line for line in md.split("the paper's own rows")[1].splitlines() if line.startswith("- ")]
    assert len(against) == len(statements) == 6 + 4
    for c in against:
        interval, paper = c["collisions"], c["paper_avg"]
        expected = "fewer" if interval["high"] < paper else "more" if interval["low"] > paper else "not distinguishable"
        two_seeds = "shield off" in c["setting"] or c["key"].endswith("/t2")
        assert c["verdict"] == expected and interval["n_runs"] == (4 if two_seeds else 2)
    shield_off_rows = [(c["key"], c["paper_row"], c["paper_avg"]) for c in against if c["setting"] == shield_off]
    assert shield_off_rows == [
        ("cdgmp-no-shield/transformer/t1", "transformer, 2 m", 6.67),
        ("cdgmp-no-shield/lstm/t1", "lstm, 2 m", 7.17),
        ("cdgmp-no-shield/mlp/t1", "mlp, 2 m", 8.17),
        ("cdgmp-no-shield/transformer/t1", "transformer, 1 m", 2.67),
    ]
    assert "collisions per run over 4 runs, " in md and "the paper's 7.17 (lstm, 2 m)" in md
    by_threshold = {(r["label"], r["setting"]): r["key"] for r in data["by_threshold"]}
    by_backbone = {(r["label"], r["setting"]): r["key"] for r in data["by_backbone"]}
    assert (
        by_threshold["CDGMP, threshold 2 m", "paper setting"]
        == by_backbone["CDGMP, transformer gate, 2 m", "paper setting"]
    )
    assert by_threshold["CDGMP, threshold 1 m", "v1"] == by_backbone["CDGMP, transformer gate, 1 m", "v1"]
    assert (
        by_threshold["CDGMP, threshold 1 m", "this project"]
        == by_backbone["CDGMP, transformer gate, 1 m", "this project"]
        == "cdgmp/transformer/t1"
    )
    for r in data["by_backbone"] + data["by_threshold"]:
        result = data["results"][r["key"]]
        paper_backbone_row = r["key"].startswith("cdgmp-paper/") and r["key"].endswith("/t2")
        two_seeds = r["setting"].startswith("this project") or paper_backbone_row
        assert r["summary"] == result["summary"] and len(result["per_seed"]) == (4 if two_seeds else 2)
    taught_mlp = data["results"]["cdgmp/mlp/t1"]
    assert taught_mlp["policies"] == [
        str(checkpoints / "imitation" / f"seed{s}" / "gate_mlp_t1" / "model.zip") for s in (0, 1)
    ]
    assert data["results"]["cdgmp-v1/lstm/t1"]["backbone"] == "lstm"
    paper_mlp = data["results"]["cdgmp-paper/mlp/t2"]
    assert paper_mlp["backbone"] == "mlp" and paper_mlp["policies"] == [
        str(checkpoints / "paper_mlp_t2" / f"seed{s}" / "model.zip") for s in (0, 1)
    ]
    ranking = data["paper_backbone_ranking"]["paper setting"]
    assert [(p["x"], p["y"]) for p in ranking] == [("transformer", "lstm"), ("lstm", "mlp")]
    assert "- paper setting, 2 m: " in md and "- v1, 1 m: " in md
    assert (out / "tables.png").stat().st_size > 10_000 and (out / "gate_training_rewards.png").stat().st_size > 10_000
    assert not list(out.glob("*.tmp*"))


def test_tables_refuse_missing_checkpoints_before_running(checkpoints, tmp_path):
    partial = tmp_path / "ckpt"
    shutil.copytree(checkpoints, partial)
    shutil.rmtree(partial / "gate_mlp_t1")
    res = cli("tables", "--checkpoints", str(partial), "--out-dir", str(tmp_path / "r"))
    assert res.returncode == 2 and "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert (
        "gate_mlp_t1 (comocavs train-gate --backbone mlp --safety-threshold 1 --preset fast "
        f"--out {partial}/gate_mlp_t1)"
    ) in res.stderr
    assert not (tmp_path / "r" / "tables.md").exists()
    for seed in (0, 1):  # the taught family's LSTM gate, which sits beside each training seed's experts
        shutil.rmtree(partial / "imitation" / f"seed{seed}" / "gate_lstm_t1")
    res = cli("tables", "--checkpoints", str(partial), "--out-dir", str(tmp_path / "r"))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert (
        f"imitation/seed<S>/gate_lstm_t1 (comocavs imitate --preset preview_teacher --backbone lstm --experts "
        f"{partial}/imitation --seeds 0-2 --out {partial}/imitation)"
    ) in res.stderr


def test_tables_run_without_the_paper_settings_gates_and_name_the_commands_that_train_them(checkpoints, tmp_path):
    """The paper setting's gates (about 30 min of training each) and the taught shield-off ones are optional: missing
    ones are rows without results."""
    partial = tmp_path / "ckpt"
    shutil.copytree(checkpoints, partial, ignore=shutil.ignore_patterns("paper_mlp_t2", "paper_transformer_t0.5"))
    shutil.rmtree(partial / THIS_PROJECT_NO_SHIELD.seeds_dir)
    out = tmp_path / "reports"
    args = ["--seeds", "0", "--steps", "10", "--workers", "1", "--checkpoints", str(partial), "--out-dir", str(out)]
    res = cli("tables", *args, "--no-progress")
    assert res.returncode == 0, res.stderr
    md = (out / "tables.md").read_text()
    assert (
        "not trained yet: `comocavs train-gate --backbone mlp --safety-threshold 2 --preset paper --seeds 0-2 "
        f"--out {partial}/paper_mlp_t2`"
    ) in md
    assert (
        "not trained yet: `comocavs train-gate --backbone transformer --safety-threshold 0.5 --preset paper "
        f"--out {partial}/paper_transformer_t0.5`"
    ) in md
    assert (
        "not trained yet: `comocavs imitate --preset no_shield --backbone lstm --experts "
        f"{partial}/imitation_no_shield --seeds 0-2 --out {partial}/imitation_no_shield`"
    ) in md
    assert "- paper setting, 2 m: not every backbone's gate is trained" in md
    data = json.loads((out / "tables.json").read_text())
    assert len(data["results"]) == 18 - 2 - 3 + len(BASELINES)  # the gates that are there and the baselines
    missing = [
        (r["label"], r["setting"], r["summary"]) for r in data["by_backbone"] + data["by_threshold"] if r.get("missing")
    ]
    shield_off = "this project, shield off"
    assert missing == [
        ("CDGMP, mlp gate, 2 m", "paper setting", None),
        ("CDGMP, transformer gate, 1 m", shield_off, None),
        ("CDGMP, lstm gate, 1 m", shield_off, None),
        ("CDGMP, mlp gate, 1 m", shield_off, None),
        ("CDGMP, threshold 0.5 m", "paper setting", None),
        ("CDGMP, threshold 1 m", shield_off, None),
    ]
    assert len(data["against_paper"]) == 6 - 2  # trained gates only


def test_a_gate_trained_with_several_seeds_is_one_row_of_all_its_runs(checkpoints, tmp_path):
    """A gate folder of seed<S>/ folders (``train-gate --seeds``) is one variant: its row is over every (training
    seed, seed) pair and says how many training seeds it has."""
    variant = tmp_path / "ckpt"
    shutil.copytree(checkpoints, variant)
    gate = variant / "gate_mlp_t1"
    shutil.copytree(gate, tmp_path / "seed_run")
    shutil.rmtree(gate)
    for seed in (4, 7):
        shutil.copytree(tmp_path / "seed_run", gate / f"seed{seed}")
    out = tmp_path / "reports"
    res = cli("tables", "--seeds", "0-1", "--steps", "10", "--workers", "1", "--checkpoints", str(variant),
              "--out-dir", str(out), "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr
    result = json.loads((out / "tables.json").read_text())["results"]["cdgmp-v1/mlp/t1"]
    assert result["policies"] == [str(gate / f"seed{s}" / "model.zip") for s in (4, 7)]
    assert result["summary"]["runs"] == 4
    assert "| CDGMP, mlp gate, 1 m (2 training seeds) | v1 |" in (out / "tables.md").read_text()
