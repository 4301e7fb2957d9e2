"""A real two-node Ray cluster on this machine's loopback address (1 CPU per node, stopped at the end): evaluations
through it equal local ones, a sweep survives a killed trial process, and a stopped sweep resumes where it stopped."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from processes import alive, descendants
from ray_nodes import loopback_cluster

from comocavs_sumo.base.paths import SOURCE_ROOT
from comocavs_sumo.learning.checkpoints import EXPERT_KIND, GATE_KIND, MODEL_FILE, latest_checkpoint, load_policy
from comocavs_sumo.learning.sweep import load_grid

pytestmark = [pytest.mark.sumo, pytest.mark.long]  # Ray clusters, sweeps: the long tier

BIN = Path(sys.executable).parent
TINY_PPO = {"frames_per_batch": 128, "minibatch_size": 64, "num_epochs": 1, "checkpoint_every": 1}
TINY_ENV = {"scenario": {"n_cavs": 4, "n_slow": 1}}


LOOPBACK = {"127.0.0.1", "::1", "::ffff:127.0.0.1"}


def test_an_embedded_session_listens_on_loopback_only():
    import ray  # imported before the session, as any user's code may have: the session holds anyway

    from comocavs_sumo.base.cluster import ray_session

    with ray_session(num_cpus=1) as resources:
        assert resources["CPU"] == 1
        assert ray.get(ray.remote(lambda: ray.util.get_node_ip_address()).remote()) == "127.0.0.1"
        listening = ray_listen_addresses()
    assert listening and {name: a - LOOPBACK for name, a in listening.items() if a - LOOPBACK} == {}


@pytest.fixture(scope="module")
def cluster():
    """Two Ray nodes of 1 CPU each, both at 127.0.0.1 and listening on loopback only (see
    :func:`ray_nodes.loopback_cluster`); shut down at the end."""
    with loopback_cluster() as (nodes, _):
        yield nodes.address


def _listening_sockets() -> dict[int, set[str]]:
    """Socket inode -> local addresses of every listening TCP socket of this machine (from /proc/net)."""
    found: dict[int, set[str]] = {}
    for table, width in (("tcp", 8), ("tcp6", 32)):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] != "0A":  # LISTEN
                continue
            raw = fields[1].split(":")[0]
            if width == 8:
                address = socket.inet_ntop(socket.AF_INET, bytes.fromhex(raw)[::-1])
            else:
                words = b"".join(bytes.fromhex(raw[i : i + 8])[::-1] for i in range(0, 32, 8))
                address = socket.inet_ntop(socket.AF_INET6, words)
            found.setdefault(int(fields[9]), set()).add(address)
    return found


def ray_listen_addresses() -> dict[str, set[str]]:
    """Process name -> the addresses its listening sockets are bound to, for every Ray process of this machine."""
    sockets = _listening_sockets()
    out: dict[str, set[str]] = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            if "ray" not in cmd:
                continue
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    for address in sockets.get(int(target[8:-1]), ()):
                        out.setdefault(f"{proc.name} {cmd[:60]}", set()).add(address)
        except OSError:  # a process that ended meanwhile
            continue
    return out


def test_the_cluster_listens_on_loopback_only(cluster):
    listening = ray_listen_addresses()
    assert listening  # the GCS and raylets of both nodes are found
    assert {name: a - LOOPBACK for name, a in listening.items() if a - LOOPBACK} == {}


def _comocavs(*args: str, cwd: Path, **popen) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "comocavs"), *args], cwd=cwd, text=True, **popen)


def _assert_same_results(a: Path, b: Path) -> None:
    """The project's own comparison of two result files (every number; timings aside)."""
    same = subprocess.run(
        [sys.executable, str(SOURCE_ROOT / "scripts/same_results.py"), str(a), str(b)], capture_output=True, text=True
    )
    assert same.returncode == 0, same.stdout + same.stderr


