"""Where the step time goes: cProfile of the co-simulation core, or of the expert or gate environment; or the parts of
a cdgmp evaluation step, each timed (as `comocavs bench` reports them in `cdgmp_step_ms`).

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--target", choices=("core", "expert", "gate", "cdgmp"), default="expert")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--n-cavs", type=int, default=6, help="cdgmp: the CAVs")
    parser.add_argument("--n-slow", type=int, default=3, help="cdgmp: the slow vehicles")
    args = parser.parse_args()
    if args.target == "cdgmp":
        from comocavs_sumo.evaluation.step_parts import CDGMP_STEP_PARTS, cdgmp_step_ms

        parts = cdgmp_step_ms(ScenarioConfig(n_cavs=args.n_cavs, n_slow=args.n_slow), args.steps)
        for key, label in CDGMP_STEP_PARTS.items():
            print(f"{parts[key]:7.3f} ms/step  {label}")
        return
    prof = profile_core(args.steps) if args.target == "core" else profile_env(args.target, args.steps)
    pstats.Stats(prof).strip_dirs().sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
