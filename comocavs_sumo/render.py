"""Pictures a person can read: top-down frames and animations of the ring, time-space diagrams.

Headless (matplotlib's Agg backend). Every file is written atomically.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.patches import PathPatch, Polygon  # noqa: E402
from matplotlib.path import Path as MplPath  # noqa: E402

from comocavs_sumo.collisions import CollisionEvents  # noqa: E402
from comocavs_sumo.config import ScenarioConfig  # noqa: E402
from comocavs_sumo.controllers import Commands, ControllerOptions  # noqa: E402
from comocavs_sumo.cosim import Snapshot  # noqa: E402
from comocavs_sumo.errors import ComocavsError  # noqa: E402
from comocavs_sumo.evaluation import EvaluationResult, evaluate  # noqa: E402
from comocavs_sumo.io import atomic_path  # noqa: E402
from comocavs_sumo.lanes import LEFT_LANE, RIGHT_LANE  # noqa: E402
from comocavs_sumo.paths import MAP_PATH, SUMO_NET_DIR  # noqa: E402
from comocavs_sumo.tables import Tables  # noqa: E402
from comocavs_sumo.trace import Trace  # noqa: E402
from comocavs_sumo.track import RingTrack  # noqa: E402

IMAGE_SUFFIXES = (".png",)
ANIMATION_SUFFIXES = (".gif", ".mp4")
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


def check_picture_path(path: Path, suffixes: Sequence[str]) -> Path:
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ComocavsError(f"cannot write {path.name}: unknown picture type {path.suffix or '(none)'!r}; allowed: {', '.join(suffixes)}")
    if path.suffix.lower() == ".mp4":
        _ffmpeg_path()
    return path


def _ffmpeg_path() -> str:
    """ffmpeg from PATH, else the one bundled with imageio-ffmpeg; a clear error when neither exists."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ComocavsError("writing .mp4 needs ffmpeg: install it (or `pip install imageio-ffmpeg==0.8.1`), or write a .gif instead") from None
    return imageio_ffmpeg.get_ffmpeg_exe()


class RingPicture:
    """A matplotlib figure of the ring whose vehicle artists are updated frame by frame."""

    def __init__(self, track: RingTrack, n_cavs: int, n_vehicles: int, title: str) -> None:
        self.track = track
        self.n_cavs = n_cavs
        self.title = title
        self.fig, self.ax = plt.subplots(figsize=(7.5, 7.0), dpi=110)
        self._draw_road()
        colours = cav_colours(n_cavs)
        self._face = np.array([colours[i] if i < n_cavs else matplotlib.colors.to_rgba(SLOW_COLOUR) for i in range(n_vehicles)])
        self._edge = np.array([matplotlib.colors.to_rgba("black")] * n_vehicles)
        self.boxes = PolyCollection(np.zeros((n_vehicles, 4, 2)), zorder=4, linewidths=0.8)
        self.ax.add_collection(self.boxes)
        self.labels = [self.ax.text(0, 0, "", fontsize=6, ha="center", va="center", zorder=6, fontweight="bold", rotation_mode="anchor") for _ in range(n_vehicles)]
        self.paths = self.ax.scatter(np.zeros(n_cavs * len(REFERENCE_POINTS_AHEAD)), np.zeros(n_cavs * len(REFERENCE_POINTS_AHEAD)), s=7, zorder=3,
                                     c=np.repeat(np.array(colours).reshape(-1, 4), len(REFERENCE_POINTS_AHEAD), axis=0) if n_cavs else None)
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
        ax.text(0.01, 0.01, "lane 0: left (outer)   lane 1: right (inner)   driving clockwise", transform=ax.transAxes, fontsize=7, color="#555555")

    def _legend(self) -> None:
        handles = [
            Polygon(np.zeros((1, 2)), facecolor=cav_colours(1)[0] if self.n_cavs else "white", edgecolor="black", label="CAV (own colour)"),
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
        self.caption.set_text(f"{self.title}   step {snap.step}   t = {snap.time:.1f} s   collisions so far: {frame.collisions_so_far}")

    def close(self) -> None:
        plt.close(self.fig)


def save_frame(track: RingTrack, frame: Frame, title: str, out: Path) -> None:
    """One PNG of ``frame``."""
    picture = RingPicture(track, frame.snapshot.n_cavs, frame.snapshot.n_vehicles, title)
    try:
        picture.draw(frame)
        with atomic_path(out) as tmp:
            picture.fig.savefig(tmp, format="png", bbox_inches="tight")
    finally:
        picture.close()


def save_animation(track: RingTrack, frames: Sequence[Frame], title: str, out: Path, fps: float) -> None:
    """A GIF or MP4 of ``frames`` at ``fps`` frames per second."""
    if not frames:
        raise ComocavsError("no frames to animate")
    first = frames[0].snapshot
    picture = RingPicture(track, first.n_cavs, first.n_vehicles, title)
    try:
        anim = animation.FuncAnimation(picture.fig, lambda k: picture.draw(frames[k]), frames=len(frames), blit=False)
        out = Path(out)
        if out.suffix.lower() == ".gif":
            writer: animation.AbstractMovieWriter = animation.PillowWriter(fps=fps)
        else:
            matplotlib.rcParams["animation.ffmpeg_path"] = _ffmpeg_path()
            writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
        with atomic_path(out) as tmp:
            anim.save(str(tmp), writer=writer, dpi=ANIMATION_DPI)
    finally:
        picture.close()


def save_time_space(track: RingTrack, trace: Trace, seed: int, out: Path) -> None:
    """Arc length along the ring against time, one panel per lane, coloured by speed (PNG)."""
    rows = trace.select(trace.seed == seed)
    if len(rows.step) == 0:
        seeds = sorted(set(trace.seed.tolist()))
        raise ComocavsError(f"the trace has no rows for seed {seed}; it holds seeds {', '.join(map(str, seeds)) or '(none)'}")
    s = track.project(np.stack([rows.x, rows.y], axis=1)).s
    vmax = max(float(rows.speed.max()), 1e-6)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), dpi=110, sharey=True)
    try:
        scatter = None
        for ax, lane, name in ((axes[0], LEFT_LANE, "lane 0 (left, outer)"), (axes[1], RIGHT_LANE, "lane 1 (right, inner)")):
            for is_cav, marker, size in ((False, "s", 5), (True, "o", 3)):
                m = (rows.lane == lane) & (rows.is_cav == is_cav)
                scatter = ax.scatter(rows.time[m], s[m], c=rows.speed[m], cmap="viridis", vmin=0.0, vmax=vmax, s=size, marker=marker, linewidths=0)
            ax.set_title(name)
            ax.set_xlabel("time (s)")
            ax.set_xlim(0, float(rows.time.max()))
            ax.set_ylim(0, track.length)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("arc length along the dashed centre line (m)")
        fig.colorbar(scatter, ax=axes, label="speed (m/s)", shrink=0.9)
        fig.suptitle(f"time-space diagram, seed {seed}: dots = CAVs, squares = slow vehicles; a band jumping panels is a lane change")
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format="png", bbox_inches="tight")
    finally:
        plt.close(fig)


