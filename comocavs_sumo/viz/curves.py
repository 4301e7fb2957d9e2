"""Training curves: a run's learning curve from its CSV, and the reward curves of runs from their TensorBoard logs."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.viz.figures import png_figure


def read_tensorboard_scalars(run_dir: Path, tag: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of one scalar from the TensorBoard event files under ``run_dir`` (all files, by step)."""
    # tensorboard takes about a second to import and only this reader needs it.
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
    """One panel per group (two per row), one line per run: ``tag`` from each run's TensorBoard logs against
    transitions (PNG)."""
    ncols = min(2, len(groups))
    nrows = -(-len(groups) // ncols)
    with png_figure(out, nrows=nrows, ncols=ncols, figsize=(6.5 * ncols, 4.2 * nrows), dpi=110, squeeze=False) as (
        fig,
        axes,
    ):
        for ax in axes.flat[len(groups) :]:
            ax.set_visible(False)
        for ax, (title, runs) in zip(axes.flat[: len(groups)], groups.items(), strict=True):
            for label, run_dir in runs.items():
                steps, values = read_tensorboard_scalars(run_dir, tag)
                ax.plot(steps / 1e6, values, label=label)
            if not runs:
                ax.text(0.5, 0.5, "none trained yet", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(title)
            ax.set_xlabel("transitions (millions)")
            ax.set_ylabel(tag)
            ax.grid(alpha=0.3)
            if runs:
                ax.legend(fontsize=8)
        fig.suptitle("training reward (from the TensorBoard logs)")
        fig.tight_layout()


def save_training_curve(curve_csv: Path, out: Path, title: str) -> None:
    """Learning curve of a training run (PNG): mean episode return and collision / departure rates per transition."""
    with open(curve_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ComocavsError(f"{curve_csv} holds no training iterations")
    steps = np.array([float(r["timesteps"]) for r in rows]) / 1e6
    with png_figure(out, nrows=1, ncols=2, figsize=(12, 4.2), dpi=110) as (fig, axes):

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
        events = (
            ("rates/departures_per_1k_steps", "road departures", "tab:red"),
            ("rates/collisions_per_1k_steps", "collisions with vehicles", "tab:orange"),
        )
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
