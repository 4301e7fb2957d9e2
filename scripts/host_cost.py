"""What running an env's simulation in a worker process costs: PettingZoo env steps/s in this process and in a
worker, paired rounds, medians (the figures of docs/environments.md).

    .venv/bin/python scripts/host_cost.py [--rounds 3] [--steps 400]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import comocavs_sumo


def steps_per_s(env, steps: int) -> float:
    env.reset(seed=0)
    actions = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(steps)]
    t0 = time.perf_counter()
    for action in actions:
        if not env.agents:
            env.reset()
        env.step(action)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=3, help="paired rounds (in the process, then in a worker)")
    p.add_argument("--steps", type=int, default=400, help="random-action steps per measurement")
    args = p.parse_args()
    for kind in ("expert", "gate"):
        rates: dict[str, list[float]] = {"here": [], "worker": []}
        for _ in range(args.rounds):
            for where, in_process in (("here", True), ("worker", False)):
                env = comocavs_sumo.parallel_env(kind, in_process=in_process)
                rates[where].append(steps_per_s(env, args.steps))
                env.close()
        here, worker = (float(np.median(rates[k])) for k in ("here", "worker"))
        print(
            f"{kind}: {here:.0f} steps/s in this process, {worker:.0f} in a worker "
            f"(ratio {worker / here:.2f}, {1e6 / worker - 1e6 / here:.0f} us more per step)"
        )


if __name__ == "__main__":
    main()
