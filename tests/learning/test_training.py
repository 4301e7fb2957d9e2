"""Real SB3 PPO training of an expert, tiny: checkpoints, metadata checks, resume, the expert controller."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from processes import running_in_group

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.learning.checkpoints import (
    CHECKPOINT_DIR,
    file_sha256,
    latest_checkpoint,
    load_model,
    load_policy,
    read_metadata,
)
from comocavs_sumo.learning.training import read_curve

pytestmark = pytest.mark.sumo  # every test here runs SUMO

TINY = """
seed: 3
ppo: {n_iters: 2, frames_per_batch: 64, num_epochs: 2, minibatch_size: 32, n_workers: 1, checkpoint_every: 1,
  net_arch: [16, 16]}
env:
  max_steps: 50
  scenario: {n_cavs: 2, n_slow: 1}
"""


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "comocavs_sumo.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("train")
    config = root / "tiny.yaml"
    config.write_text(TINY)
    out = root / "lane1"
    res = cli("train-expert", "--lane", "1", "--config", str(config), "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    return config, out


def test_training_writes_model_metadata_logs_and_summary(trained):
    _, out = trained
    meta = read_metadata(out / "model.zip")
    assert meta["kind"] == "expert" and meta["lane"] == 1 and meta["observation_size"] == 57
    assert meta["num_timesteps"] == 128 and meta["seed"] == 3
    assert meta["config"]["ppo"]["frames_per_batch"] == 64 and "train-expert" in meta["command"]
    assert sum(meta["observation_schema"].values()) == 57
    assert meta["sha256"] == file_sha256(out / "model.zip")  # checked at every load
    assert latest_checkpoint(out).is_file() and latest_checkpoint(out).name == "step128.zip"
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "LATEST", "step128.json", "step128.rng.pt", "step128.zip"
    ]  # only the newest checkpoint is kept  # fmt: skip
    assert list((out / "tb").rglob("events.out.tfevents*"))
    curve = (out / "training_curve.csv").read_text().splitlines()
    assert len(curve) == 1 + 2 and "reward_terms/forward_progress" in curve[0]
    assert "| transitions |" in (out / "TRAINING.md").read_text()
    assert (out / "training_curve.png").read_bytes()[:4] == b"\x89PNG"
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


@pytest.mark.long
def test_resume_continues_the_step_counter(trained, tmp_path):
    config, out = trained
    res = cli(
        "train-expert",
        "--lane",
        "1",
        "--config",
        str(config),
        "--out",
        str(out),
        "--resume",
        "--total-steps",
        "192",
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    assert read_metadata(out / "model.zip")["num_timesteps"] == 192
    assert load_model(out / "model.zip").num_timesteps == 192


@pytest.mark.long
def test_init_starts_from_a_trained_policy_and_checks_it(trained, tmp_path):
    import torch

    config, out = trained
    # A learning rate so small that the updates leave the starting weights as they were, to 1e-6.
    still = tmp_path / "still.yaml"
    still.write_text(TINY.replace("net_arch: [16, 16]", "net_arch: [16, 16], lr: 1.0e-12, lr_min: 1.0e-12"))
    runs = {}
    for name, init in (("init", ["--init", str(out / "model.zip")]), ("fresh", [])):  # another seed than the source's
        res = cli("train-expert", "--lane", "1", "--config", str(still), "--out", str(tmp_path / name), "--seed", "4",
                  "--no-progress", *init)  # fmt: skip
        assert res.returncode == 0, res.stderr
        runs[name] = load_policy(tmp_path / name / "model.zip", "expert", 57, lane=1).state_dict()
    source = load_policy(out / "model.zip", "expert", 57, lane=1).state_dict()
    assert all(torch.allclose(runs["init"][k], source[k], atol=1e-6) for k in source)
    assert not all(torch.allclose(runs["fresh"][k], source[k], atol=1e-3) for k in source)
    assert read_metadata(tmp_path / "init" / "model.zip")["init"] == str(out / "model.zip")
    # Another network shape, another lane, or --resume with it: one line each, nothing trained.
    wide = tmp_path / "wide.yaml"
    wide.write_text(TINY.replace("net_arch: [16, 16]", "net_arch: [32, 32]"))
    for args, message in (
        (["--lane", "1", "--config", str(wide)], "has another network shape than this run's config"),
        (["--lane", "0", "--config", str(config)], "is the lane-1 expert; expected lane 0"),
        (["--lane", "1", "--config", str(config), "--resume"], "--init starts a new run from a trained policy"),
    ):
        res = cli("train-expert", *args, "--init", str(out / "model.zip"), "--out", str(tmp_path / "bad"))
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, res.stderr
        assert not (tmp_path / "bad" / "model.zip").exists()


def test_a_value_warm_up_leaves_the_policy_as_it_started_and_trains_the_critic(trained, tmp_path):
    """``ppo.value_warmup_iters``: the first iterations of a fine-tune train only the value function; the actor's
    weights (and log-std) stay the starting policy's, bit for bit, the critic's move. After the warm-up both learn."""
    import torch

    _, out = trained
    source = load_policy(out / "model.zip", "expert", 57, lane=1).state_dict()
    moved = {}
    for warmup in (2, 1):
        cfg = tmp_path / f"warmup{warmup}.yaml"
        cfg.write_text(TINY.replace("checkpoint_every: 1,", f"checkpoint_every: 1, value_warmup_iters: {warmup},"))
        res = cli("train-expert", "--lane", "1", "--config", str(cfg), "--out", str(tmp_path / str(warmup)),
                  "--init", str(out / "model.zip"), "--no-progress")  # fmt: skip
        assert res.returncode == 0, res.stderr
        weights = load_policy(tmp_path / str(warmup) / "model.zip", "expert", 57, lane=1).state_dict()
        moved[warmup] = {k for k in source if not torch.equal(weights[k], source[k])}
    critic = {k for k in source if k.startswith(("value_net.", "mlp_extractor.value_net."))}
    assert moved[2] == critic  # the whole run a warm-up: only the critic moved
    assert moved[1] > critic  # one warm-up iteration of two: the actor moved in the second


@pytest.mark.long  # two 4-iteration fine-tunes: the warm-up test above keeps the fast tier's fine-tune check
def test_a_kl_anchor_keeps_a_fine_tune_near_its_init_policy(trained, tmp_path):
    """``ppo.anchor_kl``: the same fine-tune with and without a KL term towards its ``--init`` policy (a learning rate
    large enough to move it); the anchored one's actor ends nearer the source. Without --init it is one line."""
    import torch

    _, out = trained
    source = load_policy(out / "model.zip", "expert", 57, lane=1)
    obs = torch.as_tensor(np.random.default_rng(1).uniform(-1, 1, (256, 57)), dtype=torch.float32)
    kl = {}
    for anchor in (0.0, 50.0):
        cfg = tmp_path / f"anchor{anchor}.yaml"
        cfg.write_text(TINY.replace("net_arch: [16, 16]", f"net_arch: [16, 16], lr: 3.0e-3, anchor_kl: {anchor}")
                       .replace("n_iters: 2", "n_iters: 4"))  # fmt: skip
        res = cli("train-expert", "--lane", "1", "--config", str(cfg), "--out", str(tmp_path / str(anchor)),
                  "--init", str(out / "model.zip"), "--no-progress")  # fmt: skip
        assert res.returncode == 0, res.stderr
        tuned = load_policy(tmp_path / str(anchor) / "model.zip", "expert", 57, lane=1)
        with torch.no_grad():
            kl[anchor] = torch.distributions.kl_divergence(
                source.get_distribution(obs).distribution, tuned.get_distribution(obs).distribution
            ).sum(dim=1).mean().item()  # fmt: skip
    assert 0 < kl[50.0] < 0.5 * kl[0.0], kl
    res = cli("train-expert", "--lane", "1", "--config", str(tmp_path / "anchor50.0.yaml"), "--out",
              str(tmp_path / "bad"), "--no-progress")  # fmt: skip
    assert res.returncode == 2 and "ppo.anchor_kl = 50.0 keeps a fine-tune near its --init policy" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "bad").exists()


