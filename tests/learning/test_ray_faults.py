"""A lost node: a real two-node Ray cluster on this machine's loopback address whose worker node is killed without
warning (its raylet and every process of it, as a machine that goes away) while a command runs on the cluster. An
evaluation and a suite finish with every seed, the numbers and traces of a local run, and name the seeds run again;
a sweep's trial on the lost node resumes from its last checkpoint on the other node, and the other trial ends as in
an undisturbed sweep. Each cluster is this module's own, since the node is gone after the test."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from processes import descendants
from ray_nodes import loopback_cluster, raylet_pid, workers_of

from comocavs_sumo.base.paths import SOURCE_ROOT
from comocavs_sumo.learning.checkpoints import EXPERT_KIND, MODEL_FILE, latest_checkpoint, load_policy
from comocavs_sumo.learning.sweep import load_grid

pytestmark = [pytest.mark.sumo, pytest.mark.long]  # Ray clusters: the long tier

BIN = Path(sys.executable).parent


@pytest.fixture
def nodes():
    """(the cluster, its worker node): a head and a worker of 1 CPU each; shut down at the end."""
    with loopback_cluster() as (cluster, (worker,)):
        yield cluster, worker


def _comocavs(*args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [str(BIN / "comocavs"), *args], cwd=cwd, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )


def _kill_node_when(cluster: Any, worker: Any, proc: subprocess.Popen, busy: Any, timeout_s: float = 300) -> None:
    """Kill ``worker`` (SIGKILL to its raylet and all its processes, no goodbye to the cluster) as soon as ``busy()``
    says it runs the work the test wants lost; fails if that does not happen while ``proc`` runs."""
    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        if busy():
            cluster.remove_node(worker, allow_graceful=False)
            return
        time.sleep(0.2)
    proc.kill()
    pytest.fail(f"the worker node never ran the work to lose: {proc.communicate()}")


def _without(data: Any, key: str) -> Any:
    """A JSON value with every ``key`` entry removed, at any depth."""
    if isinstance(data, dict):
        return {k: _without(v, key) for k, v in data.items() if k != key}
    if isinstance(data, list):
        return [_without(v, key) for v in data]
    return data


def _assert_same_results(a: Path, b: Path) -> None:
    """The project's own comparison of two result files (every number; timings aside)."""
    same = subprocess.run(
        [sys.executable, str(SOURCE_ROOT / "scripts/same_results.py"), str(a), str(b)], capture_output=True, text=True
    )
    assert same.returncode == 0, same.stdout + same.stderr


def _lost_seed_run(nodes: Any, tmp_path: Path, command: list[str], trace: bool) -> tuple[str, dict]:
    """Run ``command`` on the cluster, kill the worker node while it drives a seed: the command's stdout and JSON."""
    cluster, worker = nodes
    out = ["--json", str(tmp_path / "ray.json"), *(["--trace", str(tmp_path / "ray.csv")] if trace else [])]
    proc = _comocavs(*command, "--ray", cluster.address, *out, cwd=tmp_path)
    _kill_node_when(cluster, worker, proc, lambda: workers_of(worker, "ray::_ray_seed"))
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr[-3000:]
    return stdout, json.loads((tmp_path / "ray.json").read_text())


def test_an_evaluation_whose_node_is_lost_finishes_with_the_local_numbers(nodes, tmp_path):
    run = ["evaluate", "--controller", "rule", "--seeds", "0", "1", "--steps", "2000", "--no-progress"]
    stdout, hit = _lost_seed_run(nodes, tmp_path, run, trace=True)
    rerun = hit.pop("rerun_seeds")
    assert len(rerun) == 1 and rerun[0] in (0, 1), rerun  # the seed that ran on the lost node, run on the head
    assert f"seeds run again from the start: {rerun[0]} (" in stdout
    local = _comocavs(*run, "--json", str(tmp_path / "local.json"), "--trace", str(tmp_path / "local.csv"),
                      cwd=tmp_path)  # fmt: skip
    assert local.wait(timeout=600) == 0
    (tmp_path / "ray.json").write_text(json.dumps(hit))
    _assert_same_results(tmp_path / "ray.json", tmp_path / "local.json")
    assert (tmp_path / "ray.csv").read_bytes() == (tmp_path / "local.csv").read_bytes()


