"""The scenario suite: every controller on every named scenario, on the same seeds, beside SUMO's LC2013.

One scenario is one file of ``training/configs/scenarios/``; each cell of the suite is one
:func:`~comocavs_sumo.evaluation.runner.evaluate` (the paper's protocol) of one controller on one
scenario. The speed ratio is a cell's mean CAV speed over sumo-lc2013's on the same scenario and
seeds; the targets say where CDGMP is worth choosing over SUMO's own model.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comocavs_sumo.base.config import load_scenario, scenario_label, scenario_path
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.evaluation.metrics import REGIMES
from comocavs_sumo.evaluation.results import EvaluationResult, rerun_line
from comocavs_sumo.evaluation.runner import EvaluationBatch
from comocavs_sumo.evaluation.statistics import (
    Interval,
    improvement_probability,
    improvement_statement,
    iqm_interval,
    mean_interval,
)
from comocavs_sumo.learning.seeds import gate_dir, policy_variants, variant_paths
from comocavs_sumo.learning.stacks import DEFAULT_THRESHOLD, named_stack, stack_gates

REFERENCE = "sumo-lc2013"
"""The controller every cell's speed is compared with."""
RULE_BASELINE = "rule-shield"
"""The hand-written driver CDGMP is to drive no slower than, wherever it collides no less."""
TARGETS = {
    "collisions_max": 0.5,
    "speed_ratio_min": 1.05,
    "speed_ratio_min_by_scenario": {"free_road": 0.995},
    "speed_at_least": RULE_BASELINE,
}
"""CDGMP's targets per scenario (issue 28): collisions avg <= sumo-lc2013's and <= 0.5, no road departure, mean speed
>= 1.05 x sumo-lc2013's (on ``free_road`` >= 0.995 x, since sumo-lc2013 drives at the 1.0 m/s cap there), and mean
speed >= rule-shield's wherever rule-shield has no fewer collisions (checked when the suite runs rule-shield)."""


def speed_ratio_target(scenario: str) -> float:
    """The speed ratio to sumo-lc2013 CDGMP is to reach on ``scenario``."""
    return TARGETS["speed_ratio_min_by_scenario"].get(scenario, TARGETS["speed_ratio_min"])


def cell_targets(cell: dict[str, Any], reference: dict[str, Any], rule: dict[str, Any] | None, floor: float) -> dict:
    """The issue's targets for one CDGMP cell (summaries with ``collisions_avg``, ``road_departures_avg`` and
    ``mean_speed``), against sumo-lc2013's cell and, when given, rule-shield's; ``floor``: the speed ratio to reach."""
    speed, reference_speed = cell["mean_speed"], reference["mean_speed"]
    met = {
        "collisions": cell["collisions_avg"] <= min(reference["collisions_avg"], TARGETS["collisions_max"]),
        "road_departures": cell["road_departures_avg"] == 0.0,
        "speed": reference_speed > 0 and speed / reference_speed >= floor,
    }
    if rule is not None:
        met["speed_vs_rule_shield"] = rule["collisions_avg"] < cell["collisions_avg"] or speed >= rule["mean_speed"]
    return met


@dataclass(frozen=True)
class SuiteEntry:
    """One column of the suite: a controller, and for CDGMP the gate backbone (and the gate's file, when not the
    shipped one)."""

    controller: str
    backbone: str | None = None
    checkpoints: tuple[Path, ...] = ()
    """The gate's run folder, folder of training seeds or one gate folder per training seed (all of them one
    variant); empty: the controller's own default gate (that of a stack of one gate, ``v1``)."""
    settings: ControllerOptions = field(default_factory=ControllerOptions)
    """CDGMP settings other than its gate's training (lane check, announced lanes, experts, edge guard)."""

    @property
    def label(self) -> str:
        return self.controller + (f" ({self.backbone})" if self.backbone else "")

    def variants(self) -> list[ControllerOptions]:
        """The options of each policy this column runs: one, or one per training seed (see
        :meth:`~comocavs_sumo.evaluation.runner.EvaluationBatch.add_policies`)."""
        options = dataclasses.replace(self.settings, backbone=self.backbone)
        return policy_variants(options, list(self.checkpoints) or None)


