"""One controller's evaluation over seeds as written to JSON, its summary, and side-by-side comparison tables.

The standard deviation over seeds is the population one (numpy ``ddof=0``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from comocavs_sumo import __version__
from comocavs_sumo.base.config import ScenarioConfig, from_dict
from comocavs_sumo.evaluation.metrics import REACH_DEADLINE_S, REGIMES, SeedResult
from comocavs_sumo.evaluation.statistics import Interval, improvement_probability, mean_interval


@dataclass
class EvaluationResult:
    """One controller over several seeds, as written to JSON."""

    controller: str
    backbone: str | None
    steps: int
    seeds: list[int]
    scenario: ScenarioConfig
    lateral_resolution_used: float | None
    per_seed: list[SeedResult] = field(default_factory=list)
    contract_mismatches: list[str] = field(default_factory=list)
    """What of a learned policy's training contract (time step, vehicle) this run changed, under
    ``--allow-mismatch``; written to the JSON only when there is any."""
    controller_overrides: list[str] = field(default_factory=list)
    """Controller settings this run changed from how the policy was trained (e.g. ``--lane-check``); written to the
    JSON only when there is any."""
    stack: str | None = None
    """CDGMP's shipped stack (``--stack``); written to the JSON only for a controller that has one."""
    rerun_seeds: list[int] = field(default_factory=list)
    """Seeds run again from the start because the process running them died (SUMO crashed, or it was killed); each
    seed's numbers do not depend on what ran before it, so they are those of an undisturbed run. Written to the JSON
    only when there is any."""
    failed_seeds: list[int] = field(default_factory=list)
    """Seeds whose process died every time they ran (see ``RUNS_PER_SEED`` in the runner): they have no run in
    ``per_seed``, and the summary is of the other seeds. Written to the JSON only when there is any."""

    @property
    def policies(self) -> list[str]:
        """The policy files of a variant of several (one per training seed), in the order of the runs; empty for one."""
        return list(dict.fromkeys(r.policy for r in self.per_seed if r.policy is not None))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EvaluationResult:
        """Rebuild a result from its JSON (e.g. to re-plot or re-tabulate without re-running)."""
        return cls(
            data["controller"],
            data["backbone"],
            data["steps"],
            list(data["seeds"]),
            from_dict(ScenarioConfig, data["scenario"]),
            data.get("lateral_resolution_used"),
            [SeedResult(**r) for r in data["per_seed"]],
            list(data.get("allowed_contract_mismatches", [])),
            list(data.get("controller_overrides", [])),
            data.get("stack"),
            list(data.get("rerun_seeds", [])),
            list(data.get("failed_seeds", [])),
        )

    def summary(self) -> dict[str, Any]:
        col = np.array([r.collisions for r in self.per_seed], dtype=float)
        n_cavs = self.scenario.n_cavs
        minutes = self.steps * self.scenario.dt / 60.0
        gaps = [r.min_gap for r in self.per_seed if r.min_gap is not None]
        return {
            "collisions_avg": float(col.mean()),
            "collisions_std": float(col.std(ddof=0)),
            "collisions_best": int(col.min()),
            "cav_cav_avg": float(np.mean([r.cav_cav for r in self.per_seed])),
            "cav_slow_avg": float(np.mean([r.cav_slow for r in self.per_seed])),
            "road_departures_avg": float(np.mean([r.road_departures for r in self.per_seed])),
            "mean_speed": float(np.mean([r.mean_speed for r in self.per_seed])),
            "background_speed": _mean_or_none([r.background_speed for r in self.per_seed]),
            "slow_into_cav_avg": float(np.mean([r.slow_into_cav for r in self.per_seed])),
            "lane_changes_per_cav_per_min": float(np.mean([r.lane_changes for r in self.per_seed]))
            / max(n_cavs, 1)
            / minutes,
            "min_gap": min(gaps) if gaps else None,
            "hesitations_avg": float(np.mean([r.hesitations for r in self.per_seed])),
            "lateral_rms": _mean_or_none([r.lateral_rms for r in self.per_seed]),
            "lane_reach_s": _mean_or_none([r.lane_reach_s for r in self.per_seed]),
            "reach_rate": _mean_or_none([r.reach_rate for r in self.per_seed]),
            "decide_ms": float(np.mean([r.decide_ms for r in self.per_seed])),
            "steps_per_s": float(np.mean([r.steps_per_s for r in self.per_seed])),
            **self._regime_summary(),
            **self._intervals(),
        }

    def _intervals(self) -> dict[str, Any]:
        """The number of runs, the share of them without a collision, and the 95 % intervals of the collisions and
        the mean speed (see :mod:`~comocavs_sumo.evaluation.statistics`)."""
        if not self.per_seed:
            return {}
        collisions, speed = self.collisions_interval(), self.speed_interval()
        return {
            "runs": len(self.per_seed),
            "collision_free_share": float(np.mean([r.collisions == 0 for r in self.per_seed])),
            "collisions_ci": [collisions.low, collisions.high],
            "mean_speed_ci": [speed.low, speed.high],
        }

    def speed_interval(self) -> Interval:
        """The mean CAV speed over the runs with its 95 % interval."""
        return mean_interval([r.mean_speed for r in self.per_seed])

    def collisions_interval(self) -> Interval:
        """Collisions per run with their 95 % interval."""
        return mean_interval([r.collisions for r in self.per_seed])

    def _regime_summary(self) -> dict[str, Any]:
        """Regime shares and speeds over all seeds (every seed has the same CAV time, so shares average exactly)."""
        if not self.per_seed or any(not r.regime_share for r in self.per_seed):
            return {}  # results written before the regimes were measured
        share = {name: float(np.mean([r.regime_share[name] for r in self.per_seed])) for name in REGIMES}
        speed = {}
        for name in REGIMES:
            weights = [(r.regime_share[name], r.regime_speed[name]) for r in self.per_seed if r.regime_speed[name]]
            total = sum(w for w, _ in weights)
            speed[name] = sum(w * v for w, v in weights) / total if total > 0 else None
        return {
            "regime_share": share,
            "regime_speed": speed,
            "shield_capped_by_safe_speed": float(np.mean([r.shield_capped_by_safe_speed for r in self.per_seed])),
            "shield_capped_by_lane_change_speed": float(
                np.mean([r.shield_capped_by_lane_change_speed for r in self.per_seed])
            ),
            "shield_capped_by_edge_guard": float(np.mean([r.shield_capped_by_edge_guard for r in self.per_seed])),
            "shield_vetoes_avg": float(np.mean([r.shield_vetoes for r in self.per_seed])),
            "shield_steering_replaced": float(np.mean([r.shield_steering_replaced for r in self.per_seed])),
            "steering_beyond_limit": float(np.mean([r.steering_beyond_limit for r in self.per_seed])),
            "steering_rate_beyond_limit": float(np.mean([r.steering_rate_beyond_limit for r in self.per_seed])),
            "sumo_unregistrable": float(np.mean([r.sumo_unregistrable for r in self.per_seed])),
        }

    def to_dict(self) -> dict[str, Any]:
        marks = {"allowed_contract_mismatches": list(self.contract_mismatches)} if self.contract_mismatches else {}
        if self.controller_overrides:
            marks["controller_overrides"] = list(self.controller_overrides)
        if self.stack is not None:
            marks["stack"] = self.stack
        if self.rerun_seeds:
            marks["rerun_seeds"] = list(self.rerun_seeds)
        if self.failed_seeds:
            marks["failed_seeds"] = list(self.failed_seeds)
        return {
            "version": __version__,
            "controller": self.controller,
            "backbone": self.backbone,
            "steps": self.steps,
            "seeds": list(self.seeds),
            "scenario": self.scenario.to_dict(),
            "lateral_resolution_used": self.lateral_resolution_used,
            **({"policies": self.policies} if self.policies else {}),
            **marks,
            "per_seed": [{k: v for k, v in asdict(r).items() if k != "policy" or v is not None} for r in self.per_seed],
            "summary": self.summary(),
        }

    def table(self) -> str:
        """Per-seed rows and the summary, as aligned text."""
        head = (
            "seed",
            "collisions",
            "CAV-CAV",
            "CAV-slow",
            "road dep.",
            "speed m/s",
            "lane ch.",
            "min gap m",
            "hesit.",
            "steps/s",
        )
        rows = [
            (
                str(r.seed) if r.policy is None else f"{r.seed} (policy {self.policies.index(r.policy)})",
                str(r.collisions),
                str(r.cav_cav),
                str(r.cav_slow),
                str(r.road_departures),
                f"{r.mean_speed:.3f}",
                str(r.lane_changes),
                _fmt_gap(r.min_gap),
                str(r.hesitations),
                f"{r.steps_per_s:.0f}",
            )
            for r in self.per_seed
        ]
        widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
        lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
        lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
        s = self.summary()
        name = self.controller + (f" ({self.backbone})" if self.backbone else "")
        runs = f"{len(self.per_seed)} seed(s)"
        if self.policies:
            runs = f"{len(self.per_seed)} runs ({len(self.policies)} policies x {len(self.seeds)} seeds)"
        lines.append(
            f"{name}: collisions avg {self.collisions_interval().text(2)} / std {s['collisions_std']:.2f}"
            f" / best {s['collisions_best']} over {runs} x {self.steps} steps; mean speed "
            f"{self.speed_interval().text(3)} m/s ([low, high]: 95 % CI); "
            f"{s['lane_changes_per_cav_per_min']:.2f} lane changes per CAV per min"
        )
        if s["lateral_rms"] is not None:
            reach = "-" if s["lane_reach_s"] is None else f"{s['lane_reach_s']:.2f} s"
            rate = "-" if s["reach_rate"] is None else f"{100 * s['reach_rate']:.0f} %"
            lines.append(
                f"tracking: lateral RMS {s['lateral_rms']:.4f} m on the target lane; lane reached in {reach} on "
                f"average, {rate} within {REACH_DEADLINE_S:.0f} s"
            )
        if "regime_share" in s:
            parts = [
                f"{name.replace('_', ' ')} {100 * s['regime_share'][name]:.0f} %"
                + ("" if s["regime_speed"][name] is None else f" at {s['regime_speed'][name]:.2f} m/s")
                for name in REGIMES
            ]
            lines.append("CAV time: " + ", ".join(parts))
            shield_keys = ("shield_capped_by_safe_speed", "shield_capped_by_lane_change_speed", "shield_vetoes_avg")
            if any(s[key] for key in (*shield_keys, "shield_steering_replaced")):
                edge = s["shield_capped_by_edge_guard"]
                lines.append(
                    f"shield: safe speed lowered the speed {100 * s['shield_capped_by_safe_speed']:.0f} % of CAV time, "
                    f"the lane-change cap {100 * s['shield_capped_by_lane_change_speed']:.0f} %"
                    + (f", the edge guard {100 * edge:.1f} %" if edge else "")
                    + f"; the steering preview replaced the steering {100 * s['shield_steering_replaced']:.1f} %"
                    + f"; {s['shield_vetoes_avg']:.1f} lane changes vetoed per run"
                )
        if self.contract_mismatches:
            lines.append(
                "run outside the policy's training contract (--allow-mismatch): " + "; ".join(self.contract_mismatches)
            )
        if self.controller_overrides:
            lines.append("controller settings changed from training: " + "; ".join(self.controller_overrides))
        if self.stack is not None:
            lines.append(f"stack: {self.stack}")
        if self.rerun_seeds:
            lines.append(rerun_line({"": self}))
        if self.failed_seeds:
            lines.append(f"seeds without a run: {' '.join(map(str, self.failed_seeds))} (their process died each time)")
        return "\n".join(lines)