def test_expert_controller_evaluates_the_checkpoint(trained, tmp_path):
    _, out = trained
    res = cli(
        "evaluate",
        "--controller",
        "expert",
        "--lane",
        "1",
        "--checkpoint",
        str(out / "model.zip"),
        "--seeds",
        "0",
        "--steps",
        "30",
        "--json",
        str(tmp_path / "e.json"),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "e.json").read_text())
    assert data["scenario"]["n_slow"] == 0  # experts are evaluated without slow vehicles unless asked
    assert {"lateral_rms", "lane_reach_s", "reach_rate"} <= set(data["per_seed"][0])


def _altered_zip(model: Path, path: Path) -> None:
    """``model`` rewritten to ``path`` with a few bytes of its policy weights flipped: a valid zip (its CRCs match the
    new bytes) whose weights are not the trained ones."""
    with zipfile.ZipFile(model) as source, zipfile.ZipFile(path, "w") as target:
        for item in source.infolist():
            data = bytearray(source.read(item))
            if item.filename == "policy.pth":
                for i in range(len(data) - 64, len(data) - 56):
                    data[i] ^= 0x5A
            target.writestr(item, bytes(data))


@pytest.mark.parametrize(
    "case",
    [
        "wrong lane",
        "missing",
        "corrupt",
        "altered",
        "no metadata",
        "wrong kind",
        "wrong size",
        "wrong schema",
        "newer version",
    ],
)
def test_bad_checkpoints_are_clear_errors(trained, tmp_path, case):
    _, out = trained
    model = out / "model.zip"
    if case == "wrong lane":
        path, lane, message = model, 0, "is the lane-1 expert; expected lane 0"
    elif case == "missing":
        path, lane, message = tmp_path / "none.zip", 1, "checkpoint not found"
    else:
        path, lane = tmp_path / "bad.zip", 1
        meta = json.loads(model.with_suffix(".json").read_text())
        if case == "corrupt":
            path.write_bytes(model.read_bytes()[:200])
            message = "not a valid SB3 .zip"
        elif case == "altered":
            _altered_zip(model, path)
            path.with_suffix(".json").write_text(json.dumps(meta))
            message = "does not match its metadata bad.json: the zip's SHA-256 differs"
        else:
            path.write_bytes(model.read_bytes())
            message = {
                "no metadata": "no metadata file",
                "wrong kind": "holds a 'gate' policy",
                "wrong size": "expects observations of size 33",
                "wrong schema": "has observation fields",
                "newer version": "newer than this comocavs",
            }[case]
        if case == "wrong schema":  # the same size, other fields (another version's observation)
            meta["observation_schema"] = {"ego": 21, "neighbours": 36}
            path.with_suffix(".json").write_text(json.dumps(meta))
        if case == "newer version":
            meta["version"] = "99.0.0"
            path.with_suffix(".json").write_text(json.dumps(meta))
        if case in ("corrupt", "wrong kind", "wrong size"):
            meta["kind"] = "gate" if case == "wrong kind" else meta["kind"]
            meta["observation_size"] = 33 if case == "wrong size" else meta["observation_size"]
            path.with_suffix(".json").write_text(json.dumps(meta))
    schema = json.loads(model.with_suffix(".json").read_text())["observation_schema"]
    with pytest.raises(ComocavsError, match=message.replace("(", r"\(")):
        load_policy(path, "expert", 57, lane=lane, schema=schema)
    res = cli(
        "evaluate",
        "--controller",
        "expert",
        "--lane",
        str(lane),
        "--checkpoint",
        str(path),
        "--steps",
        "5",
        "--seeds",
        "0",
    )
    assert res.returncode == 2 and "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1


