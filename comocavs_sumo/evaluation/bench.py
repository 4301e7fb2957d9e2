"""``comocavs bench``: throughput of the environment against the bare SUMO loop, and of training against its
environment, in one run.

Every figure is the median of several timed repeats after a warm-up (the bare loop's and the
core's steps/s: their fastest repeat), measured in this process (plus worker processes for the
VecEnv and training figures). The floor is libsumo itself: one
``simulationStep`` plus one ``moveToXY`` per CAV; everything the project adds is overhead. The
same loop over TraCI (``ratio_traci``) shows what a SUMO process and its socket cost.

The bare loop and the core replay one recorded drive (:class:`RecordedDrive`), so that SUMO does
the same work in both and their ratio is the project's overhead alone; they run alternately,
and ``ratio_core`` is the median of the pairs' ratios (each pair saw the same machine).
The training environments run with random actions, as PPO's first iterations do; there the
CAVs collide and leave the road all the time, which makes SUMO's own calls dearer than in the
bare loop, so the bench also times those calls inside each environment (``*_env_ms_per_step``)
and says what the ratio would be if the project added nothing to them (``*_sumo_only``), and
times the expert environment driven by the shipped expert (``ratio_expert_env_trained``), the
regime of most of training. Training runs a few PPO iterations of the shipped presets and is
compared with the same config's environment alone (``ratio_train_*``).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR, TRAINING_CONFIG_DIR
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.control.rule import RuleController
from comocavs_sumo.envs.vec_env import CoSimVecEnv
from comocavs_sumo.evaluation.registry import make_controller
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.evaluation.step_parts import CDGMP_STEP_PARTS, cdgmp_step_ms
from comocavs_sumo.learning.checkpoints import EXPERT_KIND, expert_checkpoint, load_policy
from comocavs_sumo.learning.env_makers import parallel_env
from comocavs_sumo.learning.inference import deterministic_actions
from comocavs_sumo.learning.kinds import PolicyEnvFactory, load_config, policy_kind, training_job
from comocavs_sumo.learning.training import training_rate
from comocavs_sumo.sim.cosim import CoSimulation
from comocavs_sumo.sim.sumo_sim import SumoBackend


@dataclass(frozen=True)
class BenchPlan:
    """How long each measurement runs."""

    steps: int
    repeats: int
    warmup: int
    scaling_steps: int
    vec_steps: int
    train_iterations: int
    """PPO iterations timed per training figure (after one warm-up iteration)."""

    @classmethod
    def quick(cls) -> BenchPlan:
        return cls(steps=200, repeats=3, warmup=20, scaling_steps=100, vec_steps=60, train_iterations=1)

    @classmethod
    def full(cls) -> BenchPlan:
        return cls(steps=2000, repeats=7, warmup=100, scaling_steps=1000, vec_steps=500, train_iterations=4)


TRAINING_PRESETS = {"expert": "tuned_starts", "gate": "fast"}
"""The presets of the shipped experts and gates (training/checkpoints/README.md), whose training the bench times."""
SUMO_DEFAULT_MATCH_RADIUS = 10.0
"""Lab metres: SUMO's own moveToXY search radius (100 SUMO m), for the bare loop as SUMO ships it."""
SCALING_CAVS = (2, 4, 8, 16)
STARTUP_STEPS = 200
"""Steps of the ``evaluate`` run whose start-up the bench times."""
SCALING_SLOW = (0, 3, 8)


def _median_rate(run: Callable[[], float], repeats: int) -> float:
    """Median of ``repeats`` calls of ``run`` (each returns a rate)."""
    return float(np.median([run() for _ in range(repeats)]))


