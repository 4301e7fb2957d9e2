"""Result charts: controllers side by side, and the paper's tables beside ours."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from comocavs_sumo.evaluation.results import EvaluationResult
from comocavs_sumo.evaluation.tables import PAPER_SETTING, THIS_PROJECT, Tables
from comocavs_sumo.viz.figures import png_figure


def save_comparison_plot(results: Sequence[EvaluationResult], out: Path) -> None:
    """Bars of collisions (avg +- std), mean speed and lane-change rate per controller (PNG)."""
    names = [r.controller + (f"\n({r.backbone})" if r.backbone else "") for r in results]
    summaries = [r.summary() for r in results]
    with png_figure(out, nrows=1, ncols=3, figsize=(13, 4.2), dpi=110) as (fig, axes):
        x = np.arange(len(results))
        colours = plt.get_cmap("tab10")(np.arange(len(results)) % 10)
        panels = (
            (
                "collisions per run (avg, std)",
                [s["collisions_avg"] for s in summaries],
                [s["collisions_std"] for s in summaries],
            ),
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
        fig.suptitle(
            f"seeds {', '.join(map(str, r0.seeds))}, {r0.steps} steps, {r0.scenario.n_cavs} CAVs, {r0.scenario.n_slow} "
            "slow vehicles"
        )
        fig.tight_layout()


SETTING_COLOURS = {PAPER_SETTING.name: "tab:blue", THIS_PROJECT.name: "tab:green", "baseline": "tab:gray"}


def save_tables_plot(tables: Tables, out: Path) -> None:
    """Both result tables as bars (collisions avg +- std per row, coloured by setting), the paper's averages as
    black marks (PNG)."""
    with png_figure(out, nrows=1, ncols=2, figsize=(16, 4.8), dpi=110) as (fig, axes):
        for ax, (title, rows) in zip(
            axes,
            (("by gate backbone", tables.by_backbone), ("by safety threshold (Transformer gate)", tables.by_threshold)),
            strict=True,
        ):
            summaries = [tables.results[r.key].summary() for r in rows]
            x = np.arange(len(rows))
            avg = np.array([s["collisions_avg"] for s in summaries])
            std = np.array([s["collisions_std"] for s in summaries])
            for setting, colour in SETTING_COLOURS.items():
                at = [i for i, r in enumerate(rows) if r.setting == setting]
                ax.bar(x[at], avg[at], yerr=std[at], color=colour, capsize=4, label=setting)
            paper = [(xi, r.paper[0]) for xi, r in zip(x, rows, strict=True) if r.paper]
            if paper:
                ax.scatter(
                    *zip(*paper, strict=True),
                    marker="_",
                    s=600,
                    color="black",
                    linewidths=2.5,
                    label="the paper (avg)",
                    zorder=3,
                )
            for xi, v in zip(x, avg, strict=True):
                ax.text(xi, v, f"{v:.2f}", ha="center", va="bottom", fontsize=8)
            ax.set_xticks(
                x,
                [
                    r.label.replace("CDGMP, threshold ", "").replace("CDGMP, ", "").replace(" gate, ", "\n")
                    for r in rows
                ],
                fontsize=7,
            )
            ax.set_ylabel(f"collisions per {tables.steps} steps")
            ax.set_title(title)
            ax.set_ylim(0.0, max(1.15 * float(np.max(avg + std)), 9.0))
            ax.grid(axis="y", alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
        fig.suptitle(f"seeds {', '.join(map(str, tables.seeds))}, {tables.steps} steps each")
        fig.tight_layout()
