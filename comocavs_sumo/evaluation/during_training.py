"""A training run's policy evaluated as it trains (``train-* --eval-every N``): the deterministic policy, driven by
its controller, on fixed scenarios and scenario seeds, against SUMO's LC2013 on the same traffic: the suite's
measure, on a few cells, at every N-th iteration (:class:`~comocavs_sumo.learning.training.PolicyEvaluator`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig, check_count, load_scenario, scenario_path
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.base.workers import MAX_WORKERS
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.evaluation.registry import controller_class
from comocavs_sumo.evaluation.runner import evaluate

CONTROLLER_OF_KIND = {"expert": "expert", "gate": "cdgmp", "monolithic": "monolithic"}
"""The controller that drives with a policy of each kind."""
REFERENCE = "sumo-lc2013"


@dataclass
class FixedScenarioEvaluation:
    """Evaluates a saved policy of ``kind`` on ``scenarios`` x ``seeds`` for ``steps`` steps each: its speed over
    LC2013's on the same runs (the mean over the scenarios), its mean speed and its collisions per run, and each
    scenario's speed ratio. LC2013 runs once, at the first call; each call's runs go to ``workers`` processes."""

    kind: str
    scenarios: Sequence[str]
    """Named scenarios of the suite."""
    seeds: Sequence[int]
    steps: int
    lane: int | None = None
    """The expert's lane (expert policies)."""
    workers: int = 2
    """Processes the seeds' runs go to (one seed runs in this process: the training's own simulations are in its
    worker processes, see :func:`~comocavs_sumo.learning.training.run_training`)."""
    net_dir: Path = SUMO_NET_DIR
    map_path: Path = MAP_PATH
    _configs: dict[str, ScenarioConfig] = field(default_factory=dict, init=False, repr=False)
    _reference: dict[str, float] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        check_count("workers", self.workers, 1, MAX_WORKERS, "one SUMO process each")
        defaults = controller_class(CONTROLLER_OF_KIND[self.kind]).scenario_defaults  # as `evaluate` runs it
        self._configs = {name: load_scenario(scenario_path(name), **defaults) for name in self.scenarios}

    def __call__(self, policy: Path) -> dict[str, float]:
        if not self._reference:
            self._reference = {name: self._mean_speed(REFERENCE, cfg, None)[0] for name, cfg in self._configs.items()}
        options = ControllerOptions(checkpoint=Path(policy), lane=self.lane)
        speeds, collisions = {}, []
        for name, cfg in self._configs.items():
            speeds[name], hits = self._mean_speed(CONTROLLER_OF_KIND[self.kind], cfg, options)
            collisions.append(hits)
        ratios = {name: speeds[name] / self._reference[name] for name in speeds}
        return {
            "speed_ratio_to_lc2013": float(np.mean(list(ratios.values()))),
            "mean_speed": float(np.mean(list(speeds.values()))),
            "collisions_per_run": float(np.mean(collisions)),
            **{f"speed_ratio/{name}": ratio for name, ratio in ratios.items()},
        }

    def _mean_speed(
        self, controller: str, cfg: ScenarioConfig, options: ControllerOptions | None
    ) -> tuple[float, float]:
        result = evaluate(
            controller, cfg, list(self.seeds), self.steps, options, net_dir=self.net_dir, map_path=self.map_path,
            progress=False, workers=self.workers,
        )  # fmt: skip
        runs = result.per_seed
        return float(np.mean([r.mean_speed for r in runs])), float(np.mean([r.collisions for r in runs]))
