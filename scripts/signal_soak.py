"""A soak of stop signals: long commands stopped by a random signal at a random time, then resumed or run again.

    .venv/bin/python scripts/signal_soak.py [--minutes 20] [--seed 0] [--out DIR] [--json soak.json]

Every round picks a command at random (an expert's or a gate's training, an evaluation on two worker processes, a
suite, a Ray sweep of two trainings), starts it in a session of its own, sends SIGINT or SIGTERM after a random
delay and checks the stop: exit status 128 + the signal, the last line ``comocavs: stopped by ...``, no process of
the run left (SUMO, workers, Ray), no temp file, no output of an evaluation. Then it resumes a training
(``--resume``, the same command) or runs an evaluation again, to its end, and checks that every output is complete
and every training at its total steps with one curve row per iteration. Exit status 1 when a check fails; the
rounds are written to ``--json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from processes import alive, descendants  # noqa: E402  (the tests' /proc helpers)

from comocavs_sumo.learning.checkpoints import latest_checkpoint  # noqa: E402

COMOCAVS = [sys.executable, "-m", "comocavs_sumo.cli"]
TEMP = re.compile(r"^\..+\.(tmp\..+|parts-\w{8}|\w{8})$")
"""The names of the project's atomic writer's temp files and folders."""
RAY_MARKERS = ("raylet", "gcs_server", "ray::", "default_worker.py")
TINY_PPO = {"frames_per_batch": 128, "minibatch_size": 64, "num_epochs": 2, "checkpoint_every": 5, "n_iters": 60}


def training(kind: str, *args: str) -> Callable[[Path], dict]:
    """A training of ``kind`` with its config file made small (a few seconds an iteration), periodic checkpoints."""

    def make(folder: Path) -> dict:
        cfg = yaml.safe_load((ROOT / "training" / "configs" / f"{kind}.yaml").read_text())
        cfg.pop("presets", None)
        cfg["ppo"].update({**TINY_PPO, "frames_per_batch": 256, "minibatch_size": 128, "n_iters": 24, "n_workers": 1})
        cfg["env"]["scenario"].update({"n_cavs": 4, "n_slow": 1})
        config, out = folder / f"{kind}.yaml", folder / kind
        config.write_text(yaml.safe_dump(cfg))
        return {"args": [f"train-{kind}", *args, "--config", str(config), "--out", str(out), "--no-progress"],
                "models": [out], "outputs": []}  # fmt: skip

    return make


def evaluation(folder: Path) -> dict:
    json_out, trace = folder / "eval.json", folder / "trace.csv"
    args = ["evaluate", "--controller", "cdgmp", "--seeds", "0-3", "--steps", "800", "--workers", "2"]
    return {"args": [*args, "--json", str(json_out), "--trace", str(trace), "--no-progress"], "models": [],
            "outputs": [json_out, trace]}  # fmt: skip


def suite(folder: Path) -> dict:
    outs = [folder / "suite.json", folder / "suite.md", folder / "suite.png"]
    args = ["suite", "--scenarios", "default", "dense", "--controllers", "rule", "sumo-lc2013", "--seeds", "0-1",
            "--steps", "600", "--workers", "2", "--json", str(outs[0]), "--markdown", str(outs[1]), "--plot",
            str(outs[2]), "--no-progress"]  # fmt: skip
    return {"args": args, "models": [], "outputs": outs}


def sweep(folder: Path) -> dict:
    grid = folder / "grid.yaml"
    trial = {"kind": "expert", "lanes": [0, 1], "workers": 0,
             "overrides": {"ppo": TINY_PPO, "env": {"scenario": {"n_cavs": 4, "n_slow": 1}}}}  # fmt: skip
    grid.write_text(json.dumps({"name": "soak", "trials": [trial]}))  # JSON is YAML
    out = folder / "sweep"
    return {"args": ["sweep", "--grid", str(grid), "--out", str(out), "--no-progress"],
            "models": [out / "expert_lane0", out / "expert_lane1"], "outputs": []}  # fmt: skip


COMMANDS: dict[str, Callable[[Path], dict]] = {
    "train-expert": training("expert", "--lane", "0"),
    "train-gate": training("gate", "--backbone", "mlp"),
    "evaluate": evaluation,
    "suite": suite,
    "sweep": sweep,
}


def run(args: list[str], signum: int | None, delay: float) -> dict:
    """Run a command in a session of its own; with ``signum``, send it after ``delay`` s (if it still runs)."""
    started = time.monotonic()
    proc = subprocess.Popen([*COMOCAVS, *args], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # fmt: skip
    seen: dict[int, tuple[int, str]] = {}
    signalled = False
    while proc.poll() is None:
        seen.update(descendants(proc.pid))
        if signum is not None and not signalled and time.monotonic() - started >= delay:
            proc.send_signal(signum)
            signalled = True
        time.sleep(0.2)
    stderr = proc.stderr.read() if proc.stderr else ""
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and [pid for pid in seen if alive(pid)]:
        time.sleep(0.5)
    left = sorted(cmd[:120] for pid, (_, cmd) in seen.items() if alive(pid))
    for pid in seen:  # leave nothing running for the next round, whatever the checks say
        if alive(pid):
            os.kill(pid, signal.SIGKILL)
    return {"status": proc.returncode, "signalled": signalled, "wall_s": round(time.monotonic() - started, 1),
            "last_line": (stderr.strip().splitlines() or [""])[-1], "processes_left": left}  # fmt: skip


def ray_processes() -> set[tuple[int, str]]:
    """Every Ray process on this machine (a node's raylet and GCS, workers), wherever its parent went."""
    found = set()
    for entry in Path("/proc").iterdir():
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode() if entry.name.isdigit() else ""
        except OSError:
            continue
        if any(marker in cmd for marker in RAY_MARKERS) and alive(int(entry.name)):
            found.add((int(entry.name), cmd[:120]))
    return found


def temp_files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*") if TEMP.match(p.name))


def training_problems(model_dir: Path) -> list[str]:
    """A finished training: its total steps, and one curve row per iteration, none repeated or lost."""
    meta_path = model_dir / "model.json"
    if not meta_path.is_file():
        return [f"{model_dir}: no model.json"]
    meta = json.loads(meta_path.read_text())
    frames = meta["config"]["ppo"]["frames_per_batch"]
    with open(model_dir / "training_curve.csv", newline="") as fh:
        steps = [int(float(row["timesteps"])) for row in csv.DictReader(fh)]
    want = list(range(frames, meta["num_timesteps"] + 1, frames))
    return [] if steps == want else [f"{model_dir}: curve at {steps[:3]}...{steps[-3:]}, want {len(want)} rows"]


def soak_round(index: int, name: str, rng: random.Random, out: Path, ray_before: set) -> dict:
    folder = out / f"round{index:02d}_{name}"
    folder.mkdir(parents=True)
    spec = COMMANDS[name](folder)
    signum = rng.choice((signal.SIGINT, signal.SIGTERM))
    delay = rng.uniform(8.0, 45.0)
    stop = run(spec["args"], signum, delay)
    problems = []
    if stop["status"] != 128 + signum and (stop["signalled"] or stop["status"] != 0):
        problems.append(f"stopped run: exit status {stop['status']}, want {128 + signum}")
    if stop["status"] == 128 + signum and not stop["last_line"].startswith(f"comocavs: stopped by {signum.name}"):
        problems.append(f"stopped run: last line {stop['last_line']!r}")
    if stop["processes_left"]:
        problems.append(f"stopped run left processes: {stop['processes_left']}")
    if stop["status"] != 0 and [p for p in spec["outputs"] if p.exists()]:
        problems.append(f"stopped run wrote outputs: {[str(p) for p in spec['outputs'] if p.exists()]}")
    problems += [f"stopped run left a temp file: {t}" for t in temp_files(folder)]
    resumable = spec["models"] and (name == "sweep" or latest_checkpoint(spec["models"][0]).is_file())
    again_args = spec["args"] + (
        ["--resume"] if resumable else []
    )  # a training stopped before its first boundary starts anew
    again = run(again_args, None, 0.0) if stop["status"] != 0 else None
    if again is not None:
        if again["status"] != 0:
            problems.append(f"second run: exit status {again['status']}: {again['last_line']}")
        if again["processes_left"]:
            problems.append(f"second run left processes: {again['processes_left']}")
    problems += [f"missing output {p}" for p in spec["outputs"] if not p.is_file() or p.stat().st_size == 0]
    for model_dir in spec["models"]:
        problems += training_problems(model_dir)
    problems += [f"temp file left: {t}" for t in temp_files(folder)]
    time.sleep(1.0)
    problems += [f"Ray process left: {cmd}" for _, cmd in sorted(ray_processes() - ray_before)]
    return {"round": index, "command": name, "signal": signum.name, "delay_s": round(delay, 1), "stop": stop,
            "again": again,
            "problems": problems}  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=20.0, help="start rounds until this much time has passed")
    parser.add_argument("--seed", type=int, default=0, help="seed of the choice of commands, signals and delays")
    parser.add_argument("--out", type=Path, default=Path("runs/signal_soak"), help="folder of the rounds' outputs")
    parser.add_argument("--json", type=Path, help="write the rounds as JSON")
    args = parser.parse_args()
    # A shell starts background jobs with SIGINT ignored, and an ignored signal stays ignored in every child (the
    # commands respect that): the commands under test get SIGINT as a terminal's Ctrl-C would give it.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    out = args.out.resolve()
    if out.exists() and any(out.iterdir()):
        parser.error(f"--out {out} is not empty; give a new folder")
    rng = random.Random(args.seed)
    rounds, start, ray_before = [], time.monotonic(), ray_processes()
    while time.monotonic() - start < args.minutes * 60:
        name = rng.choice(sorted(COMMANDS))
        result = soak_round(len(rounds), name, rng, out, ray_before)
        rounds.append(result)
        stop = result["stop"]
        again = f"exit {result['again']['status']}" if result["again"] else "-"
        print(f"round {result['round']:2d} {name:12s} {result['signal']} at {result['delay_s']:4.1f} s: exit "
              f"{stop['status']} after {stop['wall_s']:5.1f} s; then {again}; {len(result['problems'])} problem(s) "
              f"{result['problems'][:2]}", flush=True)  # fmt: skip
    failed = [r for r in rounds if r["problems"]]
    summary = {"minutes": round((time.monotonic() - start) / 60, 1), "rounds": len(rounds), "failed": len(failed),
               "rounds_detail": rounds}  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(summary, indent=1))
    print(f"{len(rounds)} rounds in {summary['minutes']} min, {len(failed)} with problems")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