def test_an_evaluation_on_the_cluster_equals_the_local_one(cluster, tmp_path):
    run = ("evaluate", "--controller", "cdgmp", "--seeds", "0", "1", "--steps", "120", "--no-progress")
    for where, extra in (("ray", ("--ray", cluster)), ("local", ())):
        done = _comocavs(
            *run, *extra, "--json", str(tmp_path / f"{where}.json"), "--trace", str(tmp_path / f"{where}.csv"),
            cwd=tmp_path,
        )  # fmt: skip
        assert done.wait(timeout=600) == 0
    assert (tmp_path / "ray.csv").read_bytes() == (tmp_path / "local.csv").read_bytes()  # the traces, byte for byte
    _assert_same_results(tmp_path / "ray.json", tmp_path / "local.json")


def test_a_comparison_on_the_cluster_equals_the_local_one(cluster, tmp_path):
    run = ("compare", "--controllers", "rule", "sumo-lc2013", "--seeds", "3", "4", "--steps", "100", "--no-progress")
    for where, extra in (("ray", ("--ray", cluster)), ("local", ("--workers", "2"))):
        assert _comocavs(*run, *extra, "--json", str(tmp_path / f"{where}.json"), cwd=tmp_path).wait(timeout=600) == 0
    _assert_same_results(tmp_path / "ray.json", tmp_path / "local.json")