@pytest.mark.long
def test_resume_refuses_a_different_number_of_workers(trained):
    config, out = trained
    res = cli(
        "train-expert",
        "--lane",
        "1",
        "--config",
        str(config),
        "--out",
        str(out),
        "--resume",
        "--workers",
        "2",
        "--total-steps",
        "256",
    )
    assert res.returncode == 2 and "resume with the same --workers" in res.stderr, res.stderr


@pytest.mark.long
def test_train_refuses_to_overwrite_or_resume_nothing(trained, tmp_path):
    config, out = trained
    res = cli("train-expert", "--lane", "1", "--config", str(config), "--out", str(out))
    assert res.returncode == 2 and "exists; pass --resume" in res.stderr
    res = cli("train-expert", "--lane", "1", "--config", str(config), "--out", str(tmp_path / "new"), "--resume")
    assert res.returncode == 2 and "no checkpoint to resume from" in res.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("ppo: {minibatch_size: 100}\n")
    res = cli("train-expert", "--lane", "0", "--config", str(bad), "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "must divide ppo.frames_per_batch" in res.stderr


def test_policy_inference_is_deterministic(trained):
    from comocavs_sumo.base.config import ScenarioConfig
    from comocavs_sumo.learning.policies import ExpertPolicy
    from comocavs_sumo.sim.cosim import CoSimulation

    _, out = trained
    with CoSimulation(ScenarioConfig(n_slow=0)) as sim:
        snap = sim.reset(0)
        policy = ExpertPolicy(out / "model.zip", 1, sim.track, sim.cfg)
        a = policy.commands(snap, np.ones(6, dtype=int))
        b = policy.commands(snap, np.ones(6, dtype=int))
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def _curve_without_timings(path: Path) -> list[dict]:
    import csv

    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if not k.startswith("time/")} for row in csv.DictReader(fh)]