@dataclass(frozen=True)
class RecordedDrive:
    """The ``rule`` driver's commands and the CAV poses they produced, step by step from ``reset(seed)`` (recorded
    untimed).

    The simulation is deterministic, so replaying either from the same reset reproduces the same
    drive: the bare loop places the CAVs at the recorded poses, the core integrates the recorded
    commands. Both then make SUMO do the same work (the same CAV motion, the same reactions of
    the slow vehicles), and neither pays for the driver.
    """

    speed: list[np.ndarray]
    steering: list[np.ndarray]
    xy: list[np.ndarray]
    heading: list[np.ndarray]
    cav_speed: list[np.ndarray]

    @classmethod
    def record(cls, sim: CoSimulation, steps: int) -> RecordedDrive:
        snap = sim.reset(sim.cfg.seed)
        driver = RuleController(sim.track, sim.cfg)
        driver.reset(snap)
        n = sim.cfg.n_cavs
        drive = cls([], [], [], [], [])
        for _ in range(steps):
            cmd = driver.act(sim.snapshot)
            snap = sim.step(cmd.speed, cmd.steering).snapshot
            for store, value in zip(
                (drive.speed, drive.steering, drive.xy, drive.heading, drive.cav_speed),
                (cmd.speed, cmd.steering, snap.xy[:n], snap.heading[:n], snap.speed[:n]),
                strict=True,
            ):
                store.append(np.array(value))
        return drive

    def __len__(self) -> int:
        return len(self.speed)


def _bare_rate(sim: CoSimulation, drive: RecordedDrive, warmup: int) -> float:
    """libsumo alone: the CAVs placed at the recorded poses by moveToXY, SUMO drives the slow vehicles."""
    sim.reset(sim.cfg.seed)
    ids = sim.cav_ids
    move, step, results = sim.sumo.move, sim.sumo.step, sim.sumo.subscription_results
    xy, heading, speed = drive.xy, drive.heading, drive.cav_speed
    for k in range(warmup):
        move(ids, xy[k], heading[k], speed[k])
        step()
        results()
    t0 = time.perf_counter()
    for k in range(warmup, len(drive)):
        move(ids, xy[k], heading[k], speed[k])
        step()
        results()
    return (len(drive) - warmup) / (time.perf_counter() - t0)


def _core_rate(sim: CoSimulation, drive: RecordedDrive, warmup: int) -> float:
    """The co-simulation core (bicycle model, moveToXY, snapshot, collisions) integrating the recorded commands."""
    sim.reset(sim.cfg.seed)
    speed, steering = drive.speed, drive.steering
    for k in range(warmup):
        sim.step(speed[k], steering[k])
    t0 = time.perf_counter()
    for k in range(warmup, len(drive)):
        sim.step(speed[k], steering[k])
    return (len(drive) - warmup) / (time.perf_counter() - t0)


def _env_config(kind: str) -> Any:
    """The training environment ``kind`` on the default scenario (6 CAVs, 3 slow vehicles)."""
    return policy_kind(kind).env_config_class(scenario=ScenarioConfig())


def _random_actions(space: Any, rng: np.random.Generator, count: int, n_agents: int) -> np.ndarray:
    if hasattr(space, "n"):
        return rng.integers(0, space.n, (count, n_agents))
    return rng.uniform(-1, 1, (count, n_agents, *space.shape))


class _SumoClock:
    """Adds up the wall time of one simulation's libsumo calls (``step`` and ``move``, i.e. simulationStep and
    moveToXY).

    It wraps the two methods on the instance only, so that the bench can split an environment's
    step into SUMO's part and everything the project adds (a timer costs well under 1 us a call).
    """

    def __init__(self, sumo: Any) -> None:
        self.seconds = 0.0
        for name in ("step", "move"):
            setattr(sumo, name, self._timed(getattr(sumo, name)))

    def _timed(self, inner: Callable[..., None]) -> Callable[..., None]:
        def timed(*args: Any) -> None:
            t0 = time.perf_counter()
            inner(*args)
            self.seconds += time.perf_counter() - t0

        return timed


@dataclass(frozen=True)
class EnvRate:
    """One timed run of a training environment with random actions, in this process."""

    sim_steps_per_s: float
    agent_steps_per_s: float
    sumo_s_per_step: float
    """Wall time of the libsumo calls (simulationStep, moveToXY) per simulation step."""


