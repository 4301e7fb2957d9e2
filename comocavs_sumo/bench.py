"""``comocavs bench``: throughput of the environment against the bare SUMO loop, in one run.

Every figure is the median of several timed repeats after a warm-up, measured in this process
(plus worker processes for the VecEnv figures). The floor is libsumo itself: one
``simulationStep`` plus one ``moveToXY`` per CAV; everything the project adds is overhead.
"""

from __future__ import annotations

import os
import platform
import resource
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.cosim import CoSimulation
from comocavs_sumo.paths import MAP_PATH, SUMO_NET_DIR


@dataclass(frozen=True)
class BenchPlan:
    """How long each measurement runs."""

    steps: int
    repeats: int
    warmup: int
    scaling_steps: int
    vec_steps: int

    @classmethod
    def quick(cls) -> BenchPlan:
        return cls(steps=200, repeats=3, warmup=20, scaling_steps=100, vec_steps=60)

    @classmethod
    def full(cls) -> BenchPlan:
        return cls(steps=2000, repeats=5, warmup=100, scaling_steps=1000, vec_steps=500)


SCALING_CAVS = (2, 4, 8, 16)
SCALING_SLOW = (0, 3, 8)


def _median_rate(run: Callable[[], float], repeats: int) -> float:
    """Median of ``repeats`` calls of ``run`` (each returns a rate)."""
    return float(np.median([run() for _ in range(repeats)]))


def _bare_rate(sim: CoSimulation, steps: int, warmup: int) -> float:
    """libsumo alone: CAVs moved along precomputed lane-centre poses, SUMO drives the slow vehicles."""
    snap = sim.reset(sim.cfg.seed)
    n = sim.cfg.n_cavs
    track = sim.track
    lanes = snap.lane[:n].clip(0, 1)
    s0 = snap.s_on_lane[np.arange(n), lanes]
    total = steps + warmup
    speed = 0.8
    poses = [track.lane_pose(lanes, s0 + speed * sim.cfg.dt * (k + 1)) for k in range(total)]  # precomputed, not timed
    v = np.full(n, speed)
    ids = sim.cav_ids
    move, step = sim.sumo.move, sim.sumo.step
    import libsumo

    results = libsumo.vehicle.getAllSubscriptionResults
    for k in range(warmup):
        move(ids, poses[k][0], poses[k][1], v)
        step()
        results()
    t0 = time.perf_counter()
    for k in range(warmup, total):
        move(ids, poses[k][0], poses[k][1], v)
        step()
        results()
    return steps / (time.perf_counter() - t0)


def _core_rate(sim: CoSimulation, steps: int, warmup: int) -> float:
    """The co-simulation core with a fixed command: parked CAVs (bicycle model, moveToXY, snapshot, collisions)."""
    sim.reset(sim.cfg.seed)
    n = sim.cfg.n_cavs
    speed, steer = np.zeros(n), np.zeros(n)
    for _ in range(warmup):
        sim.step(speed, steer)
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step(speed, steer)
    return steps / (time.perf_counter() - t0)


def _expert_env_rate(steps: int, warmup: int, seed: int = 0) -> tuple[float, float]:
    """(simulation steps/s, agent transitions/s) of the expert environment with random actions, in this process."""
    from comocavs_sumo.envs.expert_env import ExpertEnvConfig, MultiAgentExpertEnv

    cfg = ExpertEnvConfig(scenario=ScenarioConfig())
    env = MultiAgentExpertEnv(cfg, seed=seed)
    try:
        env.reset()
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-1, 1, (warmup + steps, env.n_agents, 2))
        for k in range(warmup):
            env.step(actions[k])
        t0 = time.perf_counter()
        for k in range(warmup, warmup + steps):
            env.step(actions[k])
        rate = steps / (time.perf_counter() - t0)
        return rate, rate * env.n_agents
    finally:
        env.close()


def _vec_env_rate(n_workers: int, steps: int, warmup: int) -> tuple[float, int]:
    """(agent transitions/s, peak RSS in KiB of a worker) of the SB3 VecEnv with random actions."""
    from comocavs_sumo.envs.expert_env import ExpertEnvConfig
    from comocavs_sumo.envs.vec_env import make_expert_vec_env

    venv = make_expert_vec_env(ExpertEnvConfig(scenario=ScenarioConfig()), n_workers=n_workers, seed=0)
    try:
        venv.reset()
        rng = np.random.default_rng(0)
        for _ in range(warmup):
            venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)))
        t0 = time.perf_counter()
        for _ in range(steps):
            venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)))
        rate = steps * venv.num_envs / (time.perf_counter() - t0)
    finally:
        venv.close()
    return rate, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss


def _decide_ms(repeats: int = 200) -> dict[str, float | None]:
    """Expert inference time per step for all CAVs (the shipped checkpoint, if present)."""
    from comocavs_sumo.controllers.expert import ExpertPolicy, default_expert_path

    path = default_expert_path(0)
    if not path.is_file():
        return {"expert": None}
    cfg = ScenarioConfig()
    with CoSimulation(cfg) as sim:
        snap = sim.reset(0)
        policy = ExpertPolicy(path, 0, sim.track, cfg)
        target = np.zeros(cfg.n_cavs, dtype=int)
        for _ in range(10):
            policy.commands(snap, target)
        t0 = time.perf_counter()
        for _ in range(repeats):
            policy.commands(snap, target)
        return {"expert": 1e3 * (time.perf_counter() - t0) / repeats}