@pytest.mark.long
def test_training_with_a_fixed_seed_is_reproducible(trained, tmp_path):
    import torch

    config, _ = trained
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        res = cli(
            "train-expert", "--lane", "0", "--config", str(config), "--out", str(out), "--workers", "1", "--no-progress"
        )
        assert res.returncode == 0, res.stderr
        outs.append(out)
    assert _curve_without_timings(outs[0] / "training_curve.csv") == _curve_without_timings(
        outs[1] / "training_curve.csv"
    )
    a, b = (load_policy(o / "model.zip", "expert", 57, lane=0).state_dict() for o in outs)
    assert all(torch.equal(a[name], b[name]) for name in a)


@pytest.mark.long
def test_kill_9_loses_at_most_the_work_since_the_last_checkpoint(tmp_path):
    import os
    import signal
    import time

    config = tmp_path / "long.yaml"
    config.write_text(TINY.replace("n_iters: 2", "n_iters: 60").replace("checkpoint_every: 1", "checkpoint_every: 3"))
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "comocavs_sumo.cli",
            "train-expert",
            "--lane",
            "0",
            "--config",
            str(config),
            "--out",
            str(out),
            "--no-progress",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.time() + 240
    while time.time() < deadline and not (
        latest_checkpoint(out).is_file() and read_metadata(latest_checkpoint(out))["num_timesteps"] >= 6 * 64
    ):
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)  # the trainer and its SUMO worker, at whatever it was doing
    proc.wait()
    saved = read_metadata(latest_checkpoint(out))["num_timesteps"]  # whole, wherever the kill fell
    assert saved >= 6 * 64 and saved % (3 * 64) == 0
    assert not (out / "model.zip").exists()  # killed before the end
    res = cli("train-expert", "--lane", "0", "--config", str(config), "--out", str(out), "--resume", "--no-progress")
    assert res.returncode == 0, res.stderr
    assert read_metadata(out / "model.zip")["num_timesteps"] == 60 * 64
    rows = _curve_without_timings(out / "training_curve.csv")
    resumed = [int(r["timesteps"]) for r in rows]
    assert saved + 64 in resumed and resumed[-1] == 60 * 64  # the counter continues from the checkpoint
    assert load_model(out / "model.zip").num_timesteps == 60 * 64


