"""Soak test of the training environment: memory, vehicle bookkeeping and clock over a long run.

    .venv/bin/python scripts/soak.py [--steps 200000] [--check-every 1000] [--json soak.json]

Runs the multi-agent expert environment (all CAVs + slow vehicles, random actions, so there are
many re-spawns and scenario re-draws) in this process and checks, every ``--check-every``
steps, that SUMO holds exactly the expected vehicles and that SUMO's clock equals the steps
since the last scenario reset times dt. Reports RSS at the start (after warm-up) and the end.
Exit status 1 when a check fails or memory grows by more than 5 %.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

from comocavs_sumo.envs.expert_env import ExpertEnvConfig, MultiAgentExpertEnv

WARMUP_STEPS = 2000
MAX_RSS_GROWTH = 0.05


def rss_mib() -> float:
    """Current resident set size of this process (MiB), from /proc (ru_maxrss is only the peak)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def soak(steps: int, check_every: int, seed: int = 0) -> dict:
    env = MultiAgentExpertEnv(ExpertEnvConfig(), seed=seed)
    expected = set(env.sim.ids)
    rng = np.random.default_rng(seed)
    problems: list[str] = []
    try:
        env.reset()
        for _ in range(WARMUP_STEPS):
            env.step(rng.uniform(-1, 1, (env.n_agents, 2)))
        rss_start = rss_mib()
        t0 = time.perf_counter()
        terminated = truncated = 0
        for k in range(1, steps + 1):
            out = env.step(rng.uniform(-1, 1, (env.n_agents, 2)))
            terminated += int(out.terminated.sum())
            truncated += int(out.truncated.sum())
            if k % check_every == 0:
                present = env.sim.sumo.vehicle_ids()
                if len(present) != len(set(present)) or set(present) != expected:
                    problems.append(f"step {k}: SUMO holds {sorted(present)}, expected {sorted(expected)}")
                sumo_time = env.sim.sumo.time
                # SUMO's clock: one insertion step at reset, then one step per environment step since the last re-draw.
                expected_time = (env.sim_steps + 1) * env.cfg.scenario.dt
                if abs(sumo_time - expected_time) > 1e-6:
                    problems.append(f"step {k}: SUMO time {sumo_time} s, expected {expected_time} s")
        wall = time.perf_counter() - t0
        rss_end = rss_mib()
    finally:
        env.close()
    growth = (rss_end - rss_start) / rss_start
    return {
        "steps": steps,
        "agents": env.n_agents,
        "transitions": steps * env.n_agents,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "rss_start_mib": rss_start,
        "rss_end_mib": rss_end,
        "rss_growth": growth,
        "episodes_terminated": terminated,
        "episodes_truncated": truncated,
        "checks": steps // check_every,
        "problems": problems,
        "ok": not problems and growth <= MAX_RSS_GROWTH,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--check-every", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    if args.steps < 1 or args.check_every < 1:
        print("soak: --steps and --check-every must be >= 1", file=sys.stderr)
        return 2
    result = soak(args.steps, args.check_every, args.seed)
    print(json.dumps({k: v for k, v in result.items() if k != "problems"}, indent=2))
    for problem in result["problems"][:20]:
        print(f"soak: {problem}", file=sys.stderr)
    if args.json:
        from comocavs_sumo.base.io import write_json_atomic

        write_json_atomic(args.json, result)
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
