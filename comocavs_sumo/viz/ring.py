"""The ring from above: one frame per step, as a PNG or an animation (GIF, MP4), and the run that records them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import animation
from matplotlib.collections import PolyCollection
from matplotlib.patches import PathPatch, Polygon
from matplotlib.path import Path as MplPath

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import atomic_path
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.base import Commands, ControllerOptions
from comocavs_sumo.evaluation.results import EvaluationResult
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.snapshot import Snapshot
from comocavs_sumo.viz.figures import closing, ffmpeg_path

REFERENCE_POINTS_AHEAD = np.linspace(0.1, 0.6, 6)
"""Distances (m) ahead along the target lane at which each CAV's reference path is drawn."""
ANIMATION_DPI = 80
"""Animation resolution (the 7.5 x 7 inch figure becomes 600 x 560 pixels)."""
SLOW_COLOUR = "#8c8c8c"
ROAD_COLOUR = "#d9d9d9"
COLLISION_COLOUR = "#d62728"


def cav_colours(n_cavs: int) -> list[tuple[float, float, float, float]]:
    """Distinct colours, one per CAV (the same in every picture)."""
    cmap = plt.get_cmap("tab10" if n_cavs <= 10 else "tab20")
    skip_grey = [i for i in range(cmap.N) if i not in (7, 14, 15)]  # tab10/tab20 greys look like slow vehicles
    return [cmap(skip_grey[i % len(skip_grey)]) for i in range(n_cavs)]


@dataclass(frozen=True)
class Frame:
    """What one picture shows: the state after a step, the CAVs' target lanes and that step's collisions."""

    snapshot: Snapshot
    target_lane: np.ndarray
    colliding: np.ndarray
    """Indices of vehicles in a collision onset this step."""
    collisions_so_far: int


class RingPicture:
    """A matplotlib figure of the ring whose vehicle artists are updated frame by frame."""

    def __init__(self, track: RingTrack, n_cavs: int, n_vehicles: int, title: str) -> None:
        self.track = track
        self.n_cavs = n_cavs
        self.title = title
        self.fig, self.ax = plt.subplots(figsize=(7.5, 7.0), dpi=110)
        self._draw_road()
        colours = cav_colours(n_cavs)
        self._face = np.array(
            [colours[i] if i < n_cavs else matplotlib.colors.to_rgba(SLOW_COLOUR) for i in range(n_vehicles)]
        )
        self._edge = np.array([matplotlib.colors.to_rgba("black")] * n_vehicles)
        self.boxes = PolyCollection(np.zeros((n_vehicles, 4, 2)), zorder=4, linewidths=0.8)
        self.ax.add_collection(self.boxes)
        self.labels = [
            self.ax.text(
                0, 0, "", fontsize=6, ha="center", va="center", zorder=6, fontweight="bold", rotation_mode="anchor"
            )
            for _ in range(n_vehicles)
        ]
        self.paths = self.ax.scatter(
            np.zeros(n_cavs * len(REFERENCE_POINTS_AHEAD)),
            np.zeros(n_cavs * len(REFERENCE_POINTS_AHEAD)),
            s=7,
            zorder=3,
            c=np.repeat(np.array(colours).reshape(-1, 4), len(REFERENCE_POINTS_AHEAD), axis=0) if n_cavs else None,
        )
        self.caption = self.ax.text(0.5, 1.01, "", transform=self.ax.transAxes, ha="center", va="bottom", fontsize=10)
        self._legend()

    def _draw_road(self) -> None:
        t, ax = self.track, self.ax
        outer, inner = t.outer_boundary.points, t.inner_boundary.points
        ring = np.concatenate([outer, outer[:1], inner[::-1], inner[-1:]])
        codes = [MplPath.MOVETO] + [MplPath.LINETO] * (len(outer) - 1) + [MplPath.CLOSEPOLY]
        codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(inner) - 1) + [MplPath.CLOSEPOLY]
        ax.add_patch(PathPatch(MplPath(ring, codes), facecolor=ROAD_COLOUR, edgecolor="none", zorder=1))
        for line in (outer, inner):
            closed = np.concatenate([line, line[:1]])
            ax.plot(closed[:, 0], closed[:, 1], color="black", lw=1.2, zorder=2)
        centre = np.concatenate([t.centre.points, t.centre.points[:1]])
        ax.plot(centre[:, 0], centre[:, 1], color="white", lw=1.0, ls=(0, (6, 5)), zorder=2)
        lo, hi = outer.min(axis=0) - 0.1, outer.max(axis=0) + 0.1
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.text(
            0.01,
            0.01,
            "lane 0: left (outer)   lane 1: right (inner)   driving clockwise",
            transform=ax.transAxes,
            fontsize=7,
            color="#555555",
        )

    def _legend(self) -> None:
        handles = [
            Polygon(
                np.zeros((1, 2)),
                facecolor=cav_colours(1)[0] if self.n_cavs else "white",
                edgecolor="black",
                label="CAV (own colour)",
            ),
            Polygon(np.zeros((1, 2)), facecolor=SLOW_COLOUR, edgecolor="black", label="slow vehicle (SUMO)"),
            Polygon(np.zeros((1, 2)), facecolor="white", edgecolor=COLLISION_COLOUR, lw=2, label="collision this step"),
            plt.Line2D([], [], ls="", marker="o", ms=3, color="black", label="target-lane reference path"),
        ]
        self.ax.legend(handles=handles, loc="center", fontsize=8, frameon=False)

    def draw(self, frame: Frame) -> None:
        snap = frame.snapshot
        self.boxes.set_verts(snap.corners)
        edge = self._edge.copy()
        width = np.full(snap.n_vehicles, 0.8)
        edge[frame.colliding] = matplotlib.colors.to_rgba(COLLISION_COLOUR)
        width[frame.colliding] = 2.5
        self.boxes.set_facecolor(self._face)
        self.boxes.set_edgecolor(edge)
        self.boxes.set_linewidth(width)
        upright = np.degrees((snap.heading + np.pi / 2.0) % np.pi - np.pi / 2.0)  # along the box, never upside down
        for i, label in enumerate(self.labels):
            label.set_position(snap.xy[i])
            label.set_rotation(upright[i])
            label.set_text(snap.ids[i])
            label.set_color("white" if i < snap.n_cavs else "black")
        n = snap.n_cavs
        if n:
            target = np.asarray(frame.target_lane, dtype=int)
            lane_s = snap.s_on_lane[np.arange(n), target]
            points = self.track.lane_points_ahead(target, lane_s, REFERENCE_POINTS_AHEAD)
            self.paths.set_offsets(points.reshape(-1, 2))
        self.caption.set_text(
            f"{self.title}   step {snap.step}   t = {snap.time:.1f} s   collisions so far: {frame.collisions_so_far}"
        )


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
            writer = animation.FFMpegWriter(
                fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"]
            )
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
            colliding = sorted(
                {i for pair in (*events.cav_cav, *events.cav_slow) for i in pair} | set(events.road_departures)
            )
            frames.append(Frame(snap, commands.target_lane.copy(), np.array(colliding, dtype=int), total))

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