def suite_entries(
    controllers: Sequence[str],
    backbones: Sequence[str],
    checkpoints_dir: Path | None = None,
    cdgmp_settings: ControllerOptions | None = None,
    reference: str = REFERENCE,
) -> list[SuiteEntry]:
    """The suite's columns: ``cdgmp`` once per backbone (its gate at the default threshold, from
    ``checkpoints_dir`` when given, else its stack's, run with ``cdgmp_settings``), every other controller once;
    sumo-lc2013 (the targets' reference) and ``reference`` (the probabilities' and aggregates', a controller other
    than cdgmp) are added when missing."""
    if reference == "cdgmp":
        raise ComocavsError("--reference cdgmp: the suite runs cdgmp once per backbone; allowed: any other controller")
    settings = cdgmp_settings or ControllerOptions()
    if checkpoints_dir is not None and settings.stack is not None:
        raise ComocavsError("--stack names shipped gates and --checkpoints others; give one of them")
    if checkpoints_dir is None:
        settings = dataclasses.replace(settings, stack=named_stack(settings.stack))

    def gates(backbone: str) -> tuple[Path, ...]:
        if checkpoints_dir is None:
            shipped = stack_gates(settings.stack, backbone)
            return tuple(shipped) if len(shipped) > 1 else ()  # one gate: the controller's own default
        return tuple(variant_paths(checkpoints_dir, gate_dir(backbone, DEFAULT_THRESHOLD)))

    entries: list[SuiteEntry] = []
    for name in controllers:
        if name == "cdgmp":
            entries += [SuiteEntry(name, b, gates(b), settings) for b in backbones]
        else:
            entries.append(SuiteEntry(name))
    for name in dict.fromkeys((REFERENCE, reference)):
        if name not in controllers:
            entries.append(SuiteEntry(name))
    return entries


@dataclass
class Suite:
    seeds: list[int]
    steps: int
    scenarios: list[str]
    entries: list[SuiteEntry]
    results: dict[str, dict[str, EvaluationResult]]
    """scenario -> entry label -> its evaluation."""
    reference: str = REFERENCE
    """The controller the probabilities of driving faster and the aggregate speed ratios are measured against (the
    targets and the ``speed / LC2013`` column stay against sumo-lc2013)."""

    def speeds(self, label: str) -> np.ndarray:
        """Every run's mean CAV speed, (runs, scenarios): the rows of one scenario's column are its seeds."""
        return np.array(
            [[r.mean_speed for r in self.results[name][label].per_seed] for name in self.scenarios], dtype=float
        ).T

    def speed_ratios(self, label: str) -> np.ndarray:
        """Every run's mean CAV speed over the reference's mean speed on its scenario, (runs, scenarios)."""
        reference = self.speeds(self.reference).mean(axis=0)
        return self.speeds(label) / reference[None, :]

    def faster_probability(self, label: str, scenario: str | None = None) -> Interval:
        """P(a run of ``label`` has a higher mean CAV speed than a run of the reference), on one scenario or averaged
        over the suite's (runs resampled within each scenario)."""
        columns = slice(None) if scenario is None else [self.scenarios.index(scenario)]
        return improvement_probability(self.speeds(label)[:, columns], self.speeds(self.reference)[:, columns])

    def aggregate(self, label: str) -> dict[str, Interval]:
        """Over every scenario and seed, against the reference: the probability of driving faster, and the mean and
        interquartile mean of the speed ratio."""
        ratios = self.speed_ratios(label)
        return {
            "p_faster_than_reference": self.faster_probability(label),
            "speed_ratio_mean": mean_interval(ratios),
            "speed_ratio_iqm": iqm_interval(ratios),
        }

    def cell(self, scenario: str, label: str) -> dict[str, Any]:
        """One cell's summary plus its speed ratio to sumo-lc2013 on the same scenario."""
        summary = self.results[scenario][label].summary()
        reference = self.results[scenario][REFERENCE].summary()["mean_speed"]
        return {**summary, "speed_ratio_to_lc2013": summary["mean_speed"] / reference if reference > 0 else None}

    def meets_targets(self, scenario: str, label: str) -> dict[str, bool]:
        """The issue's targets for one cell (meant for CDGMP)."""
        rule = self.cell(scenario, RULE_BASELINE) if RULE_BASELINE in self.results[scenario] else None
        return cell_targets(
            self.cell(scenario, label), self.cell(scenario, REFERENCE), rule, speed_ratio_target(scenario)
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any], reference: str | None = None) -> Suite:
        """A suite from its JSON (``comocavs suite --json``), measured against ``reference`` (one of its
        controllers; default: the one it was run against), without running anything."""
        scenarios = list(data["scenarios"])
        results = {
            name: {label: EvaluationResult.from_dict(r) for label, r in data["scenarios"][name]["results"].items()}
            for name in scenarios
        }
        labels = list(results[scenarios[0]])
        reference = data["reference"] if reference is None else reference
        if reference not in labels:
            raise ComocavsError(f"reference {reference!r} is not one of the suite's controllers: {', '.join(labels)}")
        first = results[scenarios[0]]

        def entry(label: str) -> SuiteEntry:  # a column under a label of its own (a variant added) keeps that label
            found = SuiteEntry(
                first[label].controller, first[label].backbone if label != first[label].controller else None
            )
            return found if found.label == label else SuiteEntry(label)

        return cls(data["seeds"], data["steps"], scenarios, [entry(label) for label in labels], results, reference)

    def to_dict(self) -> dict[str, Any]:
        return {
            "seeds": self.seeds,
            "steps": self.steps,
            "reference": self.reference,
            "targets": TARGETS,
            "aggregate": {
                e.label: {key: value.to_dict() for key, value in self.aggregate(e.label).items()} for e in self.entries
            },
            "scenarios": {
                name: {
                    "scenario": next(iter(self.results[name].values())).scenario.to_dict(),
                    "cells": {e.label: self.cell(name, e.label) for e in self.entries},
                    "p_faster_than_reference": {
                        e.label: self.faster_probability(e.label, name).to_dict() for e in self.entries
                    },
                    "cdgmp_targets": {
                        e.label: self.meets_targets(name, e.label) for e in self.entries if e.controller == "cdgmp"
                    },
                    "results": {label: r.to_dict() for label, r in self.results[name].items()},
                }
                for name in self.scenarios
            },
        }