def _growth(n_vehicles: np.ndarray, cost: np.ndarray) -> dict[str, Any]:
    """Log-log slope of per-step cost against the number of vehicles (1 = linear)."""
    slope = float(np.polyfit(np.log(n_vehicles), np.log(cost), 1)[0])
    return {"loglog_slope": slope, "verdict": "linear or better" if slope <= 1.1 else "worse than linear"}


def run_bench(quick: bool = False, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Measure everything (see the module docstring); returns the JSON-ready result."""
    plan = BenchPlan.quick() if quick else BenchPlan.full()
    say = progress or (lambda _msg: None)
    out: dict[str, Any] = {
        "quick": quick, "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "plan": plan.__dict__,
    }
    cfg = ScenarioConfig()
    with CoSimulation(cfg, net_dir=SUMO_NET_DIR, map_path=MAP_PATH) as sim:
        say("bare SUMO loop")
        out["bare_steps_per_s"] = _median_rate(lambda: _bare_rate(sim, plan.steps, plan.warmup), plan.repeats)
        say("co-simulation core")
        out["core_steps_per_s"] = _median_rate(lambda: _core_rate(sim, plan.steps, plan.warmup), plan.repeats)
        resets = []
        for k in range(max(plan.repeats * 4, 10)):
            sim.reset(k)
            resets.append(sim.last_reset_s)
        out["reset_ms"] = 1e3 * float(np.median(resets))
    say("expert environment")
    rates = [_expert_env_rate(plan.steps, plan.warmup) for _ in range(plan.repeats)]
    env_sim_rate = float(np.median([r[0] for r in rates]))
    out["expert_env_agent_steps_per_s"] = {"in_process": float(np.median([r[1] for r in rates]))}
    out["expert_env_sim_steps_per_s"] = env_sim_rate
    rss = {}
    for workers in (1, 2):
        say(f"expert VecEnv, {workers} worker(s)")
        rate, peak = _vec_env_rate(workers, plan.vec_steps, plan.warmup)
        out["expert_env_agent_steps_per_s"][f"vec_{workers}_workers"] = rate
        rss[f"vec_{workers}_workers"] = peak
    out["gate_env_agent_steps_per_s"] = None  # the gate environment does not exist yet
    out["ratio_core"] = out["core_steps_per_s"] / out["bare_steps_per_s"]
    out["ratio_expert_env"] = env_sim_rate / out["bare_steps_per_s"]
    say("decision latency")
    out["decide_ms"] = _decide_ms()
    say("scaling")
    scaling = []
    for n_slow in SCALING_SLOW:
        for n_cavs in SCALING_CAVS:
            scfg = ScenarioConfig(n_cavs=n_cavs, n_slow=n_slow)
            with CoSimulation(scfg) as sim:
                bare = _median_rate(lambda s=sim: _bare_rate(s, plan.scaling_steps, plan.warmup), max(plan.repeats - 2, 1))
                core = _median_rate(lambda s=sim: _core_rate(s, plan.scaling_steps, plan.warmup), max(plan.repeats - 2, 1))
            scaling.append({"n_cavs": n_cavs, "n_slow": n_slow, "bare_steps_per_s": bare, "core_steps_per_s": core,
                            "core_ms_per_step": 1e3 / core, "bare_ms_per_step": 1e3 / bare})
    vehicles = np.array([r["n_cavs"] + r["n_slow"] for r in scaling], dtype=float)
    cost = np.array([r["core_ms_per_step"] for r in scaling])
    out["scaling"] = {"runs": scaling, "growth": _growth(vehicles, cost)}
    out["peak_rss_kib"] = {"this_process": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "worker": max(rss.values())}
    return out


def bench_table(result: dict[str, Any]) -> str:
    """The benchmark as readable text."""
    rows = [
        ("bare SUMO loop", f"{result['bare_steps_per_s']:.0f} steps/s"),
        ("co-simulation core", f"{result['core_steps_per_s']:.0f} steps/s   (ratio_core {result['ratio_core']:.2f})"),
        ("expert env, in process", f"{result['expert_env_sim_steps_per_s']:.0f} sim steps/s = "
                                   f"{result['expert_env_agent_steps_per_s']['in_process']:.0f} transitions/s   (ratio_expert_env {result['ratio_expert_env']:.2f})"),
        ("expert VecEnv, 1 worker", f"{result['expert_env_agent_steps_per_s']['vec_1_workers']:.0f} transitions/s"),
        ("expert VecEnv, 2 workers", f"{result['expert_env_agent_steps_per_s']['vec_2_workers']:.0f} transitions/s"),
        ("reset", f"{result['reset_ms']:.1f} ms"),
        ("expert decision, all CAVs", "-" if result["decide_ms"]["expert"] is None else f"{result['decide_ms']['expert']:.2f} ms/step"),
        ("peak RSS", f"this process {result['peak_rss_kib']['this_process'] / 1024:.0f} MiB, a worker {result['peak_rss_kib']['worker'] / 1024:.0f} MiB"),
        ("cost growth", f"log-log slope {result['scaling']['growth']['loglog_slope']:.2f} ({result['scaling']['growth']['verdict']})"),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    lines.append("")
    lines.append("scaling (core ms/step; bare ms/step in brackets)")
    runs = result["scaling"]["runs"]
    lines.append("n_slow \\ n_cavs " + "".join(f"{n:>16}" for n in SCALING_CAVS))
    for n_slow in SCALING_SLOW:
        cells = [r for r in runs if r["n_slow"] == n_slow]
        lines.append(f"{n_slow:>15} " + "".join(f"{r['core_ms_per_step']:>8.2f} ({r['bare_ms_per_step']:.2f})" for r in cells))
    return "\n".join(lines)
