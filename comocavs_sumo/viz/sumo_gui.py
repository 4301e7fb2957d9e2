"""Pictures of a run taken by sumo-gui itself (``comocavs render --backend sumo-gui``): its own view of the ring,
saved with TraCI's ``gui.screenshot``, as one PNG or an animation (GIF, MP4)."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

from PIL import Image

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError, SimulationError
from comocavs_sumo.base.io import atomic_path
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.evaluation.results import EvaluationResult
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.sim.sumo_sim import SumoBackend
from comocavs_sumo.viz.figures import MP4_CODEC, MP4_OPTIONS, ffmpeg_path

FRAME_NAME = "frame{:05d}.png"
"""Screenshots are numbered in order (what ffmpeg's image-sequence input reads)."""


def render_with_sumo_gui(
    controller_name: str,
    cfg: ScenarioConfig,
    seed: int,
    steps: int,
    frame_steps: Sequence[int],
    out: Path,
    fps: float = 10.0,
    options: ControllerOptions | None = None,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    progress: bool = True,
) -> tuple[int, EvaluationResult]:
    """Run one seed in sumo-gui, screenshot the steps in ``frame_steps`` (1..steps) and write them to ``out`` (.png:
    the one frame; .gif, .mp4: the animation). Returns the number of frames and the run's result."""
    wanted = sorted(set(int(k) for k in frame_steps))
    with tempfile.TemporaryDirectory(prefix="comocavs-sumo-gui-") as tmp:
        shots = {k: Path(tmp) / FRAME_NAME.format(i) for i, k in enumerate(wanted)}
        result = evaluate(
            controller_name,
            cfg,
            [seed],
            steps,
            options,
            net_dir=net_dir,
            map_path=map_path,
            progress=progress,
            backend=SumoBackend.sumo_gui(),
            screenshots=shots,
        )
        missing = [k for k, path in shots.items() if not path.is_file()]
        if missing:
            raise SimulationError(f"sumo-gui saved no screenshot of step {missing[0]} ({len(missing)} missing)")
        save_frames(list(shots.values()), Path(out), fps)
    return len(shots), result


def save_frames(frames: list[Path], out: Path, fps: float) -> None:
    """PNG frames (the same size) as ``out``: the first frame for .png, a looping GIF, or an H.264 MP4."""
    if not frames:
        raise ComocavsError("no frames to save")
    suffix = out.suffix.lower()
    with atomic_path(out) as tmp:
        if suffix == ".png":
            shutil.copyfile(frames[0], tmp)
        elif suffix == ".gif":
            images = [Image.open(path).convert("RGB") for path in frames]
            images[0].save(
                tmp, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
            )
        elif suffix == ".mp4":
            pattern = frames[0].parent / FRAME_NAME.replace("{:05d}", "%05d")
            cmd = [
                ffmpeg_path(), "-y", "-loglevel", "error", "-framerate", f"{fps:g}", "-i", str(pattern),
                "-c:v", MP4_CODEC, *MP4_OPTIONS, str(tmp),
            ]  # fmt: skip
            done = subprocess.run(cmd, capture_output=True, text=True)
            if done.returncode != 0:
                reason = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}"
                raise ComocavsError(f"ffmpeg could not write {out.name}: {reason}")
        else:
            raise ComocavsError(f"cannot write {out.name}: allowed: .png, .gif, .mp4")
