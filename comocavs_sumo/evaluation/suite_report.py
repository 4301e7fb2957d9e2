"""Tables of a saved suite (``comocavs suite --json``), made again without running anything: one row per scenario
with every controller's mean and interval of one metric, or the suite's aggregates and each scenario's speed ratios
against any of its controllers (``comocavs suite-report``; the documentation's suite page is built from them)."""

from __future__ import annotations

from typing import Any

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.evaluation.statistics import improvement_statement
from comocavs_sumo.evaluation.suite import Suite

INTERVAL_METRICS = {
    "mean_speed": ("mean_speed", "mean_speed_ci", 3),
    "collisions": ("collisions_avg", "collisions_ci", 2),
}
"""A metric of ``--intervals``: the summary's mean, its interval's key, and the digits shown."""
CDGMP_COLUMN = "cdgmp (transformer)"
"""The column a variant's suite contributes by default: CDGMP with the Transformer gate."""


def interval_table(data: dict[str, Any], metric: str) -> list[str]:
    """Markdown rows: a row per scenario, a column per controller, each cell the mean over the runs with its 95 %
    stratified bootstrap interval as the suite computed it."""
    if metric not in INTERVAL_METRICS:
        raise ComocavsError(f"metric {metric!r} has no intervals here; allowed: {', '.join(INTERVAL_METRICS)}")
    name, interval, digits = INTERVAL_METRICS[metric]
    labels = list(next(iter(data["scenarios"].values()))["results"])
    lines = ["| scenario | " + " | ".join(labels) + " |", "|---|" + "---:|" * len(labels)]
    for scenario, entry in data["scenarios"].items():
        cells = []
        for label in labels:
            summary = entry["results"][label]["summary"]
            low, high = summary[interval]
            cells.append(f"{summary[name]:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]")
        lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
    return lines


def against_table(data: dict[str, Any], reference: str) -> list[str]:
    """Markdown: the suite's aggregates of every controller against ``reference`` (the same statistics as ``comocavs
    suite --reference``), their sentences, and each scenario's speed ratio to ``reference``."""
    suite = Suite.from_dict(data, reference)
    labels = [entry.label for entry in suite.entries]
    lines = [
        f"| controller | P(faster than {reference}) | speed ratio to {reference}, mean | speed ratio, IQM |",
        "|---|---:|---:|---:|",
    ]
    aggregates = {label: suite.aggregate(label) for label in labels}  # bootstraps: each computed once
    for label in labels:
        agg = aggregates[label]
        lines.append(
            f"| {label} | {agg['p_faster_than_reference'].text(2)} | {agg['speed_ratio_mean'].text(3)} | "
            f"{agg['speed_ratio_iqm'].text(3)} |"
        )
    lines.append("")
    for label in labels:
        if label != reference:
            probability = aggregates[label]["p_faster_than_reference"]
            lines.append(f"- {improvement_statement(label, reference, 'mean speed', probability)}")
    lines += ["", "| scenario | " + " | ".join(f"{label} / {reference}" for label in labels) + " |"]
    lines.append("|---|" + "---:|" * len(labels))
    for scenario in suite.scenarios:
        own = suite.results[scenario][reference].summary()["mean_speed"]
        ratios = [suite.results[scenario][label].summary()["mean_speed"] / own for label in labels]
        lines.append(f"| {scenario} | " + " | ".join(f"{r:.3f}" for r in ratios) + " |")
    return lines


def with_variant(data: dict[str, Any], other: dict[str, Any], label: str, column: str = CDGMP_COLUMN) -> dict[str, Any]:
    """``data`` with ``other``'s ``column`` added under ``label``: a variant (another training, another preset) set
    beside a suite run on the same scenarios, seeds and steps, so that its statistics against any controller of
    either can be made."""
    for key in ("seeds", "steps"):
        if other.get(key) != data.get(key):
            raise ComocavsError(f"the suites differ in {key}: {data.get(key)} and {other.get(key)}; allowed: the same")
    if set(other["scenarios"]) != set(data["scenarios"]):
        raise ComocavsError(
            f"the suites differ in scenarios: {', '.join(data['scenarios'])} and {', '.join(other['scenarios'])}"
        )
    first = next(iter(other["scenarios"].values()))["results"]
    if column not in first:
        raise ComocavsError(f"the added suite has no column {column!r}; it has: {', '.join(first)}")
    if label in next(iter(data["scenarios"].values()))["results"]:
        raise ComocavsError(f"label {label!r} is a column of the suite already; allowed: a new name")
    merged = {**data, "scenarios": {}}
    for name, entry in data["scenarios"].items():
        results = {**entry["results"], label: other["scenarios"][name]["results"][column]}
        merged["scenarios"][name] = {**entry, "results": results}
    return merged