def run_suite(
    entries: Sequence[SuiteEntry],
    scenarios: Sequence[str],
    seeds: Sequence[int],
    steps: int,
    workers: int = 1,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    progress: bool = True,
    announce: Callable[[str], None] | None = None,
    ray: bool = False,
    reference: str = REFERENCE,
) -> Suite:
    """Evaluate every entry on every scenario on the same seeds (all at once with ``ray``, see
    :class:`~comocavs_sumo.evaluation.runner.EvaluationBatch`); scenario files are all read (and checked) first."""
    labels = [scenario_label(scenario) for scenario in scenarios]
    if len(set(labels)) != len(labels):
        raise ComocavsError(f"--scenarios {' '.join(scenarios)} names a scenario twice")
    configs = {label: load_scenario(scenario_path(s)) for label, s in zip(labels, scenarios, strict=True)}
    batch = EvaluationBatch(workers, ray, progress)
    for name, cfg in configs.items():
        for entry in entries:
            if announce is not None:
                announce(f"{name}: {entry.label}")
            key = f"{name}\0{entry.label}"
            batch.add_policies(key, entry.controller, cfg, seeds, steps, entry.variants(), net_dir, map_path)
    done = batch.complete_results("the suite")
    results = {name: {e.label: done[f"{name}\0{e.label}"] for e in entries} for name in configs}
    if reference not in results[labels[0]]:
        raise ComocavsError(f"the reference {reference!r} is not one of the suite's controllers")
    return Suite([int(s) for s in seeds], steps, labels, list(entries), results, reference)


def suite_columns(reference: str) -> tuple[str, ...]:
    """The header of the suite's table of every cell."""
    return (
        "scenario",
        "controller",
        "collisions avg [95 % CI]",
        "std",
        "best",
        "runs without collision",
        "CAV-CAV",
        "CAV-slow",
        "slow into CAV",
        "road dep.",
        "mean speed (m/s) [95 % CI]",
        "speed / LC2013",
        f"P(faster than {reference})",
        "slow vehicles' speed (m/s)",
        "lane changes /CAV/min",
        "min gap (m)",
        "steps beyond steering / rate limit",
    )