@pytest.mark.long
@pytest.mark.parametrize("signum", ("SIGTERM", "SIGINT"))
def test_a_stop_signal_saves_a_checkpoint_that_resume_continues(tmp_path, signum):
    """A scheduler's SIGTERM or a Ctrl-C: the run stops at the iteration boundary, saves a checkpoint there, names it
    in one line and exits 143 / 130 with nothing left running; --resume then ends at the same total with the curve of
    an uninterrupted run (every iteration once, none lost)."""
    import signal
    import time

    config = tmp_path / "long.yaml"
    config.write_text(TINY.replace("n_iters: 2", "n_iters: 40").replace("checkpoint_every: 1", "checkpoint_every: 50"))
    out = tmp_path / "run"
    command = ["train-expert", "--lane", "0", "--config", str(config), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen([sys.executable, "-m", "comocavs_sumo.cli", *command], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    curve = out / "training_curve.csv"
    deadline = time.time() + 240
    while time.time() < deadline and not (curve.is_file() and len(curve.read_text().splitlines()) > 5):
        time.sleep(0.1)
    proc.send_signal(getattr(signal, signum))  # to the trainer alone: it stops its SUMO worker itself
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + getattr(signal, signum), stderr
    assert stderr.count("\n") == 1 and stderr.startswith(f"comocavs: stopped by {signum}; saved a checkpoint at ")
    saved = read_metadata(latest_checkpoint(out))["num_timesteps"]
    assert f"at {saved} of {40 * 64} transitions ({latest_checkpoint(out)})" in stderr and saved % 64 == 0
    assert [int(r["timesteps"]) for r in _curve_without_timings(curve)] == list(range(64, saved + 1, 64))
    time.sleep(1.0)
    assert running_in_group(proc.pid) == []  # no worker, forkserver or SUMO left
    earlier = read_metadata(latest_checkpoint(out))["wall_s_so_far"]
    res = cli(*command, "--resume")
    assert res.returncode == 0, res.stderr
    meta = read_metadata(out / "model.zip")
    assert meta["num_timesteps"] == 40 * 64 and meta["resumed_at"] == saved and meta["earlier_wall_s"] == earlier > 0
    assert [int(r["timesteps"]) for r in _curve_without_timings(curve)] == list(range(64, 40 * 64 + 1, 64))
    # The summary says where the run was resumed and how long the part before took; its table covers both parts.
    summary = (out / "TRAINING.md").read_text()
    assert f"; resumed at {saved} transitions (with `--resume`): " in summary and f"took {earlier:.0f} s;" in summary
    table = [line.split(" | ")[0] for line in summary.splitlines() if line.startswith("| ") and "---" not in line]
    assert table[1] == "| 64" and table[-1] == f"| {40 * 64}"


TINY_GATE = """
seed: 1
backbone: lstm
ppo: {n_iters: 2, frames_per_batch: 32, num_epochs: 2, minibatch_size: 16, n_workers: 1, checkpoint_every: 1,
  net_arch: [16]}
env:
  max_steps: 40
  scenario: {n_cavs: 2, n_slow: 1}
"""


@pytest.mark.long
def test_train_gate_writes_a_checked_gate_checkpoint(tmp_path):
    config = tmp_path / "gate.yaml"
    config.write_text(TINY_GATE)
    out = tmp_path / "gate"
    res = cli(
        "train-gate",
        "--backbone",
        "transformer",
        "--safety-threshold",
        "1.5",
        "--config",
        str(config),
        "--out",
        str(out),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    meta = read_metadata(out / "model.zip")
    assert meta["kind"] == "gate" and meta["backbone"] == "transformer" and meta["safety_threshold"] == 1.5
    assert meta["observation_size"] == 33 and meta["num_timesteps"] == 64
    policy = load_policy(out / "model.zip", "gate", 33)
    assert type(policy.features_extractor).__name__ == "TransformerBackbone"
    with pytest.raises(ComocavsError, match="holds a 'gate' policy; expected a 'expert' policy"):
        load_policy(out / "model.zip", "expert", 57)
    assert (out / "training_curve.png").is_file() and "Gate (transformer" in (out / "TRAINING.md").read_text()
    ev = tmp_path / "cdgmp.json"
    res = cli(
        "evaluate",
        "--controller",
        "cdgmp",
        "--checkpoint",
        str(out / "model.zip"),
        "--seeds",
        "0",
        "--steps",
        "40",
        "--json",
        str(ev),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    data = json.loads(ev.read_text())
    assert data["controller"] == "cdgmp" and data["backbone"] == "transformer" and data["per_seed"][0]["decide_ms"] > 0
    res = cli(
        "evaluate", "--controller", "cdgmp", "--backbone", "mlp", "--checkpoint", str(out / "model.zip"), "--steps", "5"
    )
    assert res.returncode == 2 and "is a 'transformer' gate; --backbone asked for 'mlp'" in res.stderr
    res = cli("evaluate", "--controller", "cdgmp", "--checkpoint", str(tmp_path / "lane_expert.zip"), "--steps", "5")
    assert res.returncode == 2 and f"no policy at {tmp_path / 'lane_expert.zip'}" in res.stderr


@pytest.mark.long
def test_a_gate_trained_with_several_seeds_is_evaluated_as_one_variant(tmp_path):
    """``--seeds`` writes one seed<S>/ folder per training seed; ``--checkpoint`` of that folder makes every
    (policy, evaluation seed) pair a run of one result."""
    config = tmp_path / "gate.yaml"
    config.write_text(TINY_GATE)
    out = tmp_path / "gates"
    res = cli("train-gate", "--backbone", "mlp", "--seeds", "5-6", "--config", str(config), "--out", str(out),
              "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert [read_metadata(out / f"seed{s}" / "model.zip")["seed"] for s in (5, 6)] == [5, 6]
    ev = tmp_path / "variant.json"
    res = cli("evaluate", "--controller", "cdgmp", "--checkpoint", str(out), "--seeds", "0-1", "--steps", "30",
              "--json", str(ev), "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr
    data = json.loads(ev.read_text())
    policies = [str(out / f"seed{s}" / "model.zip") for s in (5, 6)]
    assert data["policies"] == policies and data["summary"]["runs"] == 4
    assert [(r["policy"], r["seed"]) for r in data["per_seed"]] == [(p, s) for p in policies for s in (0, 1)]
    res = cli("simulate", "--controller", "cdgmp", "--checkpoint", str(out), "--steps", "5")
    assert res.returncode == 2 and "--checkpoint and --experts name 2 policies; this command runs one" in res.stderr
    res = cli("train-gate", "--backbone", "mlp", "--seeds", "6", "--config", str(config), "--out", str(out))
    assert res.returncode == 2 and "seed6/model.zip exists" in res.stderr
    res = cli("train-gate", "--backbone", "cnn", "--config", str(config), "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "invalid choice: 'cnn'" in res.stderr
    res = cli("train-gate", "--safety-threshold", "-1", "--config", str(config), "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "allowed: a number > 0" in res.stderr


@pytest.mark.long
def test_gate_seed_s_trains_on_experts_seed_s(tmp_path):
    """``train-gate --experts E --seeds`` with an experts folder of seeds: each gate drives (in training, and by default
    in evaluation) the experts of its own seed, recorded in its metadata."""
    config = tmp_path / "gate.yaml"
    config.write_text(TINY_GATE)
    experts = tmp_path / "experts"
    for lane in (0, 1):
        for seed in (5, 6):
            shutil.copytree(CHECKPOINT_DIR / f"expert_lane{lane}", experts / f"expert_lane{lane}" / f"seed{seed}",
                            ignore=shutil.ignore_patterns("tb"))  # fmt: skip
    out = tmp_path / "gates"
    res = cli("train-gate", "--backbone", "mlp", "--seeds", "5-6", "--experts", str(experts), "--config", str(config),
              "--out", str(out), "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr
    envs = [read_metadata(out / f"seed{s}" / "model.zip")["config"]["env"] for s in (5, 6)]
    assert [(e["experts_dir"], e["experts_seed"]) for e in envs] == [(str(experts), 5), (str(experts), 6)]
    ev = tmp_path / "variant.json"
    res = cli("evaluate", "--controller", "cdgmp", "--checkpoint", str(out), "--seeds", "0", "--steps", "20",
              "--json", str(ev), "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr
    data = json.loads(ev.read_text())
    assert data["summary"]["runs"] == 2 and "controller_overrides" not in data  # each gate with its own experts
    res = cli("train-gate", "--backbone", "mlp", "--seeds", "6-7", "--experts", str(experts), "--config", str(config),
              "--out", str(tmp_path / "more"))  # fmt: skip
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "training seed 7: the experts in" in res.stderr and "have seeds 5 6" in res.stderr
    assert not (tmp_path / "more").exists()  # refused before any training


TINY_MONOLITHIC = """
seed: 2
ppo: {n_iters: 2, frames_per_batch: 32, num_epochs: 2, minibatch_size: 16, n_workers: 1, checkpoint_every: 1,
  net_arch: [16]}
env:
  max_steps: 40
  scenario: {n_cavs: 2, n_slow: 1}
"""


@pytest.mark.long
def test_train_monolithic_writes_a_checked_checkpoint_the_controller_drives_with(tmp_path):
    config = tmp_path / "monolithic.yaml"
    config.write_text(TINY_MONOLITHIC)
    out = tmp_path / "mono"
    res = cli("train-monolithic", "--config", str(config), "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    meta = read_metadata(out / "model.zip")
    assert meta["kind"] == "monolithic" and meta["observation_size"] == 57 + 57 + 33 and meta["num_timesteps"] == 64
    assert (
        next(iter(meta["observation_schema"])) == "lane0_ego_ring_phase"
        and list(meta["observation_schema"])[-1] == "gate_neighbours"
    )
    assert "Monolithic policy" in (out / "TRAINING.md").read_text()
    ev = tmp_path / "mono.json"
    res = cli(
        "evaluate",
        "--controller",
        "monolithic",
        "--checkpoint",
        str(out / "model.zip"),
        "--seeds",
        "0",
        "--steps",
        "40",
        "--json",
        str(ev),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    data = json.loads(ev.read_text())
    assert data["controller"] == "monolithic" and data["per_seed"][0]["decide_ms"] > 0
    res = cli(
        "evaluate",
        "--controller",
        "monolithic",
        "--backbone",
        "mlp",
        "--checkpoint",
        str(out / "model.zip"),
        "--steps",
        "5",
    )
    assert res.returncode == 2 and "takes no --backbone" in res.stderr
    res = cli("evaluate", "--controller", "cdgmp", "--checkpoint", str(out / "model.zip"), "--steps", "5")
    assert res.returncode == 2 and "holds a 'monolithic' policy" in res.stderr, res.stderr


def test_monolithic_rewards_take_the_lane_the_cav_is_in_as_its_target():
    from comocavs_sumo.base.config import ScenarioConfig
    from comocavs_sumo.base.lanes import current_lanes
    from comocavs_sumo.envs.monolithic_env import LANE_CHOICE_TERMS, MonolithicEnvConfig, MultiAgentMonolithicEnv
    from comocavs_sumo.envs.rewards import REWARD_TERMS

    env = MultiAgentMonolithicEnv(MonolithicEnvConfig(scenario=ScenarioConfig(n_cavs=4, n_slow=2)), seed=5)
    try:
        obs = env.reset()
        assert obs.shape == (4, 147) and env.action_space.shape == (2,)
        lanes = current_lanes(env.snapshot)
        out = env.step(np.tile([[0.6, 0.0]], (4, 1)))
        assert set(out.terms) == set(REWARD_TERMS) | set(LANE_CHOICE_TERMS)
        assert np.allclose(out.rewards, np.sum(list(out.terms.values()), axis=0))
        changed = current_lanes(out.snapshot) != lanes
        assert np.array_equal(out.terms["lane_change"] != 0, changed)
        # Driving straight ahead along the lane it is in costs (almost) no reference deviation.
        assert np.all(out.terms["reference_deviation"] > -0.5)
        assert np.all(out.terms["forward_progress"] > 0)
    finally:
        env.close()


def test_the_training_record_says_when_a_simulation_was_restarted(tmp_path):
    """A run whose simulation worker died went on with a fresh simulation of another seed: its TRAINING.md says so,
    and a run without restarts has no such line (the records that ship stay as they were)."""
    from comocavs_sumo.learning.training import GateTrainingConfig, TrainingReport, training_summary

    def record(restarts: float) -> str:
        row = {"timesteps": 4096, "ep_rew_mean": -1.0, "rates/collisions_per_1k_steps": 0.0,
               "rates/departures_per_1k_steps": 0.0, "workers/restarts": restarts,
               "time/env_steps_per_s": 1.0}  # fmt: skip
        report = TrainingReport(tmp_path, tmp_path / "model.zip", 4096, 1.0, 1.0, [row], "gate")
        return training_summary(GateTrainingConfig(), report, "comocavs train-gate", "gate")

    assert "simulation restarts" not in record(0.0)
    assert "- simulation restarts: 2 (" in record(2.0)


@pytest.mark.long  # three evaluations beside a two-iteration training
def test_training_evaluates_its_deterministic_policy_as_it_trains(trained, tmp_path):
    """``--eval-every 1``: the policy of the start, of each iteration and of the end, saved and evaluated on a fixed
    scenario against LC2013 (a row each); the training itself is the same run as without the evaluations (same
    config and seed), and a row's figures are those of ``evaluate`` on its saved policy."""
    import torch

    config, _ = trained
    out, plain = tmp_path / "evaluated", tmp_path / "plain"  # (the module's own run may be changed by other tests)
    evaluations = ["--eval-every", "1", "--eval-scenarios", "default", "--eval-seeds", "900", "--eval-steps", "60"]
    for folder, extra in ((out, evaluations), (plain, [])):
        res = cli("train-expert", "--lane", "1", "--config", str(config), "--out", str(folder), "--no-progress", *extra)
        assert res.returncode == 0, res.stderr
    weights = load_policy(out / "model.zip", "expert", 57, lane=1).state_dict()
    reference = load_policy(plain / "model.zip", "expert", 57, lane=1).state_dict()
    assert all(torch.equal(weights[k], reference[k]) for k in reference)
    rows = read_curve(out / "evaluation_curve.csv")
    assert [int(r["timesteps"]) for r in rows] == [0, 64, 128]
    assert sorted(p.name for p in (out / "evaluations").glob("*.zip")) == ["step0.zip", "step128.zip", "step64.zip"]
    final = load_policy(out / "evaluations" / "step128.zip", "expert", 57, lane=1).state_dict()
    assert all(torch.equal(final[k], weights[k]) for k in weights)
    figures = {}
    for controller, extra in (
        ("expert", ["--lane", "1", "--checkpoint", str(out / "evaluations" / "step64.zip")]),
        ("sumo-lc2013", ["--n-slow", "0"]),
    ):  # the traffic the expert runs on: its defaults
        done = cli("evaluate", "--controller", controller, *extra, "--scenario", "default", "--seeds", "900",
                   "--steps", "60", "--no-progress", "--json", str(tmp_path / f"{controller}.json"))  # fmt: skip
        assert done.returncode == 0, done.stderr
        figures[controller] = json.loads((tmp_path / f"{controller}.json").read_text())["per_seed"][0]
    assert rows[1]["mean_speed"] == figures["expert"]["mean_speed"]
    assert rows[1]["collisions_per_run"] == figures["expert"]["collisions"]
    assert rows[1]["speed_ratio_to_lc2013"] == figures["expert"]["mean_speed"] / figures["sumo-lc2013"]["mean_speed"]
    assert "| 128 |" in (out / "TRAINING.md").read_text()
