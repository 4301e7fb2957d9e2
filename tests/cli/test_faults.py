"""Faults of the machine, not of the input: a full disk, stop signals, leftovers of killed runs (all real)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from processes import descendants, running_in_group

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "comocavs_sumo.cli", *args], capture_output=True, text=True, cwd=cwd)


@contextmanager
def _tmpfs(mount: Path, options: str) -> Iterator[Path]:
    """A real tmpfs mounted at ``mount`` for the block (mounting needs root, as CI runs; skips elsewhere)."""
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs ({options}) here ({done.stderr.decode().strip()}); CI runs this as root")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=True)


@pytest.fixture
def full_disk(tmp_path):
    """A real file system of 200 KB, full."""
    with _tmpfs(tmp_path / "full", "size=200k") as mount:
        with open(mount / "filler", "wb", buffering=0) as fh:  # to the last block
            try:
                while True:
                    fh.write(b"\0" * 4096)
            except OSError:
                pass
        yield mount


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_full_disk_is_one_line_and_no_output_lands(full_disk, tmp_path):
    common = ["evaluate", "--controller", "rule", "--seeds", "1", "--steps", "300", "--no-progress"]
    res = cli(*common, "--trace", str(full_disk / "t.csv"), "--json", str(full_disk / "r.json"))
    assert res.returncode != 0 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith(f"comocavs: error: cannot write {full_disk / 't.csv'}: No space left on device")
    assert _files(full_disk) == ["filler"]  # no temp file, nothing half-written
    # The trace fits elsewhere, the JSON does not: neither lands (a run's outputs land together or not at all).
    elsewhere = tmp_path / "out"
    elsewhere.mkdir()
    for args in (["--workers", "1"], ["--seeds", "1", "2", "--workers", "2"]):  # the trace written here, or merged
        res = cli(*common, *args, "--trace", str(elsewhere / "t.csv"), "--json", str(full_disk / "r.json"))
        assert res.returncode != 0 and res.stderr.count("\n") == 1, res.stderr
        assert f"cannot write {full_disk / 'r.json'}: No space left on device" in res.stderr
        assert res.stderr.rstrip().endswith("no output of this run was written")
        assert _files(elsewhere) == [] and _files(full_disk) == ["filler"]


@pytest.fixture
def read_only(tmp_path):
    """A real read-only file system."""
    with _tmpfs(tmp_path / "ro", "ro,size=200k") as mount:
        yield mount


@pytest.fixture
def forbidden(tmp_path):
    """A folder the command may not write in (mode 555), and how to run the command: root writes anywhere, so as
    root the command runs without the capability that lets it (``setpriv``, of util-linux)."""
    folder = tmp_path / "forbidden"
    folder.mkdir()
    folder.chmod(0o555)
    prefix = []
    if os.getuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("root writes in any folder, and setpriv (util-linux) is not here to drop that right")
        prefix = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search"]
    try:
        yield folder, prefix
    finally:
        folder.chmod(0o755)


@pytest.mark.parametrize("fault", ("read_only", "forbidden"))
def test_a_read_only_or_forbidden_output_is_one_line(fault, request, tmp_path):
    if fault == "read_only":
        folder, prefix, cause = request.getfixturevalue("read_only"), [], "Read-only file system"
    else:
        (folder, prefix), cause = request.getfixturevalue("forbidden"), "Permission denied"
    elsewhere = tmp_path / "out"
    elsewhere.mkdir()
    args = ("evaluate", "--controller", "rule", "--seeds", "1", "--steps", "50", "--no-progress")
    res = subprocess.run(
        [*prefix, sys.executable, "-m", "comocavs_sumo.cli", *args, "--trace", str(elsewhere / "t.csv"),
         "--json", str(folder / "r.json")],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert res.returncode != 0 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith(f"comocavs: error: cannot write {folder / 'r.json'}: {cause}"), res.stderr
    assert _files(folder) == [] and _files(elsewhere) == []  # neither output landed, no temp file


def test_temp_files_that_killed_runs_left_are_removed_by_the_next_write(tmp_path):
    out = tmp_path / "out.csv"
    old = time.time() - 3600
    stale = [tmp_path / ".out.ab12cd34.tmp.csv", tmp_path / ".out.parts-x9y8z7w6", tmp_path / ".out.qr34st56"]
    stale[0].write_text("half a trace")
    for folder, name in ((stale[1], "seed1.csv"), (stale[2], "out.csv")):  # a trace's parts; a keep_name write
        folder.mkdir()
        (folder / name).write_text("a part")
    # Another output's temp file, a live writer's (newer than the next run), a user's file of the same form.
    others = [tmp_path / ".other.ab12cd34.tmp.csv", tmp_path / ".out.ef56gh78.tmp.csv", tmp_path / ".out.20261217"]
    for path in others:
        path.write_text("not ours to remove")
    for path in (*stale, stale[1] / "seed1.csv", stale[2] / "out.csv", others[0], others[2]):
        os.utime(path, (old, old))
    os.utime(others[1], (time.time() + 3600,) * 2)
    res = cli("evaluate", "--controller", "rule", "--seeds", "1", "--steps", "20", "--trace", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert not any(p.exists() for p in stale) and all(p.exists() for p in others) and out.is_file()


@pytest.mark.parametrize("signum", (signal.SIGTERM, signal.SIGINT))
def test_a_stop_signal_ends_an_evaluation_and_its_workers_at_once(tmp_path, signum):
    """SIGTERM (a scheduler) or SIGINT to the command alone: its worker processes and their SUMO end too, nothing is
    written, one line, 128 + the signal."""
    args = ["evaluate", "--controller", "cdgmp", "--stack", "v1", "--seeds", "0-3", "--workers", "2",  # one gate
            "--trace", str(tmp_path / "t.csv"), "--json", str(tmp_path / "r.json"), "--no-progress"]  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "comocavs_sumo.cli", *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    deadline = time.time() + 120
    while time.time() < deadline and len(running_in_group(proc.pid)) < 4:  # itself, a forkserver, two workers
        time.sleep(0.2)
    time.sleep(3.0)  # the workers are driving
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum and stderr == f"comocavs: stopped by {signal.Signals(signum).name}\n"
    time.sleep(1.0)
    assert running_in_group(proc.pid) == []
    assert _files(tmp_path) == []


def test_the_workers_of_a_killed_evaluation_end_with_it(tmp_path):
    """``kill -9`` cannot be caught: the workers watch their parent and end (with their SUMO) when it is gone, not
    when their seed (20,000 steps, about 20 s) is done."""
    args = ["evaluate", "--controller", "rule", "--seeds", "0-3", "--steps", "20000", "--workers", "2", "--no-progress"]
    proc = subprocess.Popen([sys.executable, "-m", "comocavs_sumo.cli", *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    deadline = time.time() + 120
    while time.time() < deadline and len(running_in_group(proc.pid)) < 4:
        time.sleep(0.2)
    assert len(running_in_group(proc.pid)) >= 4  # itself, a forkserver, two workers (and a resource tracker)
    proc.kill()
    proc.wait()
    deadline = time.time() + 10
    while time.time() < deadline and running_in_group(proc.pid):
        time.sleep(0.2)
    assert running_in_group(proc.pid) == []


def _pool_workers(root: int) -> set[int]:
    """The worker processes of an evaluation ``root``: the children of its forkserver (which is its child)."""
    below = descendants(root)
    servers = {pid for pid, (parent, command) in below.items() if parent == root and "forkserver" in command}
    return {pid for pid, (parent, _) in below.items() if parent in servers}


def _kill_workers(proc: subprocess.Popen, kills: int, signum: int = signal.SIGSEGV) -> list[int]:
    """Kill ``kills`` worker processes of ``proc`` with ``signum`` (SIGSEGV: as a crashing SUMO dies), each one that
    has run a second; a later kill takes a worker started after the one before."""
    killed: list[int] = []
    seen: set[int] = set()
    deadline = time.time() + 180
    while len(killed) < kills and time.time() < deadline and proc.poll() is None:
        fresh = sorted(_pool_workers(proc.pid) - seen)
        if fresh:
            time.sleep(1.0)  # it is driving its seed
            os.kill(fresh[0], signum)
            killed.append(fresh[0])
            seen |= _pool_workers(proc.pid) | set(fresh)
        time.sleep(0.05)
    return killed


EVALUATE = ["evaluate", "--controller", "rule", "--seeds", "0-3", "--steps", "2000", "--workers", "2", "--no-progress"]


def _without_timings(data: dict) -> dict:
    """A result's JSON without what depends on the machine's load (timings)."""
    timings = ("decide_ms", "steps_per_s", "wall_s", "reset_ms")
    for run in data["per_seed"]:
        for key in timings:
            run.pop(key, None)
    for key in timings:
        data["summary"].pop(key, None)
    return data


def test_an_evaluation_process_that_dies_is_replaced_and_its_seeds_run_again_to_the_same_numbers(tmp_path):
    """A worker killed as a segfaulting SUMO dies: its pool's unfinished seeds run again from the start, the results
    are an undisturbed run's (JSON but timings, trace byte for byte), and the seeds run again are named."""
    quiet = cli(*EVALUATE, "--json", str(tmp_path / "a.json"), "--trace", str(tmp_path / "a.csv"))
    assert quiet.returncode == 0, quiet.stderr
    args = [*EVALUATE, "--json", str(tmp_path / "b.json"), "--trace", str(tmp_path / "b.csv")]
    proc = subprocess.Popen([sys.executable, "-m", "comocavs_sumo.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    assert len(_kill_workers(proc, 1)) == 1
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    quiet_json, hit = (json.loads((tmp_path / f"{n}.json").read_text()) for n in "ab")
    rerun = hit.pop("rerun_seeds")
    assert rerun and set(rerun) <= {0, 1, 2, 3}
    assert "seeds run again from the start: " + " ".join(map(str, rerun)) in stdout
    assert _without_timings(hit) == _without_timings(quiet_json)
    assert (tmp_path / "b.csv").read_bytes() == (tmp_path / "a.csv").read_bytes()


@pytest.mark.long
def test_a_seed_whose_process_dies_twice_is_named_in_one_line_and_the_other_seeds_land(tmp_path):
    """A worker killed, then the process of one of the seeds run again: that seed is named in one line (exit 2), and
    the other seeds' results and trace are written, each as an undisturbed run's."""
    args = [*EVALUATE, "--json", str(tmp_path / "r.json"), "--trace", str(tmp_path / "r.csv")]
    proc = subprocess.Popen([sys.executable, "-m", "comocavs_sumo.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    assert len(_kill_workers(proc, 2)) == 2  # a worker of the first pool, then one of the seeds run again
    stdout, stderr = proc.communicate(timeout=300)
    lines = stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, stderr
    hit = json.loads((tmp_path / "r.json").read_text())
    failed = hit.pop("failed_seeds")
    assert len(failed) == 1 and failed[0] in hit.pop("rerun_seeds"), hit
    assert re.fullmatch(
        rf"comocavs: error: the process running rule on seed {failed[0]} died each of the 2 times it ran \(.*\); "
        r"the other seeds' results are written \(failed_seeds\)",
        lines[0],
    ), lines
    assert f"seeds without a run: {failed[0]}" in stdout
    others = [seed for seed in range(4) if seed != failed[0]]
    assert [run["seed"] for run in hit["per_seed"]] == others
    quiet = cli(*EVALUATE[:4], *map(str, others), *EVALUATE[5:], "--json", str(tmp_path / "q.json"),
                "--trace", str(tmp_path / "q.csv"))  # fmt: skip
    assert quiet.returncode == 0, quiet.stderr
    quiet_json = json.loads((tmp_path / "q.json").read_text())
    assert (hit.pop("seeds"), quiet_json.pop("seeds")) == ([0, 1, 2, 3], others)
    assert _without_timings(hit) == _without_timings(quiet_json)
    assert (tmp_path / "r.csv").read_bytes() == (tmp_path / "q.csv").read_bytes()
