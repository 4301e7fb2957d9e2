"""The documentation's condensed view of a suite report: one row per scenario (collisions / mean speed of every
controller, CDGMP's ratio to the reference, the slow vehicles' speed, CDGMP's time capped by the shield), so that
docs/suite.md copies numbers from the JSON rather than by hand. The aggregates over the suite and their sentences
are the suite's own Markdown (`comocavs suite --markdown`, "Against ... over the whole suite").

    .venv/bin/python scripts/suite_summary.py training/reports/suite.json [--cdgmp "cdgmp (transformer)"]
    .venv/bin/python scripts/suite_summary.py training/reports/suite.json --intervals mean_speed   # or collisions

With --intervals, one table of that metric instead: a row per scenario, a column per controller, each cell the mean
over the runs with its 95 % stratified bootstrap interval as the suite computed it.

    .venv/bin/python scripts/suite_summary.py training/reports/suite.json --against rule-teacher

With --against, the suite's aggregates computed from its runs against another of its controllers than its reference
(the same statistics as `comocavs suite --reference`, without re-running): P(faster), the speed ratio's mean and IQM,
and each scenario's speed ratio of every controller to that one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def scenario_table(data: dict, cdgmp: str) -> list[str]:
    ref = data["reference"]
    first = next(iter(data["scenarios"].values()))["results"]
    others = [c for c in first if c != cdgmp and not c.startswith("cdgmp")]
    head = [f"{cdgmp} collisions / speed (m/s)", f"/ {ref}", *others, f"slow vehicles' speed: {cdgmp} / {ref}"]
    lines = [
        "| scenario | " + " | ".join(head) + f" | {cdgmp} time capped by the shield |",
        "|---|" + "---:|" * (len(head) + 1),
    ]
    for name, scenario in data["scenarios"].items():
        res = {c: r["summary"] for c, r in scenario["results"].items()}
        mine, theirs = res[cdgmp], res[ref]
        ratio = mine["mean_speed"] / theirs["mean_speed"] if theirs["mean_speed"] else float("nan")
        cells = [f"{mine['collisions_avg']:.2f} / {mine['mean_speed']:.3f}", f"{ratio:.2f}"]
        cells += [f"{res[c]['collisions_avg']:.2f} / {res[c]['mean_speed']:.3f}" for c in others]
        slow = [res[c].get("background_speed") for c in (cdgmp, ref)]
        cells.append(" / ".join("-" if v is None else f"{v:.3f}" for v in slow))
        capped = mine.get("regime_share", {}).get("shield_capped")
        cells.append("-" if capped is None else f"{100 * capped:.0f} %")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


INTERVAL_FIELDS = {
    "mean_speed": ("mean_speed", "mean_speed_ci", 3),
    "collisions": ("collisions_avg", "collisions_ci", 2),
}
"""--intervals METRIC: the summary's mean, its interval's key, and the digits shown."""


def interval_table(data: dict, metric: str) -> list[str]:
    name, interval, digits = INTERVAL_FIELDS[metric]
    first = next(iter(data["scenarios"].values()))["results"]
    lines = ["| scenario | " + " | ".join(first) + " |", "|---|" + "---:|" * len(first)]
    for scenario, entry in data["scenarios"].items():
        cells = []
        for controller in first:
            summary = entry["results"][controller]["summary"]
            low, high = summary[interval]
            cells.append(f"{summary[name]:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]")
        lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
    return lines


def against_table(data: dict, label: str) -> list[str]:
    """The suite's aggregates and per-scenario speed ratios of every controller against ``label``."""
    from types import SimpleNamespace

    from comocavs_sumo.evaluation.results import EvaluationResult
    from comocavs_sumo.evaluation.statistics import improvement_statement
    from comocavs_sumo.evaluation.suite import Suite

    scenarios = list(data["scenarios"])
    labels = list(data["scenarios"][scenarios[0]]["results"])
    if label not in labels:
        raise SystemExit(f"--against {label!r} is not one of the suite's controllers: {', '.join(labels)}")
    results = {
        s: {c: EvaluationResult.from_dict(data["scenarios"][s]["results"][c]) for c in labels} for s in scenarios
    }
    entries = [SimpleNamespace(label=c, controller=results[scenarios[0]][c].controller) for c in labels]
    suite = Suite(data["seeds"], data["steps"], scenarios, entries, results, label)
    lines = [
        f"| controller | P(faster than {label}) | speed ratio to {label}, mean | speed ratio, IQM |",
        "|---|---:|---:|---:|",
    ]
    for c in labels:
        agg = suite.aggregate(c)
        lines.append(
            f"| {c} | {agg['p_faster_than_reference'].text(2)} | {agg['speed_ratio_mean'].text(3)} | "
            f"{agg['speed_ratio_iqm'].text(3)} |"
        )
    lines.append("")
    for c in labels:
        if c != label:
            statement = improvement_statement(c, label, "mean speed", suite.aggregate(c)["p_faster_than_reference"])
            lines.append(f"- {statement}")
    lines += ["", "| scenario | " + " | ".join(f"{c} / {label}" for c in labels) + " |"]
    lines.append("|---|" + "---:|" * len(labels))
    for s in scenarios:
        reference = results[s][label].summary()["mean_speed"]
        ratios = [results[s][c].summary()["mean_speed"] / reference for c in labels]
        lines.append(f"| {s} | " + " | ".join(f"{r:.3f}" for r in ratios) + " |")
    return lines


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("suite", type=Path, help="a `comocavs suite --json` output")
    p.add_argument("--cdgmp", default="cdgmp (transformer)", help="the CDGMP column the rows are about")
    p.add_argument("--intervals", choices=sorted(INTERVAL_FIELDS), default=None, help="one metric with intervals")
    p.add_argument("--against", default=None, metavar="LABEL", help="the aggregates against this controller")
    args = p.parse_args()
    data = json.loads(args.suite.read_text())
    if args.against is not None:
        lines = against_table(data, args.against)
    elif args.intervals is not None:
        lines = interval_table(data, args.intervals)
    else:
        lines = scenario_table(data, args.cdgmp)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