def test_a_sweep_on_the_cluster_survives_a_killed_trial(cluster, tmp_path):
    grid_path = tmp_path / "tiny.yaml"
    out = tmp_path / "out"
    grid_path.write_text(
        yaml.safe_dump(
            {
                "name": "tiny",
                "max_failures": 2,
                "trials": [
                    {"kind": EXPERT_KIND, "lanes": [0, 1], "workers": 0,
                     "overrides": {"ppo": {**TINY_PPO, "n_iters": 30}, "env": TINY_ENV}},
                    {"kind": GATE_KIND, "backbones": ["mlp"], "preset": "fast", "workers": 0,
                     "overrides": {"ppo": {**TINY_PPO, "n_iters": 3}, "env": TINY_ENV}},
                ],
            }
        )
    )  # fmt: skip
    log = out / "sweeps" / "tiny" / "trials.jsonl"
    sweep = _comocavs(
        "sweep", "--grid", str(grid_path), "--address", cluster, "--out", str(out), "--no-progress",
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    killed = None
    deadline = time.time() + 300
    try:
        while killed is None and time.time() < deadline and sweep.poll() is None:
            time.sleep(0.2)
            events = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
            done = {e["trial"] for e in events if e["event"] == "finish"}
            for event in events:
                if event["event"] == "start" and event["trial"] not in done:
                    if latest_checkpoint(out / event["trial"]).is_file():
                        os.kill(event["pid"], signal.SIGKILL)  # the trial's Ray worker process, mid-training
                        killed = event["trial"]
                        break
        output, _ = sweep.communicate(timeout=900)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    assert killed is not None, "no trial was caught mid-training"
    assert sweep.returncode == 0, output[-3000:]
    events = [json.loads(line) for line in log.read_text().splitlines()]
    grid = load_grid(grid_path, out)
    for trial in grid.trials:
        mine = [e["event"] for e in events if e["trial"] == trial.name]
        assert mine.count("finish") == 1, (trial.name, mine)  # no trial ran twice to completion
        model = Path(trial.out_dir) / MODEL_FILE
        meta = json.loads(model.with_suffix(".json").read_text())
        assert meta["num_timesteps"] == trial.total()
        load_policy(model, trial.kind, meta["observation_size"], meta.get("lane"))
    assert "resume" in [e["event"] for e in events if e["trial"] == killed]  # retried from its checkpoint
    results = json.loads((out / "sweeps" / "tiny" / "results.json").read_text())
    assert [r["status"] for r in results["trials"]] == ["finished"] * 3

    again = _comocavs(
        "sweep", "--grid", str(grid_path), "--address", cluster, "--out", str(out), "--resume", "--no-progress",
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    output, _ = again.communicate(timeout=600)
    assert again.returncode == 0, output[-3000:]
    rerun = [json.loads(line) for line in log.read_text().splitlines()][len(events) :]
    assert not [e for e in rerun if e["event"] in ("start", "resume", "finish")]  # nothing that finished re-ran


def _recorded_failures(grid, trial: str) -> int:
    """How often Ray Tune recorded trial ``trial`` as failed (its error file has one "Failure #" entry per failure)."""
    return sum(path.read_text().count("Failure #") for path in grid.log_dir.glob(f"tune/*/{trial}/error.txt"))


@pytest.mark.parametrize("signum", (signal.SIGTERM, signal.SIGINT))
def test_a_stopped_sweep_saves_its_trials_and_resume_continues(cluster, tmp_path, signum):
    """A stop signal to an embedded sweep mid-training: each running trial saves a checkpoint at its next iteration
    boundary, the sweep exits 128 + signal with one line naming them and leaves no Ray process or stop request
    behind; ``--resume`` ends every trial at its total steps, one curve row per iteration (none repeated or lost).
    The cluster on this machine (``cluster``) is not joined: an embedded sweep runs a Ray of its own."""
    grid_path, out = tmp_path / "tiny.yaml", tmp_path / "out"
    iterations = 40
    grid_path.write_text(
        yaml.safe_dump(
            {"name": "tiny", "trials": [{"kind": EXPERT_KIND, "lanes": [0, 1], "workers": 0,
                                         "overrides": {"ppo": {**TINY_PPO, "n_iters": iterations}, "env": TINY_ENV}}]}
        )
    )  # fmt: skip
    grid = load_grid(grid_path, out)
    log = grid.log_dir / "trials.jsonl"
    run = ("sweep", "--grid", str(grid_path), "--out", str(out), "--no-progress")
    sweep = _comocavs(*run, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.time() + 300
        while time.time() < deadline and sweep.poll() is None:
            if all(latest_checkpoint(Path(t.out_dir)).is_file() for t in grid.trials):
                break  # both trials are mid-training
            time.sleep(0.2)
        ray_processes = descendants(sweep.pid)
        sweep.send_signal(signum)
        stdout, stderr = sweep.communicate(timeout=300)
    finally:
        if sweep.poll() is None:
            os.killpg(sweep.pid, signal.SIGKILL)
    assert sweep.returncode == 128 + signum, stdout + stderr
    name = signal.Signals(signum).name
    assert (
        stderr.strip().splitlines()[-1].startswith(f"comocavs: stopped by {name}; stage experts: 2 trial(s) saved")
    ), stderr
    events = [json.loads(line) for line in log.read_text().splitlines()]
    stopped = {e["trial"]: e["timesteps"] for e in events if e["event"] == "stopped"}
    assert sorted(stopped) == sorted(t.name for t in grid.trials)
    for trial in grid.trials:
        saved = json.loads(latest_checkpoint(Path(trial.out_dir)).with_suffix(".json").read_text())
        assert 0 < stopped[trial.name] == saved["num_timesteps"] < trial.total()
    deadline = time.time() + 30
    while time.time() < deadline and [pid for pid in ray_processes if alive(pid)]:
        time.sleep(0.5)
    assert {pid: ray_processes[pid] for pid in ray_processes if alive(pid)} == {}
    assert not (grid.log_dir / "STOP").exists()

    again = _comocavs(*run, "--resume", cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    output, _ = again.communicate(timeout=600)
    assert again.returncode == 0, output[-3000:]
    events = [json.loads(line) for line in log.read_text().splitlines()]
    frames = TINY_PPO["frames_per_batch"]
    for trial in grid.trials:
        mine = [e for e in events if e["trial"] == trial.name]
        # A worker that dies mid-training (SUMO once segfaulted in MSLCHelper::getRoundaboutDistBonus here) is
        # retried from the trial's last checkpoint: one more resume per failure Ray Tune recorded, and the curve
        # below still has every iteration once.
        retries = _recorded_failures(grid, trial.name)
        assert [e["event"] for e in mine] == ["start", "stopped", "resume"] + ["resume"] * retries + ["finish"], mine
        assert mine[2]["from_timesteps"] == stopped[trial.name]
        model = Path(trial.out_dir) / MODEL_FILE
        assert (
            json.loads(model.with_suffix(".json").read_text())["num_timesteps"] == trial.total() == iterations * frames
        )
        curve = (Path(trial.out_dir) / "training_curve.csv").read_text().splitlines()[1:]
        assert [float(row.split(",")[0]) for row in curve] == [frames * k for k in range(1, iterations + 1)]
