"""The ring from above: one frame per step, as a PNG or an animation (GIF, MP4), and the run that records them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib
from matplotlib import animation

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import atomic_path
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.base import Commands, ControllerOptions
from comocavs_sumo.envs.rendering import Frame, RingPicture, colliding_vehicles
from comocavs_sumo.evaluation.results import EvaluationResult
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.snapshot import Snapshot
from comocavs_sumo.viz.figures import MP4_CODEC, MP4_OPTIONS, closing, ffmpeg_path

ANIMATION_DPI = 80
"""Animation resolution (the 7.5 x 7 inch figure becomes 600 x 560 pixels)."""


def save_frame(track: RingTrack, frame: Frame, title: str, out: Path) -> None:
    """One PNG of ``frame``."""
    picture = RingPicture(track, frame.snapshot.n_cavs, frame.snapshot.n_vehicles, title)
    with closing(picture.fig):
        picture.draw(frame)
        with atomic_path(out) as tmp:
            picture.fig.savefig(tmp, format="png", bbox_inches="tight")


def save_animation(track: RingTrack, frames: Sequence[Frame], title: str, out: Path, fps: float) -> None:
    """A GIF or MP4 of ``frames`` at ``fps`` frames per second."""
    if not frames:
        raise ComocavsError("no frames to animate")
    first = frames[0].snapshot
    picture = RingPicture(track, first.n_cavs, first.n_vehicles, title)
    with closing(picture.fig):
        anim = animation.FuncAnimation(picture.fig, lambda k: picture.draw(frames[k]), frames=len(frames), blit=False)
        out = Path(out)
        if out.suffix.lower() == ".gif":
            writer: animation.AbstractMovieWriter = animation.PillowWriter(fps=fps)
        else:
            matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg_path()
            writer = animation.FFMpegWriter(fps=fps, codec=MP4_CODEC, extra_args=list(MP4_OPTIONS))
        with atomic_path(out) as tmp:
            anim.save(str(tmp), writer=writer, dpi=ANIMATION_DPI)


def record_frames(
    controller_name: str,
    cfg: ScenarioConfig,
    seed: int,
    steps: int,
    frame_steps: Sequence[int],
    options: ControllerOptions | None = None,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    progress: bool = True,
) -> tuple[list[Frame], EvaluationResult]:
    """Run one seed and keep the frames of the steps in ``frame_steps`` (1..steps)."""
    wanted = set(int(k) for k in frame_steps)
    frames: list[Frame] = []
    total = 0

    def observe(_seed: int, snap: Snapshot, commands: Commands, events: CollisionEvents) -> None:
        nonlocal total
        total += events.total
        if snap.step in wanted:
            frames.append(Frame(snap, commands.target_lane.copy(), colliding_vehicles(events), total))

    result = evaluate(
        controller_name,
        cfg,
        [seed],
        steps,
        options,
        net_dir=net_dir,
        map_path=map_path,
        observer=observe,
        progress=progress,
    )
    return frames, result
