"""Where a cdgmp evaluation step's time goes, part by part: each part's method wrapped with a timer for one
evaluation (cProfile's own cost per call distorts torch's many small calls, so it cannot say this)."""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from typing import Any

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.evaluation.runner import evaluate

CDGMP_STEP_PARTS: dict[str, str] = {
    "gate_observation": "gate observation",
    "gate_forward": "the Transformer gate's forward and the decision's own code",
    "lane_change_check": "lane-change check (gaps, lanes)",
    "expert_observations": "expert observations",
    "expert_forwards": "the two experts' forwards",
    "speed_cap": "speed cap",
    "steering_preview": "steering preview (the compiled kernel)",
    "decision": "decision (`Controller.act`, all of the above)",
    "cosim_step": "co-simulation step (bicycle, `moveToXY`, SUMO, snapshot, collisions)",
    "whole_step": "whole step (with the metrics and the re-spawns)",
}
"""The parts' keys in ``comocavs bench``'s ``cdgmp_step_ms``, with what each holds."""

_TIMED: tuple[tuple[str, str, str, str], ...] = (
    ("gate_observation", "comocavs_sumo.envs.observations", "GateObservationBuilder", "build"),
    ("lane_change_check", "comocavs_sumo.control.shield", "SafetyShield", "gaps"),
    ("lane_change_check", "comocavs_sumo.control.shield", "SafetyShield", "lanes"),
    ("expert_observations", "comocavs_sumo.learning.policies", "ExpertPolicy", "observations"),
    ("expert_forwards", "comocavs_sumo.learning.policies", "ExpertPolicy", "predict"),
    ("speed_cap", "comocavs_sumo.control.shield", "SafetyShield", "capped_speed"),
    ("steering_preview", "comocavs_sumo.control.shield", "SafetyShield", "steering"),
    ("cosim_step", "comocavs_sumo.sim.cosim", "CoSimulation", "step"),
    ("decision", "comocavs_sumo.learning.controllers", "CdgmpController", "act"),
)
_INSIDE_DECISION = tuple(dict.fromkeys(key for key, *_ in _TIMED if key not in ("cosim_step", "decision")))
"""The timed parts that run inside ``Controller.act`` (each once)."""


def cdgmp_step_ms(cfg: ScenarioConfig, steps: int, seed: int = 0) -> dict[str, float]:
    """ms per step of each part of one cdgmp evaluation (the default stack's first training seed, scenario seed
    ``seed``); the gate's forward is what the decision spends beyond its timed parts, the whole step the run's wall
    time. The methods are restored afterwards, whatever happens."""
    spent: dict[str, float] = dict.fromkeys(CDGMP_STEP_PARTS, 0.0)

    def timed(key: str, method: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - t0

        return wrapper

    originals = []
    try:
        for key, module, cls, name in _TIMED:
            owner = getattr(importlib.import_module(module), cls)
            originals.append((owner, name, owner.__dict__[name]))
            setattr(owner, name, timed(key, owner.__dict__[name]))
        result = evaluate("cdgmp", cfg, [seed], steps, progress=False)
    finally:
        for owner, name, method in reversed(originals):
            setattr(owner, name, method)
    ms = {key: 1e3 * s / steps for key, s in spent.items()}
    ms["gate_forward"] = ms["decision"] - sum(ms[key] for key in _INSIDE_DECISION)
    ms["whole_step"] = 1e3 * result.per_seed[0].wall_s / steps
    return ms


def cdgmp_step_table(parts: dict[str, dict[str, Any]]) -> str:
    """A Markdown table of ``bench``'s ``cdgmp_step_ms``: a row per part, a column per traffic."""
    header = " | ".join(f"{p['n_cavs']} CAVs, {p['n_slow']} slow" for p in parts.values())
    lines = [f"| part (ms per step) | {header} |", "| --- |" + " ---: |" * len(parts)]
    for key, label in CDGMP_STEP_PARTS.items():
        bold = key in ("decision", "whole_step")
        cells = " | ".join(f"**{p['ms'][key]:.3f}**" if bold else f"{p['ms'][key]:.3f}" for p in parts.values())
        lines.append(f"| {'**' + label + '**' if bold else label} | {cells} |")
    return "\n".join(lines)
