"""``comocavs suite-report``: a saved suite's tables made again from its JSON, with the statistics the suite itself
computed (the committed reports as the cases; nothing runs SUMO)."""

from __future__ import annotations

import argparse
import json

import pytest

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.paths import SOURCE_ROOT
from comocavs_sumo.evaluation.suite import Suite
from comocavs_sumo.evaluation.suite_report import against_table, interval_table, with_variant

REPORTS = [SOURCE_ROOT / "training" / "reports" / "suite.json"]


@pytest.mark.parametrize("path", REPORTS, ids=lambda p: p.name)
def test_a_saved_suite_gives_the_aggregates_it_was_written_with(path):
    data = json.loads(path.read_text())
    suite = Suite.from_dict(data)
    for label, stored in data["aggregate"].items():
        # the same statistics; to rounding, as another CPU's sums may differ in the last digit
        recomputed = {key: value.to_dict() for key, value in suite.aggregate(label).items()}
        assert _flat(recomputed) == pytest.approx(_flat(stored), rel=1e-9)
    for name, scenario in data["scenarios"].items():
        recomputed = {label: suite.faster_probability(label, name).to_dict() for label in scenario["results"]}
        assert _flat(recomputed) == pytest.approx(_flat(scenario["p_faster_than_reference"]), rel=1e-9)


def _flat(value, prefix=""):
    """Nested dicts and lists of numbers as one {path: number} dict (pytest.approx compares flat mappings)."""
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in _flat(item, f"{prefix}/{key}").items()}
    if isinstance(value, list | tuple):
        return {k: v for i, item in enumerate(value) for k, v in _flat(item, f"{prefix}/{i}").items()}
    return {prefix: value}


def test_the_tables_against_another_controller_and_with_intervals():
    data = json.loads(REPORTS[0].read_text())
    labels = list(data["aggregate"])
    lines = against_table(data, "rule-teacher")
    rows = {line.split(" | ")[0].lstrip("| "): line for line in lines[2 : 2 + len(labels)]}
    assert set(rows) == set(labels) and "| 0.50 [" in rows["rule-teacher"] and "| 1.000 [" in rows["rule-teacher"]
    start = next(k for k, line in enumerate(lines) if line.startswith("| scenario |")) + 2
    ratios = [line.strip("| ").split(" | ") for line in lines[start:]]
    assert [row[0] for row in ratios] == list(data["scenarios"])
    assert all(row[1 + labels.index("rule-teacher")] == "1.000" for row in ratios)
    speeds = interval_table(data, "mean_speed")
    assert len(speeds) == 2 + len(data["scenarios"])
    first = data["scenarios"]["default"]["results"]["cdgmp (transformer)"]["summary"]
    (default,) = [line for line in speeds if line.startswith("| default |")]
    assert default.split(" | ")[1].startswith(f"{first['mean_speed']:.3f} [")
    with pytest.raises(ComocavsError, match="'nobody' is not one of the suite's controllers"):
        against_table(data, "nobody")


def test_a_variant_added_from_another_suite_is_measured_beside_the_columns():
    data = json.loads(REPORTS[0].read_text())
    merged = with_variant(data, data, "again")  # the same runs under another label: the same statistics
    suite = Suite.from_dict(merged, "rule-teacher")
    assert suite.entries[-1].label == "again"
    assert suite.aggregate("again") == suite.aggregate("cdgmp (transformer)")
    with pytest.raises(ComocavsError, match="label 'again' is a column of the suite already"):
        with_variant(merged, data, "again")
    with pytest.raises(ComocavsError, match="the suites differ in seeds"):
        with_variant(data, {**data, "seeds": [6, 7, 8, 9, 10, 11]}, "other")
    with pytest.raises(ComocavsError, match="the added suite has no column 'cdgmp \\(lstm\\)'"):
        with_variant(data, data, "other", column="cdgmp (lstm)")


def test_the_commands_interval_choices_are_the_reports_metrics():
    """The CLI names the metrics without importing the report (start-up); they must stay the same."""
    from comocavs_sumo.cli.main import build_parser
    from comocavs_sumo.evaluation.suite_report import INTERVAL_METRICS

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["suite-report"]
    intervals = next(a for a in sub._actions if a.dest == "intervals")
    assert tuple(intervals.choices) == tuple(INTERVAL_METRICS)
