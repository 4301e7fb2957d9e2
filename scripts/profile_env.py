"""Where the step time goes: cProfile of the co-simulation core, or of the expert or gate environment; or the parts of
a cdgmp evaluation step, each timed (cProfile's own cost distorts torch's many small calls).

.venv/bin/python scripts/profile_env.py [--steps 2000] [--target core|expert|gate|cdgmp] [--top 25]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.sim.cosim import CoSimulation


def profile_core(steps: int) -> cProfile.Profile:
    with CoSimulation(ScenarioConfig()) as sim:
        sim.reset(0)
        speed, steer = np.zeros(6), np.zeros(6)
        prof = cProfile.Profile()
        prof.enable()
        for _ in range(steps):
            sim.step(speed, steer)
        prof.disable()
    return prof


def profile_env(kind: str, steps: int) -> cProfile.Profile:
    """The training environment ``kind`` (expert or gate) on the default scenario with random actions, as ``comocavs
    bench`` runs it."""
    from comocavs_sumo.evaluation.bench import _env_config, _random_actions
    from comocavs_sumo.learning.kinds import PolicyEnvFactory

    env = PolicyEnvFactory(kind, _env_config(kind))(0)
    try:
        env.reset()
        actions = _random_actions(env.action_space, np.random.default_rng(0), steps, env.n_agents)
        prof = cProfile.Profile()
        prof.enable()
        for k in range(steps):
            env.step(actions[k])
        prof.disable()
    finally:
        env.close()
    return prof


CDGMP_PARTS = (
    ("gate observation", "comocavs_sumo.envs.observations", "GateObservationBuilder", "build"),
    ("lane-change check (gaps, lanes)", "comocavs_sumo.control.shield", "SafetyShield", "gaps"),
    ("lane-change check (gaps, lanes)", "comocavs_sumo.control.shield", "SafetyShield", "lanes"),
    ("expert observations", "comocavs_sumo.learning.policies", "ExpertPolicy", "observations"),
    ("expert forwards", "comocavs_sumo.learning.policies", "ExpertPolicy", "predict"),
    ("speed cap", "comocavs_sumo.control.shield", "SafetyShield", "capped_speed"),
    ("steering preview", "comocavs_sumo.control.shield", "SafetyShield", "steering"),
    ("co-simulation step (bicycle, moveToXY, SUMO, snapshot, collisions)", "comocavs_sumo.sim.cosim", "CoSimulation",
     "step"),
)  # fmt: skip


def profile_cdgmp(steps: int, n_cavs: int, n_slow: int) -> dict[str, float]:
    """ms per step of each part of a cdgmp evaluation (the default stack's first gate, seed 0), by wrapping each part's
    method with a timer; ``decision`` is ``Controller.act`` whole, and the gate's forward what it leaves to the
    others."""
    import importlib
    import time

    from comocavs_sumo.evaluation.runner import evaluate

    spent: dict[str, float] = {}

    def timed(label, method):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t0

        return wrapper

    from comocavs_sumo.learning.controllers import CdgmpController

    parts = [*CDGMP_PARTS, ("decision", "comocavs_sumo.learning.controllers", "CdgmpController", "act")]
    originals = []
    for label, module, cls, name in parts:
        owner = getattr(importlib.import_module(module), cls)
        originals.append((owner, name, getattr(owner, name)))
        setattr(owner, name, timed(label, getattr(owner, name)))
    try:
        result = evaluate("cdgmp", ScenarioConfig(n_cavs=n_cavs, n_slow=n_slow), [0], steps, progress=False)
    finally:
        for owner, name, method in originals:
            setattr(owner, name, method)
    assert CdgmpController.act is originals[-1][2]
    ms = {label: 1e3 * s / steps for label, s in spent.items()}
    inside = sum(v for k, v in ms.items() if k not in ("decision", CDGMP_PARTS[-1][0]))
    ms["gate forward and the rest of the decision"] = ms["decision"] - inside
    ms["whole step (the run's wall time)"] = 1e3 * result.per_seed[0].wall_s / steps
    return ms


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--target", choices=("core", "expert", "gate", "cdgmp"), default="expert")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--n-cavs", type=int, default=6, help="cdgmp: the CAVs")
    parser.add_argument("--n-slow", type=int, default=3, help="cdgmp: the slow vehicles")
    args = parser.parse_args()
    if args.target == "cdgmp":
        for label, ms in profile_cdgmp(args.steps, args.n_cavs, args.n_slow).items():
            print(f"{ms:7.3f} ms/step  {label}")
        return
    prof = profile_core(args.steps) if args.target == "core" else profile_env(args.target, args.steps)
    pstats.Stats(prof).strip_dirs().sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
