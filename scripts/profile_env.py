"""Where the step time goes: cProfile of the co-simulation core and of the expert environment.

    .venv/bin/python scripts/profile_env.py [--steps 2000] [--target core|expert] [--top 25]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats

import numpy as np

from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.cosim import CoSimulation
from comocavs_sumo.envs.expert_env import ExpertEnvConfig, MultiAgentExpertEnv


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


def profile_expert(steps: int) -> cProfile.Profile:
    env = MultiAgentExpertEnv(ExpertEnvConfig(scenario=ScenarioConfig()), seed=0)
    try:
        env.reset()
        actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.n_agents, 2))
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
    parser.add_argument("--target", choices=("core", "expert"), default="expert")
    parser.add_argument("--top", type=int, default=25)
    args = parser.parse_args()
    prof = profile_core(args.steps) if args.target == "core" else profile_expert(args.steps)
    pstats.Stats(prof).strip_dirs().sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
