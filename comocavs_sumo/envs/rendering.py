"""The ring from above as a matplotlib picture of one step: what ``render()`` of the envs returns and what
:mod:`comocavs_sumo.viz.ring` saves as PNGs and animations (graphics kept apart from the env logic, as highway-env's
``envs/common/graphics.py``)."""

from __future__ import annotations

from dataclasses import dataclass

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.patches import PathPatch, Polygon
from matplotlib.path import Path as MplPath

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.snapshot import Snapshot

REFERENCE_POINTS_AHEAD = np.linspace(0.1, 0.6, 6)
"""Distances (m) ahead along the target lane at which each CAV's reference path is drawn."""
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

    def rgb(self, frame: Frame) -> np.ndarray:
        """``frame`` drawn, as an (height, width, 3) uint8 array (``render_mode="rgb_array"``)."""
        self.draw(frame)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        plt.close(self.fig)


def colliding_vehicles(events: CollisionEvents) -> np.ndarray:
    """Indices of the vehicles in a collision onset or a road departure of one step (drawn in red)."""
    return np.array(
        sorted({i for pair in (*events.cav_cav, *events.cav_slow) for i in pair} | set(events.road_departures)),
        dtype=int,
    )


RENDER_MODES = ("rgb_array",)
"""What the envs' ``render()`` can return: the ring picture as an array."""


def check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ComocavsError(f"render_mode = {render_mode!r} is not supported; allowed: {', '.join(RENDER_MODES)}")


class RingRenderer:
    """The picture behind an env's ``render()``: made on first use, re-made when the number of vehicles changes
    (a traffic re-draw), drawn in the caller's process from a snapshot."""

    def __init__(self, track: RingTrack, title: str) -> None:
        self.track = track
        self.title = title
        self._picture: RingPicture | None = None

    def rgb(self, snap: Snapshot, target_lane: np.ndarray, colliding: np.ndarray, collisions: int) -> np.ndarray:
        if self._picture is None or len(self._picture.labels) != snap.n_vehicles:
            self.close()
            self._picture = RingPicture(self.track, snap.n_cavs, snap.n_vehicles, self.title)
        return self._picture.rgb(Frame(snap, target_lane, colliding, collisions))

    def close(self) -> None:
        if self._picture is not None:
            self._picture.close()
            self._picture = None