def save_comparison_plot(results: Sequence[EvaluationResult], out: Path) -> None:
    """Bars of collisions (avg +- std), mean speed and lane-change rate per controller (PNG)."""
    names = [r.controller + (f"\n({r.backbone})" if r.backbone else "") for r in results]
    summaries = [r.summary() for r in results]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), dpi=110)
    try:
        x = np.arange(len(results))
        colours = plt.get_cmap("tab10")(np.arange(len(results)) % 10)
        panels = (
            ("collisions per run (avg, std)", [s["collisions_avg"] for s in summaries], [s["collisions_std"] for s in summaries]),
            ("mean CAV speed (m/s)", [s["mean_speed"] for s in summaries], None),
            ("lane changes per CAV per minute", [s["lane_changes_per_cav_per_min"] for s in summaries], None),
        )
        for ax, (title, values, err) in zip(axes, panels, strict=True):
            ax.bar(x, values, yerr=err, color=colours, capsize=4)
            top = max(np.add(values, err if err is not None else 0.0).max(), 1e-9)
            ax.set_ylim(0.0, max(1.15 * top, 1.0 if "collisions" in title else 0.0))
            ax.set_xticks(x, names, fontsize=8)
            ax.set_title(title)
            ax.grid(axis="y", alpha=0.3)
            for xi, v in zip(x, values, strict=True):
                ax.text(xi, v, f"{v:.2f}", ha="center", va="bottom", fontsize=8)
        r0 = results[0]
        fig.suptitle(f"seeds {', '.join(map(str, r0.seeds))}, {r0.steps} steps, {r0.scenario.n_cavs} CAVs, {r0.scenario.n_slow} slow vehicles")
        fig.tight_layout()
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)


