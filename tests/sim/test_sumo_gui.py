"""sumo-gui through the command line, on the user's display or a virtual one (Xvfb): the same numbers as a headless
run, screenshots that show the run, a replay in the window. Skipped, saying why, where sumo-gui cannot open a window
(no DISPLAY and no Xvfb); CI installs Xvfb (.ci/run)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageSequence
from timings import numbers_text

from comocavs_sumo.base.display import display_available

NO_WINDOW = display_available()
pytestmark = [
    pytest.mark.sumo,
    pytest.mark.skipif(NO_WINDOW is not None, reason=f"sumo-gui cannot open a window here: {NO_WINDOW}"),
]

COMOCAVS = [sys.executable, "-m", "comocavs_sumo.cli"]


def run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    done = subprocess.run([*COMOCAVS, *args], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    return done


def numbers(path: Path) -> str:
    return numbers_text(json.loads(path.read_text()))


@pytest.mark.parametrize("controller", ["cdgmp", "sumo-lc2013"])
def test_a_gui_evaluation_gives_the_headless_json_and_trace(tmp_path, controller):
    common = ["evaluate", "--controller", controller, "--seeds", "1", "2", "--steps", "150", "--no-progress"]
    run(*common, "--json", str(tmp_path / "headless.json"), "--trace", str(tmp_path / "headless.csv"))
    run(*common, "--gui", "--json", str(tmp_path / "gui.json"), "--trace", str(tmp_path / "gui.csv"))
    assert numbers(tmp_path / "gui.json") == numbers(tmp_path / "headless.json")
    assert (tmp_path / "gui.csv").read_bytes() == (tmp_path / "headless.csv").read_bytes()


def test_a_sumo_gui_render_shows_the_run_step_by_step(tmp_path):
    out = tmp_path / "ring.gif"
    done = run("render", "--backend", "sumo-gui", "--controller", "rule", "--seed", "1", "--steps", "40", "--every",
               "20", "--out", str(out), "--no-progress")  # fmt: skip
    assert "2 frame(s), sumo-gui" in done.stdout
    frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(Image.open(out))]
    assert len(frames) == 2
    for frame in frames:
        colours = np.unique(frame.reshape(-1, 3), axis=0)
        assert len(colours) > 16  # road, markings, cars: not a blank window
        assert (frame == 0).all(axis=-1).mean() > 0.05  # the black road fills part of the view
    assert (frames[0] != frames[1]).any(axis=-1).mean() > 0.001  # the cars moved between the two steps
    still = tmp_path / "ring.png"
    run("render", "--backend", "sumo-gui", "--steps", "5", "--out", str(still), "--no-progress")
    assert still.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_replay_in_sumo_gui_puts_every_vehicle_where_the_trace_says(tmp_path):
    trace = tmp_path / "run.csv"
    run("evaluate", "--controller", "sumo-lc2013", "--seeds", "3", "--steps", "120", "--trace", str(trace),
        "--no-progress")  # fmt: skip
    done = run("replay", "--trace", str(trace), "--gui", "--no-progress")
    line = done.stdout.strip().splitlines()[-1]
    assert line.startswith("replayed seed 3: 120 steps of 6 CAVs and 3 slow vehicles")
    assert float(line.rsplit("within ", 1)[1].split()[0]) < 1e-9
