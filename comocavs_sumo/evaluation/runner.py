"""Headless evaluation: run a controller over seeds, count collisions as the paper does, summarise.

The paper's metric is the total number of collision onsets of all agents (CAV-CAV, CAV-slow and
road departures) over 2,000 steps, over six seeds, reported as average, standard deviation and
best. A CAV that collides or leaves the road is re-spawned at a free place and the run goes on.
The standard deviation over seeds is the population one (numpy ``ddof=0``).
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError, SimulationError
from comocavs_sumo.base.io import OutputError, atomic_path, cannot_write, parts_folder, write_bytes_atomic
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR, portable_path
from comocavs_sumo.base.workers import single_threaded_worker, stop_workers, worker_pool
from comocavs_sumo.control.base import Commands, Controller, ControllerOptions
from comocavs_sumo.evaluation.fcd import fcd_paths
from comocavs_sumo.evaluation.metrics import FOLLOWING_TIME_S, EpisodeMetrics, SeedResult
from comocavs_sumo.evaluation.registry import make_controller
from comocavs_sumo.evaluation.results import EvaluationResult
from comocavs_sumo.evaluation.trace import TraceWriter, merge_traces
from comocavs_sumo.geometry.track import RingTrack, load_track
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.cosim import CoSimulation
from comocavs_sumo.sim.placement import check_capacity
from comocavs_sumo.sim.snapshot import Snapshot
from comocavs_sumo.sim.sumo_sim import LIBSUMO, SumoBackend

RUNS_PER_SEED = 2
"""How often an evaluation runs a seed whose process dies (SUMO crashed, the process was killed, its Ray node was
lost): once, and once more from the start; a seed that dies again is named in the result (``failed_seeds``)."""
StepObserver = Callable[[int, Snapshot, Commands, CollisionEvents], None]
"""Called after every step with (seed, snapshot before re-spawns, the step's commands, its collision onsets)."""


def run_episode(
    controller: Controller,
    sim: CoSimulation,
    seed: int,
    steps: int,
    observer: StepObserver | None = None,
    on_progress: Callable[[], None] | None = None,
    fcd: Path | None = None,
    screenshots: Mapping[int, Path] | None = None,
) -> SeedResult:
    """Run ``steps`` steps of the scenario of ``seed``; colliding CAVs are re-spawned. With ``fcd`` SUMO writes its
    floating-car data there. In sumo-gui each CAV shows its target lane, and ``screenshots`` (step -> PNG path)
    saves the view after those steps."""
    snap = sim.reset(seed, fcd)
    gui = sim.sumo.backend.gui
    screenshots = dict(screenshots or {})
    if screenshots and not gui:
        raise ComocavsError("screenshots are taken by sumo-gui: they need a GUI run (SumoBackend.sumo_gui())")
    controller.reset(snap)
    metrics = EpisodeMetrics(
        seed,
        steps,
        snap,
        sim.track.lane_lengths,
        sim.track.lane_centre_offset,
        sim.cfg.dt,
        sim.track.length,
        following_distance=FOLLOWING_TIME_S * sim.cfg.cav.v_max,
        vehicle=sim.cfg.cav,
    )
    decide_s = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        t_decide = time.perf_counter()
        commands = controller.act(snap)
        decide_s += time.perf_counter() - t_decide
        if gui:
            sim.sumo.show_target_lanes(sim.cav_ids, commands.target_lane)
            if snap.step + 1 in screenshots:
                sim.sumo.screenshot(screenshots[snap.step + 1])  # sumo-gui saves it at the end of the step
        if sim.sumo_driven:
            result = sim.step(None, None)
        else:
            result = sim.step(commands.speed, commands.steering)
        snap, events = result.snapshot, result.events
        metrics.update(snap.step, snap, events, commands.target_lane, commands.shield)
        if observer is not None:
            observer(seed, snap, commands, events)
        respawned = events.involved_cavs()
        if len(respawned):
            snap = sim.respawn(respawned)
            controller.on_respawn(respawned, snap)
            metrics.on_respawn(respawned, snap)
        if on_progress is not None:
            on_progress()
    seed_result = metrics.finish(time.perf_counter() - t0, decide_s, sim.last_reset_s)
    seed_result.sumo_unregistrable = sim.unregistrable_steps / max(steps * sim.cfg.n_cavs, 1)
    return seed_result


def evaluate(
    controller_name: str,
    cfg: ScenarioConfig,
    seeds: Sequence[int],
    steps: int,
    options: ControllerOptions | None = None,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    trace_path: Path | None = None,
    observer: StepObserver | None = None,
    progress: bool = True,
    track: RingTrack | None = None,
    workers: int = 1,
    backend: SumoBackend = LIBSUMO,
    fcd_path: Path | None = None,
    screenshots: Mapping[int, Path] | None = None,
) -> EvaluationResult:
    """Run ``controller_name`` on every seed for ``steps`` steps; optionally write a trace CSV and SUMO's
    floating-car data (:func:`fcd_paths`), each atomically, and (one seed in sumo-gui) ``screenshots``.

    With ``workers`` > 1 the seeds run in that many processes (one SUMO each); the numbers and
    the trace are identical to a one-process run, as they are on every ``backend``.
    """
    if workers < 1:
        raise ComocavsError(f"workers = {workers} is out of range; allowed: an integer >= 1")
    if backend.gui and workers > 1:
        raise ComocavsError(f"a sumo-gui run shows one simulation in one window: workers = {workers}; allowed: 1")
    if screenshots and len(seeds) != 1:
        raise ComocavsError(f"screenshots are of one run: {len(seeds)} seeds given; allowed: one")
    fcd = fcd_paths(fcd_path, seeds)
    result, controller, sim = _prepared(controller_name, cfg, seeds, steps, options, net_dir, map_path, track, backend)
    if workers > 1 and len(result.seeds) > 1:
        sim.close()
        if observer is not None:
            raise ComocavsError("a step observer (e.g. rendering) needs workers = 1")
        result.per_seed, result.rerun_seeds, result.failed_seeds = _evaluate_in_processes(
            controller_name, cfg, result.seeds, steps, options, net_dir, map_path, trace_path, progress, workers,
            backend, fcd,
        )  # fmt: skip
        return result
    with ExitStack() as outputs:
        # SUMO writes each seed's FCD to a temp file beside its final name, complete once the next seed's start
        # or the close ends that run; the names are switched after the close.
        fcd_tmp = {seed: outputs.enter_context(atomic_path(path, keep_name=True)) for seed, path in fcd.items()}
        try:
            with tqdm(
                total=len(seeds) * steps,
                desc=f"evaluate {controller_name}",
                unit="step",
                disable=not progress,
                leave=False,
            ) as bar:
                with TraceWriter(trace_path) if trace_path is not None else _NoTrace() as trace:

                    def observe(seed: int, snap: Snapshot, commands: Commands, events: CollisionEvents) -> None:
                        trace.write_step(seed, snap, commands.target_lane)
                        if observer is not None:
                            observer(seed, snap, commands, events)

                    for seed in result.seeds:
                        bar.set_postfix(seed=seed)
                        result.per_seed.append(
                            run_episode(
                                controller, sim, seed, steps, observe, bar.update, fcd_tmp.get(seed), screenshots
                            )
                        )
        finally:
            sim.close()
            controller.close()
    return result


def _prepared(
    controller_name: str,
    cfg: ScenarioConfig,
    seeds: Sequence[int],
    steps: int,
    options: ControllerOptions | None,
    net_dir: Path,
    map_path: Path,
    track: RingTrack | None,
    backend: SumoBackend = LIBSUMO,
) -> tuple[EvaluationResult, Controller, CoSimulation]:
    """What every evaluation checks before its first step (the ring's capacity, the controller and its checkpoint
    contract, the simulation's settings): the empty result, the controller and the simulation (not started)."""
    track = track if track is not None else load_track(Path(map_path))
    check_capacity(track, cfg)
    controller = make_controller(controller_name, track, cfg, options)
    cfg = controller.simulation_config(cfg)
    sim = CoSimulation(
        cfg,
        net_dir=net_dir,
        map_path=map_path,
        track=track,
        cav_lane_change_model=controller.sumo_lane_change_model,
        backend=backend,
    )
    controller.use_net(sim.sumo.files)
    result = EvaluationResult(
        controller_name, controller.backbone, steps, [int(s) for s in seeds], cfg, sim.sumo.lateral_resolution
    )
    result.contract_mismatches = list(controller.contract_mismatches)
    result.controller_overrides = list(controller.overrides)
    result.stack = controller.stack
    return result, controller, sim


def _evaluate_one_seed(
    controller_name: str,
    cfg: ScenarioConfig,
    seed: int,
    steps: int,
    options: ControllerOptions | None,
    net_dir: Path,
    map_path: Path,
    trace_path: Path | None,
    backend: SumoBackend = LIBSUMO,
    fcd_path: Path | None = None,
) -> SeedResult:
    """One seed in a worker process (module level, so that it pickles)."""
    return evaluate(
        controller_name,
        cfg,
        [seed],
        steps,
        options,
        net_dir=net_dir,
        map_path=map_path,
        trace_path=trace_path,
        progress=False,
        backend=backend,
        fcd_path=fcd_path,
    ).per_seed[0]


def _evaluate_in_processes(
    controller_name: str,
    cfg: ScenarioConfig,
    seeds: list[int],
    steps: int,
    options: ControllerOptions | None,
    net_dir: Path,
    map_path: Path,
    trace_path: Path | None,
    progress: bool,
    workers: int,
    backend: SumoBackend,
    fcd: dict[int, Path],
) -> tuple[list[SeedResult], list[int], list[int]]:
    """The results of the seeds that finished, the seeds run again because the process pool running them broke (one
    of its processes died: SUMO crashed, or it was killed), and the seeds that died every time. A seed run again runs
    from the start in a process of its own (``workers`` at a time), so that a seed that dies again is known; the trace
    has the finished seeds. A SimulationError if no seed finished."""
    with parts_folder(trace_path) as tmp:
        parts = {seed: None if trace_path is None else Path(tmp) / f"seed{seed}.csv" for seed in seeds}

        def submit(pool: ProcessPoolExecutor, seed: int) -> Future:
            return pool.submit(
                _evaluate_one_seed,
                *(controller_name, cfg, seed, steps, options, net_dir, map_path, parts[seed], backend, fcd.get(seed)),
            )

        with tqdm(
            total=len(seeds) * steps,
            desc=f"evaluate {controller_name} ({workers} processes)",
            unit="step",
            disable=not progress,
            leave=False,
        ) as bar:
            done = _run_seeds(submit, [seeds], workers, trace_path, bar)
            rerun = [seed for seed in seeds if seed not in done]
            for _ in range(RUNS_PER_SEED - 1):
                again = [seed for seed in rerun if seed not in done]
                for first in range(0, len(again), workers):
                    done |= _run_seeds(submit, [[seed] for seed in again[first : first + workers]], 1, trace_path, bar)
        failed = [seed for seed in rerun if seed not in done]
        if not done:
            raise SimulationError(died_each_time(controller_name, failed))
        if trace_path is not None:
            merge_traces([parts[seed] for seed in seeds if seed in done], Path(trace_path))
    return [done[seed] for seed in seeds if seed in done], rerun, failed


def without_runs(results: Sequence[EvaluationResult]) -> str | None:
    """The line that names the seeds left without a run in ``results`` (their process died each time), if any."""
    lines = [died_each_time(r.controller, r.failed_seeds) for r in results if r.failed_seeds]
    return "; ".join(lines) + "; the other seeds' results are written (failed_seeds)" if lines else None


def died_each_time(controller_name: str, seeds: Sequence[int]) -> str:
    """The line that names the seeds of ``controller_name`` whose process died each time they ran."""
    return (
        f"the process running {controller_name} on seed {' '.join(map(str, seeds))} died each of the "
        f"{RUNS_PER_SEED} times it ran (SUMO crashed, the process was killed, or its Ray node was lost)"
    )


def _run_seeds(
    submit: Callable[[ProcessPoolExecutor, int], Future],
    groups: list[list[int]],
    workers: int,
    trace_path: Path | None,
    bar: tqdm,
) -> dict[int, SeedResult]:
    """The results of the seeds that finished, each group of seeds in a pool of its own (of up to ``workers``
    processes; ``submit(pool, seed)`` starts a seed there); the seeds of a pool that broke (one of its processes died)
    are left out. Any other error, or a stop signal, stops every pool's work."""
    done: dict[int, SeedResult] = {}
    with ExitStack() as stack:
        pools = [stack.enter_context(worker_pool(min(workers, len(group)))) for group in groups]
        futures = {submit(pool, seed): seed for pool, group in zip(pools, groups, strict=True) for seed in group}
        try:
            for future in as_completed(futures):
                try:
                    result = done[futures[future]] = future.result()
                except BrokenProcessPool:
                    continue  # its pool broke: each of that pool's unfinished seeds ends here
                bar.update(result.steps)
        except OutputError as exc:  # a worker's part of the trace
            for pool in pools:
                stop_workers(pool)
            raise cannot_write(Path(trace_path or "."), exc) from None
        except BaseException:  # an error in one seed, or a stop signal: the other seeds stop too
            for pool in pools:
                stop_workers(pool)
            raise
    return done


def _ray_seed(
    controller_name: str,
    cfg: ScenarioConfig,
    seed: int,
    steps: int,
    options: ControllerOptions | None,
    net_dir: Path,
    map_path: Path,
    with_trace: bool,
    fcd_name: str = "",
) -> tuple[SeedResult, bytes | None, bytes | None]:
    """One seed as a Ray task: its result and, with ``with_trace`` and an ``fcd_name``, its trace part and its FCD (the
    bytes travel back, since the task may run on another node; SUMO records the file's name in it)."""
    single_threaded_worker()
    with tempfile.TemporaryDirectory(prefix="comocavs-seed-") as tmp:
        part = Path(tmp) / f"seed{seed}.csv" if with_trace else None
        fcd = Path(tmp) / fcd_name if fcd_name else None
        result = _evaluate_one_seed(controller_name, cfg, seed, steps, options, net_dir, map_path, part, fcd_path=fcd)
        return result, *(p.read_bytes() if p is not None else None for p in (part, fcd))


@dataclass
class _Pending:
    result: EvaluationResult
    submit: Callable[[int], Any]
    """Starts the Ray task of one of its seeds; returns its object ref."""
    trace_path: Path | None
    fcd: dict[int, Path]
    outputs: dict[int, tuple[SeedResult, bytes | None, bytes | None]] = dataclasses.field(default_factory=dict)
    runs: dict[int, int] = dataclasses.field(default_factory=dict)
    """Seed -> how many times its task was started."""


def policy_label(options: ControllerOptions) -> str:
    """How a variant's policy is named in its runs: its gate file, and the training seed of its experts if several."""
    gate = "the shipped gate" if options.checkpoint is None else portable_path(options.checkpoint)
    return (
        gate if options.experts_seed is None else f"{gate} with experts {options.experts} seed {options.experts_seed}"
    )


class EvaluationBatch:
    """Evaluations started together and collected together (``compare``, ``tables``, ``suite``).

    Without a cluster each evaluation runs as :func:`evaluate` does, when it is added, on
    ``workers`` processes. With ``ray=True`` (inside :func:`comocavs_sumo.base.cluster.ray_session`)
    every seed of every evaluation is one Ray task (one CPU, one SUMO), all in flight at once;
    each evaluation's checks run here first, and the numbers and traces are identical to a local
    run, because a seed's run depends on nothing else. Each evaluation may run on its own SUMO
    ``backend`` (locally) and write SUMO's floating-car data (``fcd_path``, see :func:`fcd_paths`).
    """

    def __init__(self, workers: int = 1, ray: bool = False, progress: bool = True) -> None:
        if workers < 1:
            raise ComocavsError(f"workers = {workers} is out of range; allowed: an integer >= 1")
        self.workers = workers
        self.ray = ray
        self.progress = progress
        self._done: dict[str, EvaluationResult] = {}
        self._pending: dict[str, _Pending] = {}
        self._groups: dict[str, list[str]] = {}
        """Variant key -> its policies' evaluation keys (see :meth:`add_policies`)."""
        self._variant_of: dict[str, str] = {}
        """A policy's evaluation key -> its variant's key."""
        self._labels: dict[str, str] = {}
        """An evaluation's key -> the policy its runs name (see :meth:`add`)."""
        self._task: Any = None

    def add(
        self,
        key: str,
        controller_name: str,
        cfg: ScenarioConfig,
        seeds: Sequence[int],
        steps: int,
        options: ControllerOptions | None = None,
        net_dir: Path = SUMO_NET_DIR,
        map_path: Path = MAP_PATH,
        trace_path: Path | None = None,
        backend: SumoBackend = LIBSUMO,
        fcd_path: Path | None = None,
        policy: str | None = None,
    ) -> None:
        """One evaluation; ``policy`` names the policy in each of its runs (one policy of a variant of several, run
        alone or as part of :meth:`add_policies`)."""
        if key in self._done or key in self._pending:
            raise ComocavsError(f"evaluation {key!r} added twice")
        if policy is not None:
            self._labels[key] = policy
        if not self.ray:
            self._done[key] = evaluate(
                controller_name, cfg, seeds, steps, options, net_dir, map_path, trace_path,
                progress=self.progress, workers=self.workers, backend=backend, fcd_path=fcd_path,
            )  # fmt: skip
            return
        if backend.gui:
            raise ComocavsError("a sumo-gui run shows its one simulation here; it cannot run as Ray tasks")
        import ray

        if self._task is None:
            self._task = ray.remote(num_cpus=1, max_retries=0)(_ray_seed)  # reruns: _collect
        result, _, sim = _prepared(controller_name, cfg, seeds, steps, options, net_dir, map_path, None)
        sim.close()
        fcd = fcd_paths(fcd_path, result.seeds)
        with_trace = trace_path is not None

        def submit(seed: int) -> Any:
            return self._task.remote(
                controller_name, cfg, seed, steps, options, net_dir, map_path, with_trace, fcd.get(seed, Path()).name
            )

        self._pending[key] = _Pending(result, submit, None if trace_path is None else Path(trace_path), fcd)

    def add_policies(
        self,
        key: str,
        controller_name: str,
        cfg: ScenarioConfig,
        seeds: Sequence[int],
        steps: int,
        variants: Sequence[ControllerOptions],
        net_dir: Path = SUMO_NET_DIR,
        map_path: Path = MAP_PATH,
        trace_path: Path | None = None,
    ) -> None:
        """One variant of several policies (``variants``: the same options but for each one's ``checkpoint``, e.g. one
        per training seed) as one evaluation: its runs are every (policy, seed) pair, each marked with its policy."""
        if len(variants) == 1:
            self.add(key, controller_name, cfg, seeds, steps, variants[0], net_dir, map_path, trace_path)
            return
        if trace_path is not None:
            raise ComocavsError(f"a trace is of one policy's runs: {len(variants)} policies given; allowed: one")
        self._groups[key] = [f"{key}\0policy{i}" for i in range(len(variants))]
        for part, options in zip(self._groups[key], variants, strict=True):
            self.add(part, controller_name, cfg, seeds, steps, options, net_dir, map_path, policy=policy_label(options))
            self._variant_of[part] = key

    def results(self) -> dict[str, EvaluationResult]:
        """Every evaluation's result, by key, in the order they were added (waits for the Ray tasks)."""
        if self._pending:
            self._collect()
        labelled = {key: self._labelled(key, result) for key, result in self._done.items()}
        done: dict[str, EvaluationResult] = {}
        for key, result in labelled.items():
            variant = self._variant_of.get(key)
            if variant is None:
                done[key] = result
            elif variant not in done:  # its first policy: the variant takes its place, with every policy's runs
                parts = [labelled[part] for part in self._groups[variant]]
                done[variant] = dataclasses.replace(
                    result,
                    per_seed=[r for part in parts for r in part.per_seed],
                    controller_overrides=list(dict.fromkeys(o for part in parts for o in part.controller_overrides)),
                    contract_mismatches=list(dict.fromkeys(o for part in parts for o in part.contract_mismatches)),
                    rerun_seeds=list(dict.fromkeys(s for part in parts for s in part.rerun_seeds)),
                    failed_seeds=list(dict.fromkeys(s for part in parts for s in part.failed_seeds)),
                )
        return done

    def complete_results(self, what: str) -> dict[str, EvaluationResult]:
        """:meth:`results`, for ``what`` (a suite, the tables) that compares every evaluation on the same seeds: a
        SimulationError naming the seeds left without a run (their process died each time), if any."""
        done = self.results()
        lost = [died_each_time(key.replace("\0", ": "), r.failed_seeds) for key, r in done.items() if r.failed_seeds]
        if lost:
            raise SimulationError("; ".join(lost) + f"; {what} compares every run on the same seeds: run it again")
        return done

    def _labelled(self, key: str, result: EvaluationResult) -> EvaluationResult:
        """An evaluation's result, each run naming the policy :meth:`add` was given (if it was)."""
        if key not in self._labels:
            return result
        return dataclasses.replace(
            result, per_seed=[dataclasses.replace(r, policy=self._labels[key]) for r in result.per_seed]
        )

    def _collect(self) -> None:
        """Every pending seed's output, fetched as soon as its task ends. A task whose worker process or node died
        (or whose output was lost with its node) runs again from the start, up to ``RUNS_PER_SEED`` times in all,
        and its seed is named in ``rerun_seeds``; a seed lost every time is named in ``failed_seeds``."""
        import ray
        from ray.exceptions import NodeDiedError, ObjectLostError, OutOfMemoryError, WorkerCrashedError

        lost = (NodeDiedError, ObjectLostError, OutOfMemoryError, WorkerCrashedError)
        tasks: dict[Any, tuple[_Pending, int]] = {}

        def start(p: _Pending, seed: int) -> None:
            p.runs[seed] = p.runs.get(seed, 0) + 1
            tasks[p.submit(seed)] = (p, seed)

        for p in self._pending.values():
            for seed in p.result.seeds:
                start(p, seed)
        with tqdm(
            total=sum(p.result.steps * len(p.result.seeds) for p in self._pending.values()),
            desc=f"evaluate on Ray ({len(tasks)} seeds)",
            unit="step",
            disable=not self.progress,
        ) as bar:
            while tasks:
                (ready,), _ = ray.wait(list(tasks), num_returns=1)
                p, seed = tasks.pop(ready)
                try:
                    p.outputs[seed] = ray.get(ready)
                except lost:
                    if seed not in p.result.rerun_seeds:
                        p.result.rerun_seeds.append(seed)
                    if p.runs[seed] < RUNS_PER_SEED:
                        start(p, seed)
                    continue
                bar.update(p.result.steps)
        for p in self._pending.values():
            if not p.outputs:  # before anything is written
                raise SimulationError(died_each_time(p.result.controller, p.result.seeds))
        for key, p in self._pending.items():
            seeds = [seed for seed in p.result.seeds if seed in p.outputs]
            p.result.failed_seeds = [seed for seed in p.result.seeds if seed not in p.outputs]
            p.result.rerun_seeds.sort(key=p.result.seeds.index)
            p.result.per_seed = [p.outputs[seed][0] for seed in seeds]
            if p.trace_path is not None:
                with parts_folder(p.trace_path) as tmp:
                    parts = []
                    for seed in seeds:
                        parts.append(Path(tmp) / f"seed{seed}.csv")
                        parts[-1].write_bytes(p.outputs[seed][1])
                    merge_traces(parts, p.trace_path)
            for seed in seeds:
                if seed in p.fcd:
                    write_bytes_atomic(p.fcd[seed], p.outputs[seed][2])
            self._done[key] = p.result
        self._pending = {}


class _NoTrace:
    def __enter__(self) -> _NoTrace:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def write_step(self, seed: int, snap: Snapshot, target_lane: np.ndarray) -> None:
        pass


def compare(
    controller_names: Sequence[str],
    cfg: ScenarioConfig,
    seeds: Sequence[int],
    steps: int,
    options: dict[str, Sequence[ControllerOptions] | None] | None = None,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    progress: bool = True,
    workers: int = 1,
    ray: bool = False,
) -> list[EvaluationResult]:
    """Evaluate several controllers on the same seeds (the same traffic): one after the other, or all at once on
    Ray (see :class:`EvaluationBatch`). ``options`` gives a controller its options, one per policy of a variant of
    several (see :meth:`EvaluationBatch.add_policies`)."""
    options = options or {}
    batch = EvaluationBatch(workers, ray, progress)
    for name in controller_names:
        batch.add_policies(name, name, cfg, seeds, steps, options.get(name) or [ControllerOptions()], net_dir, map_path)
    return list(batch.results().values())
