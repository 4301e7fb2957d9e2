"""A small search for LC2013's own parameters (Optuna's TPE sampler): ``sumo-lc2013-tuned``, the stronger baseline.

One parameter set for every scenario of the suite: the car following (``tau``, ``min_gap``) and the lane-change
model's ``lcSpeedGain``, ``lcAssertive``, ``lcCooperative`` and ``lcSpeedGainLookahead``. A trial runs LC2013 with its
set on every scenario and seed; its value is the mean over scenarios of its speed over the default LC2013's, and a
trial with more collisions than the default in any scenario loses one per collision above it (so the best trial is
one with no more collisions anywhere, when there is one). The first trial is SUMO's and this project's defaults.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from comocavs_sumo.base.config import ScenarioConfig, load_scenario, scenario_label, scenario_path
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.sumo_lane_change import TUNED_KEYS
from comocavs_sumo.evaluation.runner import EvaluationBatch

SEARCH_SPACE: dict[str, tuple[float, float]] = {
    "tau": (0.3, 1.0),
    "min_gap": (0.05, 0.2),
    "lc_speed_gain": (0.0, 5.0),
    "lc_assertive": (1.0, 5.0),
    "lc_cooperative": (0.0, 1.0),
    "lc_speed_gain_lookahead": (0.0, 5.0),
}
"""Each parameter's range (uniform); ``tau`` in s, ``min_gap`` in lab m."""
DEFAULTS: dict[str, float] = {
    "tau": 0.5,
    "min_gap": 0.10,
    "lc_speed_gain": 1.0,
    "lc_assertive": 1.0,
    "lc_cooperative": 1.0,
    "lc_speed_gain_lookahead": 0.0,
}
"""The first trial: ``sumo_driver``'s tau and min_gap, and SUMO's defaults of LC2013's parameters."""
assert tuple(SEARCH_SPACE) == TUNED_KEYS == tuple(DEFAULTS)


@dataclasses.dataclass
class Trial:
    number: int
    params: dict[str, float]
    collisions: dict[str, float]
    """Collisions per run, per scenario."""
    speed: dict[str, float]
    """Mean CAV speed (m/s), per scenario."""
    speed_ratio: float
    """Mean over scenarios of the speed over the default LC2013's."""
    excess_collisions: float
    """Collisions per run above the default's, summed over the scenarios where there are more."""

    @property
    def value(self) -> float:
        return self.speed_ratio - self.excess_collisions


def with_params(cfg: ScenarioConfig, params: dict[str, float]) -> ScenarioConfig:
    return cfg.replace(sumo_driver=dataclasses.replace(cfg.sumo_driver, **params))


def search_lc2013(
    scenarios: Sequence[str],
    seeds: Sequence[int],
    steps: int,
    trials: int,
    sampler_seed: int = 0,
    workers: int = 1,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    announce: Callable[[Trial], None] | None = None,
) -> list[Trial]:
    """Run the search (see the module docstring); the trials in order, the first the defaults."""
    configs = {scenario_label(name): load_scenario(scenario_path(name)) for name in scenarios}
    if len(configs) != len(scenarios):
        raise ConfigError(f"--scenarios {' '.join(scenarios)} names a scenario twice")

    def run(params: dict[str, float]) -> tuple[dict[str, float], dict[str, float]]:
        batch = EvaluationBatch(workers, False, progress=False)
        for name, cfg in configs.items():
            batch.add(name, "sumo-lc2013", with_params(cfg, params), seeds, steps, None, net_dir, map_path)
        done = {name: result.summary() for name, result in batch.results().items()}
        return {n: s["collisions_avg"] for n, s in done.items()}, {n: s["mean_speed"] for n, s in done.items()}

    reference: dict[str, dict[str, float]] = {}
    found: list[Trial] = []

    def objective(trial: optuna.Trial) -> float:
        params = {name: trial.suggest_float(name, low, high) for name, (low, high) in SEARCH_SPACE.items()}
        collisions, speed = run(params)
        if not reference:
            reference.update(collisions=collisions, speed=speed)
        ratio = float(np.mean([speed[n] / reference["speed"][n] for n in configs]))
        excess = float(sum(max(collisions[n] - reference["collisions"][n], 0.0) for n in configs))
        done = Trial(trial.number, params, collisions, speed, ratio, excess)
        found.append(done)
        if announce is not None:
            announce(done)
        return done.value

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=sampler_seed))
    study.enqueue_trial(DEFAULTS)
    study.optimize(objective, n_trials=trials)
    return found


def best_trial(trials: Sequence[Trial]) -> Trial:
    """The trial with the highest value (the first of equals)."""
    return max(trials, key=lambda t: (t.value, -t.number))


def search_report(trials: Sequence[Trial], command: str, seeds: Sequence[int], steps: int) -> dict[str, Any]:
    best = best_trial(trials)
    return {
        "command": command,
        "seeds": list(seeds),
        "steps": steps,
        "search_space": {k: list(v) for k, v in SEARCH_SPACE.items()},
        "best": best.number,
        "trials": [{**dataclasses.asdict(t), "value": t.value} for t in trials],
    }


def search_markdown(trials: Sequence[Trial], command: str) -> str:
    """One row per trial: its parameters, speed ratio, collisions above the default's; the best in bold."""
    best = best_trial(trials).number
    names = list(SEARCH_SPACE)
    lines = [
        "# LC2013's parameters, searched",
        "",
        f"Made by `{command}`. Speed ratio: mean over the scenarios of the mean CAV speed over the default LC2013's "
        "(trial 0); excess: collisions per run above the default's, summed over the scenarios with more.",
        "",
        "| trial | " + " | ".join(names) + " | speed ratio | excess collisions |",
        "|---:|" + "---:|" * (len(names) + 2),
    ]
    for t in trials:
        cells = [f"{t.params[n]:.3f}" for n in names] + [f"{t.speed_ratio:.3f}", f"{t.excess_collisions:.2f}"]
        mark = "**" if t.number == best else ""
        lines.append(f"| {mark}{t.number}{mark} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def tuned_yaml(trial: Trial, command: str) -> str:
    """The tuned parameters as ``sumo-lc2013-tuned`` reads them."""
    rows = "\n".join(f"  {k}: {trial.params[k]!r}" for k in SEARCH_SPACE)
    return (
        f"# LC2013's parameters for sumo-lc2013-tuned: trial {trial.number} of `{command}`\n"
        f"# (speed {trial.speed_ratio:.3f} x the default LC2013's over the scenarios; collisions above the default's: "
        f"{trial.excess_collisions:.2f}). tau in s, min_gap in lab m.\n"
        f"sumo_driver:\n{rows}\n"
    )
