"""The wheel works from any folder: built from this tree, installed (not editable) into a fresh venv, its commands
and envs run from an empty folder elsewhere with the package data it carries."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from comocavs_sumo.base.paths import SOURCE_ROOT

pytestmark = pytest.mark.sumo

CLEAN_ENV = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "COMOCAVS_SUMO_NET_DIR")}
"""What a user's shell has: nothing that points at this tree."""

MAX_WHEEL_MB = 25.0
"""The shipped policies (with the three training seeds of the taught stacks and of the paper setting's backbone gates)
and the net are about 19 MB; TensorBoard logs, curves and the training-seed variants of ``seeds/`` stay out."""

ENVS = """
import gymnasium as gym
import comocavs_sumo
env = gym.make("comocavs/Expert-v0")
env.reset(seed=0)
env.step(env.action_space.sample())
env.close()
par = comocavs_sumo.parallel_env(kind="gate")
par.reset(seed=0)
par.step({agent: par.action_space(agent).sample() for agent in par.agents})
par.close()
print(comocavs_sumo.__file__)
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A fresh venv with the wheel installed (its dependencies: this environment's, by a path file; the editable
    install of this tree is not seen there)."""
    base = tmp_path_factory.mktemp("wheel")
    source, dist = base / "source", base / "dist"
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=SOURCE_ROOT,
                           capture_output=True, check=True).stdout.decode().split("\0")  # fmt: skip
    for name in filter(None, files):  # the tree as a clone has it (no build/ of an earlier build, no .venv)
        if (SOURCE_ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(SOURCE_ROOT / name, source / name)
    built = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation", "-w", str(dist)],
        capture_output=True, text=True, cwd=source,
    )  # fmt: skip
    assert built.returncode == 0, built.stdout[-2000:] + built.stderr[-2000:]
    (wheel,) = dist.glob("comocavs_sumo-*.whl")
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], capture_output=True, text=True
    ).stdout.strip()
    (Path(purelib) / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    done = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index",
         "--ignore-installed", str(wheel)],  # (pip sees this tree's editable install through the path file)
        capture_output=True, text=True, env=CLEAN_ENV,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    work = base / "elsewhere"
    work.mkdir()
    return wheel, venv, work


def test_the_wheel_carries_the_data_and_is_small(installed):
    wheel, _, _ = installed
    size_mb = wheel.stat().st_size / 1e6
    print(f"wheel {wheel.name}: {size_mb:.1f} MB")
    names = zipfile.ZipFile(wheel).namelist()
    data = "comocavs_sumo/data/"
    for needed in ("sumo_net/cpm_ring.net.xml", "sumo_net/source/cpm.xml", "training/configs/gate.yaml",
                   "training/configs/scenarios/dense.yaml", "training/checkpoints/gate_transformer_t1/model.zip",
                   "training/checkpoints/expert_lane0/model.json"):  # fmt: skip
        assert data + needed in names
    assert not [n for n in names if "/tb/" in n or n.endswith(".csv") or "/seeds/" in n or "/checkpoints/step" in n]
    assert size_mb < MAX_WHEEL_MB


def _run(installed, *args: str, timeout: float = 600) -> str:
    _, venv, work = installed
    done = subprocess.run([str(venv / "bin" / "comocavs"), *args], capture_output=True, text=True, cwd=work,
                          timeout=timeout, env=CLEAN_ENV)  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return done.stdout


@pytest.mark.long
def test_the_commands_run_from_an_empty_folder(installed):
    _, venv, work = installed
    assert "cdgmp" in _run(installed, "evaluate", "--controller", "cdgmp", "--seeds", "0", "--steps", "100",
                           "--no-progress")  # fmt: skip
    _run(installed, "train-gate", "--backbone", "mlp", "--total-steps", "2048", "--out", "./g", "--no-progress")
    assert (work / "g" / "model.zip").is_file()
    _run(installed, "suite", "--scenarios", "dense", "--seeds", "0", "--steps", "100", "--no-progress")
    where = subprocess.run(
        [str(venv / "bin" / "python"), "-c", ENVS], capture_output=True, text=True, cwd=work, env=CLEAN_ENV
    )
    assert where.returncode == 0, where.stderr[-2000:]
    assert Path(where.stdout.strip()).is_relative_to(venv)  # the installed package, not this tree