def save_tables_plot(tables: Tables, out: Path) -> None:
    """Both result tables as bars (collisions avg +- std per row), the paper's averages as black marks (PNG)."""
    fig, axes = plt.subplots(1, 2, figsize=(14, 4.6), dpi=110)
    try:
        for ax, (title, rows) in zip(axes, (("by gate backbone (threshold 1.0 m)", tables.by_backbone),
                                            ("by safety threshold (Transformer gate)", tables.by_threshold)), strict=True):
            summaries = [tables.results[r.key].summary() for r in rows]
            x = np.arange(len(rows))
            avg = np.array([s["collisions_avg"] for s in summaries])
            std = np.array([s["collisions_std"] for s in summaries])
            colours = ["tab:blue" if r.paper else "tab:gray" for r in rows]
            ax.bar(x, avg, yerr=std, color=colours, capsize=4, label="this project")
            paper = [(xi, r.paper[0]) for xi, r in zip(x, rows, strict=True) if r.paper]
            if paper:
                ax.scatter(*zip(*paper, strict=True), marker="_", s=600, color="black", linewidths=2.5, label="paper (avg)", zorder=3)
            for xi, v in zip(x, avg, strict=True):
                ax.text(xi, v, f"{v:.2f}", ha="center", va="bottom", fontsize=8)
            ax.set_xticks(x, [r.label.replace("CDGMP, threshold ", "CDGMP\n").replace("CDGMP, ", "CDGMP\n") for r in rows], fontsize=8)
            ax.set_ylabel(f"collisions per {tables.steps} steps")
            ax.set_title(title)
            ax.set_ylim(0.0, max(1.15 * float(np.max(avg + std)), 9.0))
            ax.grid(axis="y", alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
        fig.suptitle(f"seeds {', '.join(map(str, tables.seeds))}, {tables.steps} steps each")
        fig.tight_layout()
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)


def read_tensorboard_scalars(run_dir: Path, tag: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of one scalar from the TensorBoard event files under ``run_dir`` (all files, by step)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = sorted(Path(run_dir).rglob("events.out.tfevents.*"))
    if not files:
        raise ComocavsError(f"no TensorBoard logs under {run_dir}")
    points: dict[int, float] = {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        if tag in acc.Tags()["scalars"]:
            points.update({e.step: e.value for e in acc.Scalars(tag)})
    if not points:
        raise ComocavsError(f"the TensorBoard logs under {run_dir} have no scalar {tag!r}")
    steps = np.array(sorted(points))
    return steps, np.array([points[k] for k in steps])


def save_reward_curves(groups: dict[str, dict[str, Path]], out: Path, tag: str = "rollout/ep_rew_mean") -> None:
    """One panel per group, one line per run: ``tag`` from each run's TensorBoard logs against transitions (PNG)."""
    fig, axes = plt.subplots(1, len(groups), figsize=(6.5 * len(groups), 4.2), dpi=110, squeeze=False)
    try:
        for ax, (title, runs) in zip(axes[0], groups.items(), strict=True):
            for label, run_dir in runs.items():
                steps, values = read_tensorboard_scalars(run_dir, tag)
                ax.plot(steps / 1e6, values, label=label)
            ax.set_title(title)
            ax.set_xlabel("transitions (millions)")
            ax.set_ylabel(tag)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle("training reward (from the TensorBoard logs)")
        fig.tight_layout()
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)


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
            colliding = sorted({i for pair in (*events.cav_cav, *events.cav_slow) for i in pair} | set(events.road_departures))
            frames.append(Frame(snap, commands.target_lane.copy(), np.array(colliding, dtype=int), total))

    result = evaluate(controller_name, cfg, [seed], steps, options, net_dir=net_dir, map_path=map_path, observer=observe, progress=progress)
    return frames, result


def save_training_curve(curve_csv: Path, out: Path, title: str) -> None:
    """Learning curve of a training run (PNG): mean episode return and collision / departure rates per transition."""
    import csv

    with open(curve_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ComocavsError(f"{curve_csv} holds no training iterations")
    steps = np.array([float(r["timesteps"]) for r in rows]) / 1e6
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), dpi=110)
    try:
        def smooth(values: list[float], window: int = 10) -> np.ndarray:
            """Trailing mean over the last ``window`` iterations, skipping NaN (no finished episode yet)."""
            v = np.array(values, dtype=float)
            ok = np.isfinite(v)
            sums, counts = np.cumsum(np.where(ok, v, 0.0)), np.cumsum(ok)
            lag = lambda a: np.concatenate([np.zeros(window), a[:-window]]) if len(a) > window else np.zeros(len(a))  # noqa: E731
            n = counts - lag(counts)
            return np.where(n > 0, (sums - lag(sums)) / np.maximum(n, 1), np.nan)

        ret = [float(r["ep_rew_mean"]) for r in rows]
        axes[0].plot(steps, ret, color="tab:blue", alpha=0.25)
        axes[0].plot(steps, smooth(ret), color="tab:blue")
        axes[0].set_title("mean episode return (faint: per iteration, bold: mean of 10)")
        events = (("rates/departures_per_1k_steps", "road departures", "tab:red"), ("rates/collisions_per_1k_steps", "collisions with vehicles", "tab:orange"))
        for key, label, colour in events:
            axes[1].plot(steps, smooth([float(r[key]) for r in rows]), label=label, color=colour)
        axes[1].set_yscale("symlog", linthresh=1.0)
        axes[1].set_title("events per 1,000 transitions (mean of 10 iterations)")
        axes[1].legend()
        for ax in axes:
            ax.set_xlabel("transitions (millions)")
            ax.grid(alpha=0.3)
        fig.suptitle(title)
        fig.tight_layout()
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