def _env_rate(
    kind: str, env_cfg: Any, steps: int, warmup: int, seed: int = 0, actions: np.ndarray | None = None
) -> EnvRate:
    """Rates and SUMO's share of a training environment in this process, with random actions or the recorded
    ``actions`` (replayed from the same reset, so the env takes the recorded drive)."""
    env = PolicyEnvFactory(kind, env_cfg)(seed)
    try:
        env.reset()
        if actions is None:
            actions = _random_actions(env.action_space, np.random.default_rng(seed), warmup + steps, env.n_agents)
        for k in range(warmup):
            env.step(actions[k])
        clock = _SumoClock(env.sim.sumo)
        t0 = time.perf_counter()
        for k in range(warmup, warmup + steps):
            env.step(actions[k])
        rate = steps / (time.perf_counter() - t0)
        return EnvRate(rate, rate * env.n_agents, clock.seconds / steps)
    finally:
        env.close()


def _shipped_expert_actions(env_cfg: Any, steps: int, seed: int = 0) -> np.ndarray | None:
    """The shipped lane-0 expert's actions in the expert env, step by step from ``reset`` (recorded untimed); None
    without its checkpoint."""
    path = expert_checkpoint(0)
    if not path.is_file():
        return None
    env = PolicyEnvFactory(EXPERT_KIND, env_cfg)(seed)
    try:
        policy = load_policy(path, EXPERT_KIND, env.observation_space.shape[0], lane=0)
        obs = env.reset()
        actions = []
        for _ in range(steps):
            actions.append(deterministic_actions(policy, obs))
            obs = env.step(actions[-1]).observations
        return np.stack(actions)
    finally:
        env.close()


def _vec_env_rate(kind: str, env_cfg: Any, n_workers: int, steps: int, warmup: int) -> tuple[float, int]:
    """(agent transitions/s, peak RSS in KiB of a worker) of the SB3 VecEnv with random actions."""
    venv = CoSimVecEnv(PolicyEnvFactory(kind, env_cfg), n_workers=n_workers, seed=0)
    try:
        venv.reset()
        actions = _random_actions(venv.action_space, np.random.default_rng(0), warmup + steps, venv.num_envs)
        for k in range(warmup):
            venv.step(actions[k])
        t0 = time.perf_counter()
        for k in range(warmup, warmup + steps):
            venv.step(actions[k])
        rate = steps * venv.num_envs / (time.perf_counter() - t0)
    finally:
        venv.close()
    return rate, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss


DECIDING_CONTROLLERS = ("expert", "cdgmp", "monolithic")
"""Learned controllers whose decision time per step is measured, when their shipped checkpoints exist."""


def _spin(seconds: float) -> None:
    """A CPU-bound process that competes for a core (module level, so that it pickles)."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


@contextmanager
def _competing_load(seconds: float = 120.0) -> Iterator[None]:
    """One other CPU-bound process running while the block runs, as when an evaluation shares the machine."""
    proc = mp.get_context("forkserver").Process(target=_spin, args=(seconds,), daemon=True)
    proc.start()
    try:
        time.sleep(0.2)  # let it get going
        yield
    finally:
        proc.terminate()
        proc.join(timeout=10)


def _decide_ms(repeats: int = 200) -> dict[str, float | None]:
    """Wall time (ms) of one decision for all CAVs (``Controller.act``), per learned controller; None without its
    checkpoint."""
    cfg = ScenarioConfig()
    out: dict[str, float | None] = {}
    with CoSimulation(cfg) as sim:
        snap = sim.reset(0)
        for name in DECIDING_CONTROLLERS:
            try:
                controller = make_controller(
                    name, sim.track, cfg, ControllerOptions(lane=0) if name == "expert" else None
                )
            except ComocavsError:  # checkpoint not shipped (yet)
                out[name] = None
                continue
            controller.reset(snap)
            for _ in range(10):
                controller.act(snap)
            t0 = time.perf_counter()
            for _ in range(repeats):
                controller.act(snap)
            out[name] = 1e3 * (time.perf_counter() - t0) / repeats
    return out


EVALUATED_CONTROLLERS = ("rule", "expert", "cdgmp", "monolithic", "sumo-lc2013")
"""Controllers whose whole evaluation (decisions, SUMO, metrics) the bench times against the bare loop."""
BUSY_TRAFFIC = {"n_cavs": 16, "n_slow": 8}
"""The busiest traffic of the bench's evaluations (the most CAVs and slow vehicles of the scaling runs)."""