def test_a_suite_whose_node_is_lost_finishes_with_the_local_numbers(nodes, tmp_path):
    run = ["suite", "--scenarios", "default", "--controllers", "rule", "sumo-lc2013", "--seeds", "2", "3",
           "--steps", "1500", "--no-progress"]  # fmt: skip
    stdout, hit = _lost_seed_run(nodes, tmp_path, run, trace=False)
    results = hit["scenarios"]["default"]["results"]
    rerun = {label: r["rerun_seeds"] for label, r in results.items() if "rerun_seeds" in r}
    assert sum(len(seeds) for seeds in rerun.values()) == 1, rerun  # the one seed the lost node was driving
    ((label, (seed,)),) = rerun.items()
    assert f"seeds run again from the start: default {label}: {seed} (" in stdout
    local = _comocavs(*run, "--workers", "2", "--json", str(tmp_path / "local.json"), cwd=tmp_path)
    assert local.wait(timeout=600) == 0
    (tmp_path / "ray.json").write_text(json.dumps(_without(hit, "rerun_seeds")))
    _assert_same_results(tmp_path / "ray.json", tmp_path / "local.json")


TINY_PPO = {"frames_per_batch": 128, "minibatch_size": 64, "num_epochs": 1, "checkpoint_every": 1, "n_iters": 30}


def test_a_sweep_trial_whose_node_is_lost_resumes_on_the_other_node(nodes, tmp_path):
    """Two expert trials, one per node: the worker node is killed once its trial has saved a checkpoint. That trial
    resumes from its checkpoint on the head node and reaches its total steps; the other trial's model and curve are
    those of the same sweep undisturbed (run embedded here, after)."""
    cluster, worker = nodes
    grid = {"name": "tiny", "max_failures": 2, "trials": [
        {"kind": EXPERT_KIND, "lanes": [0, 1], "workers": 0,
         "overrides": {"ppo": TINY_PPO, "env": {"scenario": {"n_cavs": 4, "n_slow": 1}}}}]}  # fmt: skip
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(grid))
    out, quiet_out = tmp_path / "out", tmp_path / "quiet"
    log = out / "sweeps" / "tiny" / "trials.jsonl"

    def events() -> list[dict]:
        return [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []

    lost: list[str] = []

    def on_worker_with_checkpoint() -> bool:
        below = descendants(raylet_pid(worker))
        for event in events():
            started_here = event["event"] == "start" and event["pid"] in below
            if started_here and latest_checkpoint(out / event["trial"]).is_file():
                lost.append(event["trial"])
                return True
        return False

    sweep = _comocavs("sweep", "--grid", "tiny.yaml", "--address", cluster.address, "--out", str(out), "--no-progress",
                      cwd=tmp_path)  # fmt: skip
    _kill_node_when(cluster, worker, sweep, on_worker_with_checkpoint)
    _, stderr = sweep.communicate(timeout=900)
    assert sweep.returncode == 0, stderr[-3000:]
    trials = load_grid(tmp_path / "tiny.yaml", out).trials
    for trial in trials:
        mine = [e["event"] for e in events() if e["trial"] == trial.name]
        assert mine == (["start", "resume", "finish"] if trial.name == lost[0] else ["start", "finish"]), mine
        meta = json.loads((Path(trial.out_dir) / MODEL_FILE).with_suffix(".json").read_text())
        assert meta["num_timesteps"] == trial.total()
    quiet = _comocavs("sweep", "--grid", "tiny.yaml", "--out", str(quiet_out), "--no-progress", cwd=tmp_path)
    assert quiet.wait(timeout=900) == 0, quiet.communicate()
    (other,) = [t for t in trials if t.name != lost[0]]
    (undisturbed,) = [t for t in load_grid(tmp_path / "tiny.yaml", quiet_out).trials if t.name == other.name]
    for name in (MODEL_FILE, "training_curve.csv"):
        assert _comparable(Path(other.out_dir) / name) == _comparable(Path(undisturbed.out_dir) / name), name


def _comparable(path: Path) -> Any:
    """What of a trial's output does not depend on the machine's load: a policy's weights, a curve without timings."""
    if path.suffix == ".zip":
        meta = json.loads(path.with_suffix(".json").read_text())
        policy = load_policy(path, EXPERT_KIND, meta["observation_size"], meta.get("lane"))
        return {name: value.tolist() for name, value in policy.state_dict().items()}
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if not k.startswith("time/")} for row in csv.DictReader(fh)]
