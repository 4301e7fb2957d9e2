"""Time-space diagrams of a trace: arc length along the ring against time, one panel per lane."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.lanes import LEFT_LANE, RIGHT_LANE
from comocavs_sumo.evaluation.trace import Trace
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.viz.figures import png_figure


def save_time_space(track: RingTrack, trace: Trace, seed: int, out: Path) -> None:
    """Arc length along the ring against time, one panel per lane, coloured by speed (PNG)."""
    rows = trace.select(trace.seed == seed)
    if len(rows.step) == 0:
        seeds = sorted(set(trace.seed.tolist()))
        raise ComocavsError(
            f"the trace has no rows for seed {seed}; it holds seeds {', '.join(map(str, seeds)) or '(none)'}"
        )
    s = track.project(np.stack([rows.x, rows.y], axis=1)).s
    vmax = max(float(rows.speed.max()), 1e-6)
    with png_figure(out, bbox_inches="tight", nrows=1, ncols=2, figsize=(12, 5.5), dpi=110, sharey=True) as (fig, axes):
        scatter = None
        for ax, lane, name in (
            (axes[0], LEFT_LANE, "lane 0 (left, outer)"),
            (axes[1], RIGHT_LANE, "lane 1 (right, inner)"),
        ):
            for is_cav, marker, size in ((False, "s", 5), (True, "o", 3)):
                m = (rows.lane == lane) & (rows.is_cav == is_cav)
                scatter = ax.scatter(
                    rows.time[m],
                    s[m],
                    c=rows.speed[m],
                    cmap="viridis",
                    vmin=0.0,
                    vmax=vmax,
                    s=size,
                    marker=marker,
                    linewidths=0,
                )
            ax.set_title(name)
            ax.set_xlabel("time (s)")
            ax.set_xlim(0, float(rows.time.max()))
            ax.set_ylim(0, track.length)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("arc length along the dashed centre line (m)")
        fig.colorbar(scatter, ax=axes, label="speed (m/s)", shrink=0.9)
        fig.suptitle(
            f"time-space diagram, seed {seed}: dots = CAVs, squares = slow vehicles; a band jumping panels is a lane "
            "change"
        )