def _hosted_env_rates(kind: str, steps: int, warmup: int, rounds: int) -> dict[str, float]:
    """The PettingZoo env's steps/s with random actions when its simulation runs in this process and when it runs
    in a worker process (as a second live env of a process does, ``envs/hosting.py``): medians of paired rounds, each
    timed after ``warmup`` of its ``steps``."""
    rates: dict[str, list[float]] = {"in_process": [], "worker": []}
    for _ in range(rounds):
        for where, in_process in (("in_process", True), ("worker", False)):
            env = parallel_env(kind, in_process=in_process)
            try:
                env.reset(seed=0)
                agents = env.possible_agents
                drawn = _random_actions(env.action_space(agents[0]), np.random.default_rng(0), steps, len(agents))
                actions = [dict(zip(agents, row, strict=True)) for row in drawn]
                t0 = 0.0
                for k, action in enumerate(actions):
                    if k == warmup:
                        t0 = time.perf_counter()
                    if not env.agents:
                        env.reset()
                    env.step(action)
                rates[where].append((steps - warmup) / (time.perf_counter() - t0))
            finally:
                env.close()
    out = {where: float(np.median(r)) for where, r in rates.items()}
    return out | {"ratio": out["worker"] / out["in_process"]}


def _evaluation_rates(cfg: ScenarioConfig, steps: int, names: tuple[str, ...]) -> dict[str, float | None]:
    """Simulation steps/s of one seed's evaluation per controller (``evaluate``'s episode: decisions, SUMO, metrics;
    its start-up and reset aside), in this process; None where a controller's checkpoint is not shipped."""
    out: dict[str, float | None] = {}
    for name in names:
        options = ControllerOptions(lane=0) if name == "expert" else None
        try:
            result = evaluate(name, cfg, [0], steps, options, progress=False)
        except ComocavsError:  # checkpoint not shipped (yet)
            out[name] = None
            continue
        out[name] = float(result.per_seed[0].steps_per_s)
    return out


def _evaluate_startup(steps: int) -> dict[str, float]:
    """``comocavs evaluate --controller cdgmp --seeds 0 --steps STEPS`` as a user runs it (a new process, its three
    training seeds' runs): its wall time, and that time less its runs' episodes and resets (the start-up: imports,
    loading the policies, starting SUMO, computing the intervals, writing)."""
    with tempfile.TemporaryDirectory(prefix="comocavs-bench-") as tmp:
        out = Path(tmp) / "cdgmp.json"
        command = [sys.executable, "-m", "comocavs_sumo.cli", "evaluate", "--controller", "cdgmp", "--seeds", "0"]
        t0 = time.perf_counter()
        subprocess.run(
            [*command, "--steps", str(steps), "--no-progress", "--json", str(out)],
            check=True,
            capture_output=True,
        )
        wall = time.perf_counter() - t0
        runs = json.loads(out.read_text())["per_seed"]
    simulated = sum(r["wall_s"] + r["reset_ms"] / 1e3 for r in runs)
    return {"steps": steps, "runs": len(runs), "wall_s": wall, "beyond_simulation_s": wall - simulated}


def _training_figures(kind: str, preset: str, plan: BenchPlan, say: Callable[[str], None]) -> dict[str, Any]:
    """PPO training throughput with the shipped preset, beside the throughput of its environment alone (the same
    config, random actions) in this process and through the VecEnv; their ratio says what training adds."""
    cfg = load_config(kind, TRAINING_CONFIG_DIR / f"{kind}.yaml", preset=preset)
    workers = cfg.ppo.n_workers
    say(f"{kind} training ({preset}), and its environment alone")
    in_process = [_env_rate(kind, cfg.env, plan.steps, plan.warmup) for _ in range(plan.repeats)]
    env_rates = {
        "in_process": float(np.median([r.agent_steps_per_s for r in in_process])),
        f"vec_{workers}_workers": _vec_env_rate(kind, cfg.env, workers, plan.vec_steps, plan.warmup)[0],
    }
    rate = training_rate(training_job(kind, cfg), cfg, plan.train_iterations)
    return {
        f"train_{kind}_transitions_per_s": rate.transitions_per_s,
        f"train_{kind}_rollout_share": rate.rollout_share,
        f"train_{kind}_env_transitions_per_s": env_rates,
        f"ratio_train_{kind}": rate.transitions_per_s / max(env_rates.values()),
    }