def _suite_row(suite: Suite, scenario: str, entry: SuiteEntry) -> list[str]:
    c = suite.cell(scenario, entry.label)
    result = suite.results[scenario][entry.label]
    ratio = c["speed_ratio_to_lc2013"]
    return [
        scenario,
        entry.label,
        result.collisions_interval().text(2),
        f"{c['collisions_std']:.2f}",
        str(c["collisions_best"]),
        f"{100 * c['collision_free_share']:.0f} %",
        f"{c['cav_cav_avg']:.2f}",
        f"{c['cav_slow_avg']:.2f}",
        f"{c.get('slow_into_cav_avg', 0.0):.2f}",
        f"{c['road_departures_avg']:.2f}",
        result.speed_interval().text(3),
        "-" if ratio is None else f"{ratio:.2f}",
        suite.faster_probability(entry.label, scenario).text(2),
        "-" if c.get("background_speed") is None else f"{c['background_speed']:.3f}",
        f"{c['lane_changes_per_cav_per_min']:.2f}",
        "-" if c["min_gap"] is None else f"{c['min_gap']:.3f}",
        _beyond_limits(c),
    ]


def _aggregate_lines(suite: Suite) -> list[str]:
    """Every controller against the reference over the whole suite, as a table and as sentences computed from the
    probability of driving faster."""
    ref = suite.reference
    lines = [
        f"## Against {ref} over the whole suite",
        "",
        f"Every scenario and seed: {len(suite.seeds)} seeds x {len(suite.scenarios)} scenarios. The speed ratio is a "
        f"run's mean CAV speed over {ref}'s mean on its scenario; the IQM is the mean of its middle 50 %. P(faster) "
        f"is the chance that a run drives faster than a run of {ref} on the same scenario, averaged over the "
        "scenarios. [low, high]: 95 % stratified bootstrap confidence intervals (runs resampled within each "
        "scenario; rliable).",
        "",
        f"| controller | P(faster than {ref}) | speed ratio, mean | speed ratio, IQM |",
        "|---|---:|---:|---:|",
    ]
    statements = []
    for e in suite.entries:
        agg = suite.aggregate(e.label)
        lines.append(
            f"| {e.label} | {agg['p_faster_than_reference'].text(2)} | {agg['speed_ratio_mean'].text(3)} | "
            f"{agg['speed_ratio_iqm'].text(3)} |"
        )
        if e.label != ref:
            statement = improvement_statement(e.label, ref, "mean speed", agg["p_faster_than_reference"])
            statements.append(f"- {statement}")
    return [*lines, "", *statements]


def _beyond_limits(cell: dict[str, Any]) -> str:
    """The shares of CAV steps beyond the vehicle's steering and steering-rate limits, in %."""
    if "steering_beyond_limit" not in cell:
        return "-"  # results written before they were measured
    return f"{100 * cell['steering_beyond_limit']:.2f} % / {100 * cell['steering_rate_beyond_limit']:.2f} %"


def _scenario_line(suite: Suite, name: str) -> str:
    sc = next(iter(suite.results[name].values())).scenario
    slow = (
        f"{sc.n_slow} slow vehicles at {sc.slow.speed_min:g}-{sc.slow.speed_max:g} m/s"
        if sc.n_slow
        else "no slow vehicle"
    )
    return f"`{name}`: {sc.n_cavs} CAVs, {slow}"