def rerun_line(results: Mapping[str, EvaluationResult]) -> str:
    """One line naming the seeds run again from the start in ``results`` (name -> result; a name may be empty); empty
    when there are none."""
    named = [
        f"{name}: {' '.join(map(str, r.rerun_seeds))}" if name else " ".join(map(str, r.rerun_seeds))
        for name, r in results.items()
        if r.rerun_seeds
    ]
    if not named:
        return ""
    return (
        f"seeds run again from the start: {'; '.join(named)} (the process running them died: SUMO crashed, it was "
        "killed, or its Ray node was lost)"
    )


def _mean_or_none(values: Sequence[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def _fmt_gap(gap: float | None) -> str:
    return "-" if gap is None else f"{gap:.3f}"


def comparison_columns(reference: str | None) -> tuple[str, ...]:
    """The comparison table's header (the probability-of-improvement column names the reference)."""
    return (
        "controller",
        "collisions avg [95 % CI]",
        "std",
        "best",
        "runs without collision",
        "CAV-CAV",
        "CAV-slow",
        "road dep.",
        "mean speed (m/s) [95 % CI]",
        f"P(faster than {reference or '-'})",
        "lane changes /CAV/min",
        "min gap (m)",
        "hesitations",
    )


def faster_probability(result: EvaluationResult, reference: EvaluationResult) -> Interval:
    """P(a run of ``result`` has a higher mean CAV speed than a run of ``reference``), with its interval."""
    return improvement_probability([r.mean_speed for r in result.per_seed], [r.mean_speed for r in reference.per_seed])


def comparison_rows(
    results: Sequence[EvaluationResult], reference: EvaluationResult | None = None
) -> list[tuple[str, ...]]:
    rows = []
    for r in results:
        s = r.summary()
        name = r.controller + (f" ({r.backbone})" if r.backbone else "")
        rows.append(
            (
                name,
                r.collisions_interval().text(2),
                f"{s['collisions_std']:.2f}",
                str(s["collisions_best"]),
                f"{100 * s['collision_free_share']:.0f} %",
                f"{s['cav_cav_avg']:.2f}",
                f"{s['cav_slow_avg']:.2f}",
                f"{s['road_departures_avg']:.2f}",
                r.speed_interval().text(3),
                "-" if reference is None else faster_probability(r, reference).text(2),
                f"{s['lane_changes_per_cav_per_min']:.2f}",
                _fmt_gap(s["min_gap"]),
                f"{s['hesitations_avg']:.1f}",
            )
        )
    return rows


def comparison_markdown(results: Sequence[EvaluationResult], reference: EvaluationResult | None = None) -> str:
    """A side-by-side Markdown table (collisions are per run of ``steps`` steps, averaged over seeds), with each
    controller's probability of driving faster than ``reference``."""
    r0 = results[0]
    columns = comparison_columns(None if reference is None else reference.controller)
    lines = [
        f"Seeds {', '.join(map(str, r0.seeds))}; {r0.steps} steps of {r0.scenario.dt} s; {r0.scenario.n_cavs} CAVs, "
        f"{r0.scenario.n_slow} slow vehicles. Collisions are onsets per run (CAV-CAV + CAV-slow + road departures), "
        "std is the population standard deviation over seeds. [low, high]: the 95 % stratified bootstrap confidence "
        "interval over the runs (rliable). P(faster than X): the probability that a run of the controller has a "
        "higher mean CAV speed than a run of X, with its interval (0.5: not distinguishable).",
        "",
        "| " + " | ".join(columns) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(columns))) + "|",
    ]
    lines += ["| " + " | ".join(row) + " |" for row in comparison_rows(results, reference)]
    return "\n".join(lines) + "\n"


def comparison_text(results: Sequence[EvaluationResult], reference: EvaluationResult | None = None) -> str:
    """The comparison as aligned plain text for the terminal."""
    rows = comparison_rows(results, reference)
    columns = comparison_columns(None if reference is None else reference.controller)
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(columns)]
    lines = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(columns, widths, strict=True)))]
    lines += [
        "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True)))
        for row in rows
    ]
    rerun = rerun_line({r.controller: r for r in results})
    return "\n".join([*lines, rerun] if rerun else lines)