def _growth(n_vehicles: np.ndarray, cost: np.ndarray) -> dict[str, Any]:
    """Log-log slope of per-step cost against the number of vehicles (1 = linear)."""
    slope = float(np.polyfit(np.log(n_vehicles), np.log(cost), 1)[0])
    return {"loglog_slope": slope, "verdict": "linear or better" if slope <= 1.1 else "worse than linear"}


def run_bench(quick: bool = False, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Measure everything (see the module docstring); returns the JSON-ready result."""
    plan = BenchPlan.quick() if quick else BenchPlan.full()
    say = progress or (lambda _msg: None)
    out: dict[str, Any] = {
        "quick": quick,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "plan": plan.__dict__,
    }
    cfg = ScenarioConfig()
    with CoSimulation(cfg, net_dir=SUMO_NET_DIR, map_path=MAP_PATH) as sim:
        say("bare SUMO loop and co-simulation core, interleaved")
        # Alternating the two keeps slow drifts of the machine's speed out of their ratio.
        drive = RecordedDrive.record(sim, plan.warmup + plan.steps)
        pairs = [
            (_bare_rate(sim, drive, plan.warmup), _core_rate(sim, drive, plan.warmup)) for _ in range(plan.repeats)
        ]
        # A busy machine only ever slows a run down, so the fastest repeat is the least disturbed
        # (as timeit reports it); the per-pair ratios show how much the machine wobbled.
        out["bare_steps_per_s"] = float(max(b for b, _ in pairs))
        out["core_steps_per_s"] = float(max(c for _, c in pairs))
        # Each pair ran back to back, so its ratio saw the same machine; the median pair is the headline.
        ratios = [c / b for b, c in pairs]
        out["ratio_core"] = float(np.median(ratios))
        out["ratio_core_range"] = [float(min(ratios)), float(max(ratios))]
        out["repeats_steps_per_s"] = {"bare": [float(b) for b, _ in pairs], "core": [float(c) for _, c in pairs]}
        resets = []
        for k in range(max(plan.repeats * 4, 10)):
            sim.reset(k)
            resets.append(sim.last_reset_s)
        out["reset_ms"] = 1e3 * float(np.median(resets))
    say("bare SUMO loop with SUMO's default moveToXY search radius")
    default_radius = dataclasses.replace(
        cfg, sumo=dataclasses.replace(cfg.sumo, move_match_radius=SUMO_DEFAULT_MATCH_RADIUS)
    )
    with CoSimulation(default_radius) as sim:
        out["bare_steps_per_s_sumo_default_radius"] = _median_rate(
            lambda: _bare_rate(sim, drive, plan.warmup), plan.repeats
        )
    say("bare SUMO loop over TraCI (a SUMO process, as --sumo traci and sumo-gui run it)")
    with CoSimulation(cfg, backend=SumoBackend("traci")) as sim:
        out["bare_steps_per_s_traci"] = _median_rate(lambda: _bare_rate(sim, drive, plan.warmup), plan.repeats)
    out["ratio_traci"] = out["bare_steps_per_s_traci"] / out["bare_steps_per_s"]
    rss = {}
    for kind in ("expert", "gate"):
        say(f"{kind} environment")
        rates = [_env_rate(kind, _env_config(kind), plan.steps, plan.warmup) for _ in range(plan.repeats)]
        rate = float(np.median([r.sim_steps_per_s for r in rates]))
        sumo_ms = 1e3 * float(np.median([r.sumo_s_per_step for r in rates]))
        out[f"{kind}_env_sim_steps_per_s"] = rate
        out[f"{kind}_env_agent_steps_per_s"] = {"in_process": float(np.median([r.agent_steps_per_s for r in rates]))}
        out[f"{kind}_env_ms_per_step"] = {"total": 1e3 / rate, "sumo": sumo_ms, "project": 1e3 / rate - sumo_ms}
        for workers in (1, 2):
            say(f"{kind} VecEnv, {workers} worker(s)")
            rate, peak = _vec_env_rate(kind, _env_config(kind), workers, plan.vec_steps, plan.warmup)
            out[f"{kind}_env_agent_steps_per_s"][f"vec_{workers}_workers"] = rate
            rss[f"{kind}_vec_{workers}_workers"] = peak
    out["ratio_expert_env"] = out["expert_env_sim_steps_per_s"] / out["bare_steps_per_s"]
    out["ratio_gate_env"] = out["gate_env_sim_steps_per_s"] / out["bare_steps_per_s"]
    say("expert environment driven by the shipped expert")
    expert_cfg = _env_config(EXPERT_KIND)
    expert_actions = _shipped_expert_actions(expert_cfg, plan.warmup + plan.steps)
    if expert_actions is None:
        out["expert_env_trained_sim_steps_per_s"] = out["ratio_expert_env_trained"] = None
    else:
        trained = [
            _env_rate(EXPERT_KIND, expert_cfg, plan.steps, plan.warmup, actions=expert_actions)
            for _ in range(plan.repeats)
        ]
        out["expert_env_trained_sim_steps_per_s"] = float(np.median([r.sim_steps_per_s for r in trained]))
        out["ratio_expert_env_trained"] = out["expert_env_trained_sim_steps_per_s"] / out["bare_steps_per_s"]
    for kind, preset in TRAINING_PRESETS.items():
        out |= _training_figures(kind, preset, plan, say)
    say("the PettingZoo envs, their simulation in this process and in a worker")
    out["hosted_env_steps_per_s"] = {
        kind: _hosted_env_rates(kind, plan.warmup + plan.vec_steps, plan.warmup, max(plan.repeats // 2, 1))
        for kind in ("expert", "gate")
    }
    for kind in ("expert", "gate"):
        # What the ratio would be if the project added nothing to SUMO's own calls in that environment.
        out[f"ratio_{kind}_env_sumo_only"] = 1e3 / out["bare_steps_per_s"] / out[f"{kind}_env_ms_per_step"]["sumo"]
    say("scaling")
    scaling = []
    for n_slow in SCALING_SLOW:
        for n_cavs in SCALING_CAVS:
            scfg = ScenarioConfig(n_cavs=n_cavs, n_slow=n_slow)
            with CoSimulation(scfg) as sim:
                drive = RecordedDrive.record(sim, plan.warmup + plan.scaling_steps)
                bare = _median_rate(lambda s=sim, d=drive: _bare_rate(s, d, plan.warmup), max(plan.repeats - 2, 1))
                core = _median_rate(lambda s=sim, d=drive: _core_rate(s, d, plan.warmup), max(plan.repeats - 2, 1))
            scaling.append(
                {
                    "n_cavs": n_cavs,
                    "n_slow": n_slow,
                    "bare_steps_per_s": bare,
                    "core_steps_per_s": core,
                    "core_ms_per_step": 1e3 / core,
                    "bare_ms_per_step": 1e3 / bare,
                }
            )
    vehicles = np.array([r["n_cavs"] + r["n_slow"] for r in scaling], dtype=float)
    cost = np.array([r["core_ms_per_step"] for r in scaling])
    out["scaling"] = {"runs": scaling, "growth": _growth(vehicles, cost)}
    say("evaluations, one per controller, default traffic and the busiest")
    busy_bare = next(
        r for r in scaling if r["n_cavs"] == BUSY_TRAFFIC["n_cavs"] and r["n_slow"] == BUSY_TRAFFIC["n_slow"]
    )
    evaluations = {}
    for traffic, tcfg, bare in (
        ("default", cfg, out["bare_steps_per_s"]),
        ("busy", ScenarioConfig(**BUSY_TRAFFIC), busy_bare["bare_steps_per_s"]),
    ):
        rates = _evaluation_rates(tcfg, plan.steps, EVALUATED_CONTROLLERS)
        evaluations[traffic] = {
            "n_cavs": tcfg.n_cavs,
            "n_slow": tcfg.n_slow,
            "bare_steps_per_s": bare,
            "steps_per_s": rates,
            "ratio_to_bare": {name: None if rate is None else rate / bare for name, rate in rates.items()},
        }
    out["evaluation"] = evaluations
    say("a cdgmp step, part by part, default traffic and the busiest")
    out["cdgmp_step_ms"] = {
        traffic: {"n_cavs": tcfg.n_cavs, "n_slow": tcfg.n_slow, "ms": cdgmp_step_ms(tcfg, plan.steps)}
        for traffic, tcfg in (("default", cfg), ("busy", ScenarioConfig(**BUSY_TRAFFIC)))
    }
    say("evaluate's start-up")
    out["evaluate_startup"] = _evaluate_startup(STARTUP_STEPS)
    say("decision latency")
    out["decide_ms"] = _decide_ms()
    say("decision latency beside one CPU-bound process")
    with _competing_load():
        out["decide_ms_under_load"] = _decide_ms()
    out["peak_rss_kib"] = {
        "this_process": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        "worker": max(rss.values()),
    }
    return out


def _split(ms: dict[str, float], sumo_only: float) -> str:
    split = f"{ms['total']:.3f} = SUMO {ms['sumo']:.3f} + project {ms['project']:.3f}"
    return f"{split}   (SUMO alone would give ratio {sumo_only:.2f})"


def _decide(ms: float | None, loaded: float | None) -> str:
    if ms is None:
        return "-"
    return f"{ms:.2f} ms/step   (beside one CPU-bound process: {loaded:.2f} ms/step)"


def _trained_env(result: dict[str, Any]) -> str:
    if result["expert_env_trained_sim_steps_per_s"] is None:
        return "- (no shipped expert)"
    return (
        f"{result['expert_env_trained_sim_steps_per_s']:.0f} sim steps/s   "
        f"(ratio_expert_env_trained {result['ratio_expert_env_trained']:.2f})"
    )


def _training(result: dict[str, Any], kind: str) -> str:
    env = result[f"train_{kind}_env_transitions_per_s"]
    alone = " / ".join(f"{v:.0f} {k.replace('_', ' ')}" for k, v in env.items())
    return (
        f"{result[f'train_{kind}_transitions_per_s']:.0f} transitions/s incl. updates, "
        f"{100 * result[f'train_{kind}_rollout_share']:.0f} % in rollouts   (ratio_train_{kind} "
        f"{result[f'ratio_train_{kind}']:.2f}; env alone {alone})"
    )


def bench_table(result: dict[str, Any]) -> str:
    """The benchmark as readable text."""
    rows = [
        (
            "bare SUMO loop",
            f"{result['bare_steps_per_s']:.0f} steps/s   "
            f"(with SUMO's default moveToXY radius {result['bare_steps_per_s_sumo_default_radius']:.0f} steps/s)",
        ),
        (
            "bare SUMO loop over TraCI",
            f"{result['bare_steps_per_s_traci']:.0f} steps/s   (ratio_traci {result['ratio_traci']:.2f} of libsumo's)",
        ),
        (
            "co-simulation core",
            f"{result['core_steps_per_s']:.0f} steps/s   (ratio_core {result['ratio_core']:.2f}; "
            f"pairs of repeats {result['ratio_core_range'][0]:.2f}-{result['ratio_core_range'][1]:.2f})",
        ),
        (
            "expert env, in process",
            f"{result['expert_env_sim_steps_per_s']:.0f} sim steps/s = "
            f"{result['expert_env_agent_steps_per_s']['in_process']:.0f} transitions/s   (ratio_expert_env "
            f"{result['ratio_expert_env']:.2f})",
        ),
        (
            "expert VecEnv, 1 / 2 workers",
            f"{result['expert_env_agent_steps_per_s']['vec_1_workers']:.0f} / "
            f"{result['expert_env_agent_steps_per_s']['vec_2_workers']:.0f} transitions/s",
        ),
        ("expert env ms/step", _split(result["expert_env_ms_per_step"], result["ratio_expert_env_sumo_only"])),
        ("expert env, shipped expert's actions", _trained_env(result)),
        (
            "gate env, in process",
            f"{result['gate_env_sim_steps_per_s']:.0f} sim steps/s = "
            f"{result['gate_env_agent_steps_per_s']['in_process']:.0f} transitions/s   (ratio_gate_env "
            f"{result['ratio_gate_env']:.2f})",
        ),
        (
            "gate VecEnv, 1 / 2 workers",
            f"{result['gate_env_agent_steps_per_s']['vec_1_workers']:.0f} / "
            f"{result['gate_env_agent_steps_per_s']['vec_2_workers']:.0f} transitions/s",
        ),
        ("gate env ms/step", _split(result["gate_env_ms_per_step"], result["ratio_gate_env_sumo_only"])),
        *(
            (
                f"{kind} PettingZoo env, hosted",
                f"{h['in_process']:.0f} steps/s in the process, {h['worker']:.0f} in a worker (ratio {h['ratio']:.2f})",
            )
            for kind, h in result["hosted_env_steps_per_s"].items()
        ),
        *((f"{kind} training ({preset})", _training(result, kind)) for kind, preset in TRAINING_PRESETS.items()),
        ("reset", f"{result['reset_ms']:.1f} ms"),
        *(
            (f"{name} decision, all CAVs", _decide(ms, result["decide_ms_under_load"][name]))
            for name, ms in result["decide_ms"].items()
        ),
        (
            "peak RSS",
            f"this process {result['peak_rss_kib']['this_process'] / 1024:.0f} MiB, a worker "
            f"{result['peak_rss_kib']['worker'] / 1024:.0f} MiB",
        ),
        (
            "cost growth",
            f"log-log slope {result['scaling']['growth']['loglog_slope']:.2f} "
            f"({result['scaling']['growth']['verdict']})",
        ),
    ]
    startup = result["evaluate_startup"]
    rows.append(
        (
            "evaluate's start-up",
            f"{startup['beyond_simulation_s']:.1f} s beyond its simulation, {startup['wall_s']:.1f} s in all "
            f"(cdgmp, {startup['runs']} runs x {startup['steps']} steps)",
        )
    )
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    lines.append("")
    lines.append("evaluations (steps/s, ratio to the bare SUMO loop of the same traffic)")
    for traffic, e in result["evaluation"].items():
        cells = "   ".join(
            f"{name} -" if rate is None else f"{name} {rate:.0f} ({e['ratio_to_bare'][name]:.2f}x)"
            for name, rate in e["steps_per_s"].items()
        )
        lines.append(f"  {traffic} ({e['n_cavs']} CAVs, {e['n_slow']} slow; bare {e['bare_steps_per_s']:.0f}): {cells}")
    lines.append("")
    lines.append("a cdgmp step, part by part (ms per step)")
    parts = result["cdgmp_step_ms"]
    for key, label in CDGMP_STEP_PARTS.items():
        cells = "   ".join(f"{traffic} {p['ms'][key]:.3f}" for traffic, p in parts.items())
        lines.append(f"  {label}: {cells}")
    lines.append("")
    lines.append("scaling (core ms/step; bare ms/step in brackets)")
    runs = result["scaling"]["runs"]
    lines.append("n_slow \\ n_cavs " + "".join(f"{n:>16}" for n in SCALING_CAVS))
    for n_slow in SCALING_SLOW:
        cells = [r for r in runs if r["n_slow"] == n_slow]
        lines.append(
            f"{n_slow:>15} " + "".join(f"{r['core_ms_per_step']:>8.2f} ({r['bare_ms_per_step']:.2f})" for r in cells)
        )
    return "\n".join(lines)
