"""Result charts: controllers side by side, and the paper's tables beside ours."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from comocavs_sumo.evaluation.results import EvaluationResult
from comocavs_sumo.evaluation.statistics import performance_profiles
from comocavs_sumo.evaluation.suite import Suite
from comocavs_sumo.evaluation.tables import PAPER_SETTING, THIS_PROJECT, THIS_PROJECT_NO_SHIELD, V1, Tables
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


SETTING_COLOURS = {
    PAPER_SETTING.name: "tab:blue",
    THIS_PROJECT.name: "tab:green",
    THIS_PROJECT_NO_SHIELD.name: "tab:purple",
    V1.name: "tab:olive",
    "baseline": "tab:gray",
}
"""A colour per gate family of the tables (every one of :data:`~comocavs_sumo.evaluation.tables.SETTINGS`) and the
baselines."""


def _row_tick(label: str) -> str:
    """A table row's label, short enough for a tick ("transformer, 2 m (3 training seeds)" -> "transformer 2 m")."""
    short = label.replace("CDGMP, threshold ", "").replace("CDGMP, ", "").replace(" gate, ", " ")
    return re.sub(r" \(\d+ training seeds\)$", "", short)


def save_tables_plot(tables: Tables, out: Path) -> None:
    """Both result tables as bars (collisions per run with their 95 % interval, coloured by family), the paper's
    averages as black marks (PNG)."""
    with png_figure(out, nrows=1, ncols=2, figsize=(17, 5.6), dpi=110) as (fig, axes):
        for ax, (title, rows) in zip(
            axes,
            (("by gate backbone", tables.by_backbone), ("by safety threshold (Transformer gate)", tables.by_threshold)),
            strict=True,
        ):
            rows = [r for r in rows if not r.missing]  # gates not trained yet have no bar
            summaries = [tables.results[r.key].summary() for r in rows]
            x = np.arange(len(rows))
            avg = np.array([s["collisions_avg"] for s in summaries])
            low, high = (np.array([s["collisions_ci"][i] for s in summaries]) for i in (0, 1))
            for setting, colour in SETTING_COLOURS.items():
                at = [i for i, r in enumerate(rows) if r.setting == setting]
                if at:
                    err = [avg[at] - low[at], high[at] - avg[at]]
                    ax.bar(x[at], avg[at], yerr=err, color=colour, capsize=4, label=setting)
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
                ax.text(xi, v, f"{v:.2f}", ha="center", va="bottom", fontsize=7)
            ax.set_xticks(x, [_row_tick(r.label) for r in rows], fontsize=8, rotation=45, ha="right")
            for tick, row in zip(ax.get_xticklabels(), rows, strict=True):  # a 0-collision row has no bar to show it
                tick.set_color(SETTING_COLOURS[row.setting])
            ax.set_ylabel(f"collisions per {tables.steps} steps [95 % interval]")
            ax.set_title(title)
            ax.set_ylim(0.0, max(1.1 * float(np.max(high)), 9.0))
            ax.grid(axis="y", alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
        fig.suptitle(f"seeds {', '.join(map(str, tables.seeds))}, {tables.steps} steps each")
        fig.tight_layout()


def save_suite_plot(suite: Suite, out: Path) -> None:
    """One panel per scenario: mean CAV speed against collisions, a point per controller (up and left is better)."""
    n = len(suite.scenarios)
    ncols = min(4, n)
    nrows = -(-n // ncols)
    colours = plt.get_cmap("tab10")(np.arange(len(suite.entries)) % 10)
    with png_figure(out, nrows=nrows, ncols=ncols, figsize=(4.2 * ncols, 3.6 * nrows), dpi=110, squeeze=False) as (
        fig,
        axes,
    ):
        for ax in axes.flat[n:]:
            ax.set_visible(False)
        for ax, name in zip(axes.flat[:n], suite.scenarios, strict=True):
            cells = [suite.cell(name, e.label) for e in suite.entries]
            for entry, cell, colour in zip(suite.entries, cells, colours, strict=True):
                (c_low, c_high), (v_low, v_high) = cell["collisions_ci"], cell["mean_speed_ci"]
                ax.errorbar(
                    cell["collisions_avg"],
                    cell["mean_speed"],
                    xerr=[[cell["collisions_avg"] - c_low], [c_high - cell["collisions_avg"]]],
                    yerr=[[cell["mean_speed"] - v_low], [v_high - cell["mean_speed"]]],
                    fmt="o",
                    color=colour,
                    capsize=3,
                    label=entry.label,
                )
            ax.set_xlim(-0.3, max(1.0, 1.2 * max(c["collisions_ci"][1] for c in cells)))
            ax.set_title(name, fontsize=10)
            ax.set_xlabel("collisions per run (mean, 95 % CI)")
            ax.set_ylabel("mean CAV speed (m/s, 95 % CI)")
            ax.grid(alpha=0.3)
        handles, labels = axes.flat[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9)
        fig.suptitle(f"the scenario suite: seeds {', '.join(map(str, suite.seeds))}, {suite.steps} steps each")
        fig.tight_layout(rect=(0, 0.06, 1, 1))


PROFILE_POINTS = 121
"""Speed ratios (to the reference) at which the performance profile is drawn, from just below the lowest run's to
just above the highest's."""


def save_performance_profile(suite: Suite, out: Path) -> None:
    """The suite's performance profile: per controller, the share of its runs (every scenario and seed) whose speed
    ratio to the reference is above each value, with 95 % intervals (rliable); a curve above another is better."""
    ratios = {e.label: suite.speed_ratios(e.label) for e in suite.entries}
    every = np.concatenate([r.ravel() for r in ratios.values()])
    taus = np.linspace(
        max(0.0, np.floor(20 * every.min()) / 20 - 0.05), np.ceil(20 * every.max()) / 20 + 0.05, PROFILE_POINTS
    )
    profiles, intervals = performance_profiles(ratios, taus)
    colours = plt.get_cmap("tab10")(np.arange(len(suite.entries)) % 10)
    with png_figure(out, figsize=(8, 5), dpi=110) as (fig, ax):
        for entry, colour in zip(suite.entries, colours, strict=True):
            ax.plot(taus, profiles[entry.label], color=colour, label=entry.label)
            low, high = intervals[entry.label]
            ax.fill_between(taus, low, high, color=colour, alpha=0.15, linewidth=0)
        ax.axvline(1.0, color="grey", linewidth=0.8, linestyle="--")
        ax.set_xlabel(f"speed ratio to {suite.reference}'s mean on the run's scenario (tau)")
        ax.set_ylabel("share of runs with a ratio > tau")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(
            f"performance profile: {len(suite.scenarios)} scenarios x {len(suite.seeds)} seeds, {suite.steps} steps"
        )
        fig.tight_layout()