def suite_markdown(suite: Suite, command: str = "") -> str:
    """The suite as Markdown: the scenarios, CDGMP's targets per scenario, and every cell."""
    lines = [
        "# The scenario suite",
        "",
        f"Seeds {', '.join(map(str, suite.seeds))}; {suite.steps} steps per seed. Collisions are onsets per run "
        "(CAV-CAV + CAV-slow + road departures), averaged over the seeds (std: population); slow into CAV counts "
        "the CAV-slow ones with the slow vehicle behind. speed / LC2013 is the mean CAV speed over sumo-lc2013's on "
        "the same scenario and seeds; the slow vehicles' speed is what the CAVs cost the traffic around them.",
        "",
    ]
    if command:
        lines += [f"Made by `{command}`.", ""]
    lines += ["Scenarios (`training/configs/scenarios/`):", ""]
    lines += [f"- {_scenario_line(suite, name)}" for name in suite.scenarios]
    cdgmp = [e for e in suite.entries if e.controller == "cdgmp"]
    if cdgmp:
        lines += [
            "",
            f"## CDGMP against its targets (collisions <= sumo-lc2013's and <= {TARGETS['collisions_max']:g}, no road "
            f"departure, speed >= {TARGETS['speed_ratio_min']:g} x sumo-lc2013's; "
            + "; ".join(f"{k}: >= {v:g} x" for k, v in TARGETS["speed_ratio_min_by_scenario"].items())
            + f"; speed >= {RULE_BASELINE}'s where it has no fewer collisions)",
            "",
            "| scenario | " + " | ".join(e.label for e in cdgmp) + " |",
            "|---|" + "|".join(":---:" for _ in cdgmp) + "|",
        ]
        for name in suite.scenarios:
            marks = []
            for e in cdgmp:
                met = suite.meets_targets(name, e.label)
                missed = [k for k, ok in met.items() if not ok]
                ratio = suite.cell(name, e.label)["speed_ratio_to_lc2013"]
                speed = "-" if ratio is None else f"{ratio:.2f}x"
                marks.append(("met" if not missed else "missed: " + ", ".join(missed)) + f" ({speed})")
            lines.append(f"| {name} | " + " | ".join(marks) + " |")
    lines += ["", *_aggregate_lines(suite)]
    regimes = _regime_lines(suite)
    lines += ["", *regimes] if regimes else []
    columns = suite_columns(suite.reference)
    lines += [
        "",
        "## Every cell",
        "",
        "| " + " | ".join(columns) + " |",
        "|" + "|".join("---" if i < 2 else "---:" for i in range(len(columns))) + "|",
    ]
    for name in suite.scenarios:
        lines += ["| " + " | ".join(_suite_row(suite, name, e)) + " |" for e in suite.entries]
    return "\n".join(lines) + "\n"


def _regime_lines(suite: Suite) -> list[str]:
    """Where the CAV time goes, per cell: each regime's share of CAV time and mean speed there, and what the shield
    took over (the speed it capped behind a leader, the steering its preview replaced, the lane changes it vetoed)."""
    head = [
        "scenario",
        "controller",
        *(name.replace("_", " ") for name in REGIMES),
        "speed capped by the safe speed",
        "steering replaced by the preview",
        "vetoed lane changes /run",
    ]
    lines = [
        "## Where the CAV time goes (share of CAV time, mean speed there), and what the shield took over",
        "",
        "| " + " | ".join(head) + " |",
        "|---|---|" + "|".join("---:" for _ in head[2:]) + "|",
    ]
    for name in suite.scenarios:
        for e in suite.entries:
            c = suite.cell(name, e.label)
            if "regime_share" not in c:
                continue
            cells = [
                f"{100 * c['regime_share'][r]:.0f} %"
                + ("" if c["regime_speed"][r] is None else f" at {c['regime_speed'][r]:.2f}")
                for r in REGIMES
            ]
            cells += [
                f"{100 * c['shield_capped_by_safe_speed']:.1f} %",
                f"{100 * c['shield_steering_replaced']:.1f} %",
                f"{c['shield_vetoes_avg']:.1f}",
            ]
            lines.append(f"| {name} | {e.label} | " + " | ".join(cells) + " |")
    return lines if len(lines) > 4 else []  # results from before the regimes were measured have none


def suite_text(suite: Suite) -> str:
    """Every cell as aligned plain text for the terminal."""
    rows = [_suite_row(suite, name, e) for name in suite.scenarios for e in suite.entries]
    columns = suite_columns(suite.reference)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(columns)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(
            c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    rerun = rerun_line({f"{name} {label}": r for name in suite.scenarios for label, r in suite.results[name].items()})
    return "\n".join([line(columns), *(line(r) for r in rows), *([rerun] if rerun else [])])
