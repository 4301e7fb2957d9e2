"""Headless evaluation: run a controller over seeds, count collisions as the paper does, summarise.

The paper's metric is the total number of collision onsets of all agents (CAV-CAV, CAV-slow and
road departures) over 2,000 steps, over six seeds, reported as average, standard deviation and
best. A CAV that collides or leaves the road is re-spawned at a free place and the run goes on.
The standard deviation over seeds is the population one (numpy ``ddof=0``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from comocavs_sumo import __version__
from comocavs_sumo.collisions import CollisionEvents
from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.controllers import Commands, Controller, ControllerOptions, make_controller
from comocavs_sumo.cosim import CoSimulation, Snapshot
from comocavs_sumo.errors import ComocavsError
from comocavs_sumo.lanes import LEFT_LANE, NO_LANE, RIGHT_LANE
from comocavs_sumo.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.placement import check_capacity
from comocavs_sumo.trace import TraceWriter
from comocavs_sumo.track import RingTrack, load_track

HESITATION_WINDOW = 3
"""A lane decision reverted within this many steps counts as a hesitation."""
REACHED_TOLERANCE = 0.02
"""A CAV has reached its target lane once its centre stays within this distance (m) of the lane's centre line."""
REACH_DEADLINE_S = 3.0
"""``reach_rate`` counts lane changes completed within this time (s)."""

StepObserver = Callable[[int, Snapshot, Commands, CollisionEvents], None]
"""Called after every step with (seed, snapshot before re-spawns, the step's commands, its collision onsets)."""


def same_lane_min_gap(snap: Snapshot, lane_lengths: np.ndarray) -> float:
    """Smallest bumper-to-bumper gap (m) from any CAV to the vehicle ahead of it in the same lane.

    Gaps run along the lane's centre line; a negative gap is an overlap. ``inf`` when no CAV has
    a vehicle in its lane.
    """
    n = snap.n_cavs
    half = 0.5 * snap.length
    best = np.inf
    others = np.arange(snap.n_vehicles)
    for lane in (LEFT_LANE, RIGHT_LANE):
        members = snap.lane == lane
        cavs = np.flatnonzero(members[:n])
        if len(cavs) == 0 or members.sum() < 2:
            continue
        s = snap.s_on_lane[:, lane]
        ahead = np.mod(s[None, members] - s[cavs, None], lane_lengths[lane])
        gap = ahead - half[cavs, None] - half[None, members]
        gap[others[members][None, :] == cavs[:, None]] = np.inf
        best = min(best, float(gap.min()))
    return best


@dataclass
class SeedResult:
    """What one seed's run measured (lab units)."""

    seed: int
    steps: int
    collisions: int = 0
    """Total onsets: cav_cav + cav_slow + road_departures."""
    cav_cav: int = 0
    cav_slow: int = 0
    road_departures: int = 0
    mean_speed: float = 0.0
    """Mean CAV speed over all steps and CAVs (m/s)."""
    lane_changes: int = 0
    """Times a CAV's box centre crossed from one lane into the other (re-spawns excluded)."""
    min_gap: float | None = None
    """Smallest same-lane bumper-to-bumper gap from a CAV to its leader (m); None if never measurable."""
    hesitations: int = 0
    """Lane decisions reverted within HESITATION_WINDOW steps."""
    respawns: int = 0
    lateral_rms: float | None = None
    """RMS distance (m) from the target lane's centre line once a CAV has reached it; None if none did."""
    lane_reach_s: float | None = None
    """Mean time (s) from a start on the other lane until the CAV stays within REACHED_TOLERANCE of the target centre line."""
    reach_rate: float | None = None
    """Share of starts on the other lane that reach the target lane within REACH_DEADLINE_S; None if there were none."""
    decide_ms: float = 0.0
    """Mean wall time of the controller's decision per step, for all CAVs together."""
    wall_s: float = 0.0
    steps_per_s: float = 0.0
    reset_ms: float = 0.0


TIMING_FIELDS = ("decide_ms", "wall_s", "steps_per_s", "reset_ms")
"""SeedResult fields that are timings (excluded when comparing runs for determinism)."""


class _EpisodeMetrics:
    """Accumulates a SeedResult step by step."""

    def __init__(self, seed: int, steps: int, snap: Snapshot, lane_lengths: np.ndarray, lane_centre_offset: np.ndarray, dt: float) -> None:
        self.dt = dt
        self.result = SeedResult(seed, steps)
        self.lane_lengths = lane_lengths
        n = snap.n_cavs
        self.n = n
        self.prev_lane = snap.lane[:n].copy()
        self.prev_target = np.full(n, NO_LANE)
        self.change_step = np.full(n, -(10**9))
        self.change_from = np.full(n, NO_LANE)
        self.speed_sum = 0.0
        self.min_gap = np.inf
        self.lane_centre_offset = lane_centre_offset
        self.deviation: list[np.ndarray] = []
        self.targets: list[np.ndarray] = []
        self.lanes: list[np.ndarray] = []
        self.breaks: list[np.ndarray] = []
        """Per step: which CAVs were re-spawned after it (their life ends there)."""

    def update(self, step: int, snap: Snapshot, events: CollisionEvents, target_lane: np.ndarray) -> None:
        r, n = self.result, self.n
        target = np.asarray(target_lane, dtype=int)
        self.deviation.append(snap.offset[:n] - self.lane_centre_offset[target])
        self.targets.append(target.copy())
        self.lanes.append(snap.lane[:n].copy())
        self.breaks.append(np.zeros(n, dtype=bool))
        r.cav_cav += len(events.cav_cav)
        r.cav_slow += len(events.cav_slow)
        r.road_departures += len(events.road_departures)
        lane = snap.lane[:n]
        r.lane_changes += int(np.sum((lane != self.prev_lane) & (lane != NO_LANE) & (self.prev_lane != NO_LANE)))
        self.prev_lane = lane.copy()
        if n:
            self.speed_sum += float(snap.speed[:n].mean())
        self.min_gap = min(self.min_gap, same_lane_min_gap(snap, self.lane_lengths))
        changed = (target_lane != self.prev_target) & (self.prev_target != NO_LANE)
        reverted = changed & (target_lane == self.change_from) & (step - self.change_step <= HESITATION_WINDOW)
        r.hesitations += int(reverted.sum())
        self.change_from = np.where(changed, self.prev_target, self.change_from)
        self.change_step = np.where(changed, step, self.change_step)
        self.prev_target = np.asarray(target_lane).copy()

    def on_respawn(self, cav_indices: np.ndarray, snap: Snapshot) -> None:
        """A re-spawn is neither a lane change nor a lane decision."""
        self.result.respawns += len(cav_indices)
        if self.breaks:
            self.breaks[-1][cav_indices] = True
        self.prev_lane[cav_indices] = snap.lane[cav_indices]
        self.prev_target[cav_indices] = NO_LANE
        self.change_from[cav_indices] = NO_LANE

    def _tracking(self) -> tuple[float | None, float | None, float | None]:
        """Lane-reaching and lane-keeping figures over every CAV life segment with one target lane."""
        if not self.deviation or self.n == 0:
            return None, None, None
        dev, target, lane, breaks = (np.array(x) for x in (self.deviation, self.targets, self.lanes, self.breaks))
        settled: list[np.ndarray] = []
        reach_times: list[float] = []
        reached_in_time = attempts = 0
        steps = len(dev)
        for i in range(self.n):
            cut = np.flatnonzero(breaks[:-1, i] | (target[1:, i] != target[:-1, i])) + 1
            for a, b in zip(np.r_[0, cut], np.r_[cut, steps], strict=True):
                far = np.flatnonzero(np.abs(dev[a:b, i]) >= REACHED_TOLERANCE)
                reach = 0 if len(far) == 0 else far[-1] + 1  # first index from which the CAV stays close
                reached = reach < b - a
                if reached:
                    settled.append(dev[a + reach : b, i])
                if lane[a, i] != target[a, i]:  # a start on the other lane
                    t_reach = reach * self.dt
                    if reached:
                        reach_times.append(t_reach)
                    if reached or (b - a) * self.dt >= REACH_DEADLINE_S:
                        attempts += 1
                        reached_in_time += int(reached and t_reach <= REACH_DEADLINE_S)
        rms = float(np.sqrt(np.mean(np.concatenate(settled) ** 2))) if settled else None
        return rms, (float(np.mean(reach_times)) if reach_times else None), (reached_in_time / attempts if attempts else None)

    def finish(self, wall_s: float, decide_s: float, reset_s: float) -> SeedResult:
        r = self.result
        r.collisions = r.cav_cav + r.cav_slow + r.road_departures
        r.mean_speed = self.speed_sum / r.steps
        r.min_gap = None if not np.isfinite(self.min_gap) else self.min_gap
        r.lateral_rms, r.lane_reach_s, r.reach_rate = self._tracking()
        r.wall_s = wall_s
        r.steps_per_s = r.steps / wall_s if wall_s > 0 else float("nan")
        r.decide_ms = 1e3 * decide_s / r.steps
        r.reset_ms = 1e3 * reset_s
        return r


def run_episode(
    controller: Controller,
    sim: CoSimulation,
    seed: int,
    steps: int,
    observer: StepObserver | None = None,
    on_progress: Callable[[], None] | None = None,
) -> SeedResult:
    """Run ``steps`` steps of the scenario of ``seed``; colliding CAVs are re-spawned."""
    snap = sim.reset(seed)
    controller.reset(snap)
    metrics = _EpisodeMetrics(seed, steps, snap, sim.track.lane_lengths, sim.track.lane_centre_offset, sim.cfg.dt)
    decide_s = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        t_decide = time.perf_counter()
        commands = controller.act(snap)
        decide_s += time.perf_counter() - t_decide
        if sim.sumo_driven:
            result = sim.step(None, None)
        else:
            result = sim.step(commands.speed, commands.steering)
        snap, events = result.snapshot, result.events
        metrics.update(snap.step, snap, events, commands.target_lane)
        if observer is not None:
            observer(seed, snap, commands, events)
        respawned = events.involved_cavs()
        if len(respawned):
            snap = sim.respawn(respawned)
            controller.on_respawn(respawned, snap)
            metrics.on_respawn(respawned, snap)
        if on_progress is not None:
            on_progress()
    return metrics.finish(time.perf_counter() - t0, decide_s, sim.last_reset_s)


@dataclass
class EvaluationResult:
    """One controller over several seeds, as written to JSON."""

    controller: str
    backbone: str | None
    steps: int
    seeds: list[int]
    scenario: ScenarioConfig
    lateral_resolution_used: float | None
    per_seed: list[SeedResult] = field(default_factory=list)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EvaluationResult:
        """Rebuild a result from its JSON (e.g. to re-plot or re-tabulate without re-running)."""
        from comocavs_sumo.config import from_dict

        return cls(
            data["controller"], data["backbone"], data["steps"], list(data["seeds"]), from_dict(ScenarioConfig, data["scenario"]),
            data.get("lateral_resolution_used"), [SeedResult(**r) for r in data["per_seed"]],
        )

    def summary(self) -> dict[str, Any]:
        col = np.array([r.collisions for r in self.per_seed], dtype=float)
        n_cavs = self.scenario.n_cavs
        minutes = self.steps * self.scenario.dt / 60.0
        gaps = [r.min_gap for r in self.per_seed if r.min_gap is not None]
        return {
            "collisions_avg": float(col.mean()),
            "collisions_std": float(col.std(ddof=0)),
            "collisions_best": int(col.min()),
            "cav_cav_avg": float(np.mean([r.cav_cav for r in self.per_seed])),
            "cav_slow_avg": float(np.mean([r.cav_slow for r in self.per_seed])),
            "road_departures_avg": float(np.mean([r.road_departures for r in self.per_seed])),
            "mean_speed": float(np.mean([r.mean_speed for r in self.per_seed])),
            "lane_changes_per_cav_per_min": float(np.mean([r.lane_changes for r in self.per_seed])) / max(n_cavs, 1) / minutes,
            "min_gap": min(gaps) if gaps else None,
            "hesitations_avg": float(np.mean([r.hesitations for r in self.per_seed])),
            "lateral_rms": _mean_or_none([r.lateral_rms for r in self.per_seed]),
            "lane_reach_s": _mean_or_none([r.lane_reach_s for r in self.per_seed]),
            "reach_rate": _mean_or_none([r.reach_rate for r in self.per_seed]),
            "decide_ms": float(np.mean([r.decide_ms for r in self.per_seed])),
            "steps_per_s": float(np.mean([r.steps_per_s for r in self.per_seed])),
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": __version__,
            "controller": self.controller,
            "backbone": self.backbone,
            "steps": self.steps,
            "seeds": list(self.seeds),
            "scenario": self.scenario.to_dict(),
            "lateral_resolution_used": self.lateral_resolution_used,
            "per_seed": [asdict(r) for r in self.per_seed],
            "summary": self.summary(),
        }

    def table(self) -> str:
        """Per-seed rows and the summary, as aligned text."""
        head = ("seed", "collisions", "CAV-CAV", "CAV-slow", "road dep.", "speed m/s", "lane ch.", "min gap m", "hesit.", "steps/s")
        rows = [
            (str(r.seed), str(r.collisions), str(r.cav_cav), str(r.cav_slow), str(r.road_departures), f"{r.mean_speed:.3f}",
             str(r.lane_changes), _fmt_gap(r.min_gap), str(r.hesitations), f"{r.steps_per_s:.0f}")
            for r in self.per_seed
        ]
        widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
        lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
        lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
        s = self.summary()
        name = self.controller + (f" ({self.backbone})" if self.backbone else "")
        lines.append(
            f"{name}: collisions avg {s['collisions_avg']:.2f} / std {s['collisions_std']:.2f} / best {s['collisions_best']} "
            f"over {len(self.per_seed)} seed(s) x {self.steps} steps; mean speed {s['mean_speed']:.3f} m/s; "
            f"{s['lane_changes_per_cav_per_min']:.2f} lane changes per CAV per min"
        )
        if s["lateral_rms"] is not None:
            reach = "-" if s["lane_reach_s"] is None else f"{s['lane_reach_s']:.2f} s"
            rate = "-" if s["reach_rate"] is None else f"{100 * s['reach_rate']:.0f} %"
            lines.append(f"tracking: lateral RMS {s['lateral_rms']:.4f} m on the target lane; lane reached in {reach} on average, {rate} within {REACH_DEADLINE_S:.0f} s")
        return "\n".join(lines)


def _mean_or_none(values: Sequence[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def _fmt_gap(gap: float | None) -> str:
    return "-" if gap is None else f"{gap:.3f}"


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
) -> EvaluationResult:
    """Run ``controller_name`` on every seed for ``steps`` steps; optionally write a trace CSV (atomically).

    With ``workers`` > 1 the seeds run in that many processes (one SUMO each); the numbers and
    the trace are identical to a one-process run.
    """
    if workers < 1:
        raise ComocavsError(f"workers = {workers} is out of range; allowed: an integer >= 1")
    track = track if track is not None else load_track(Path(map_path))
    check_capacity(track, cfg)
    controller = make_controller(controller_name, track, cfg, options)
    sim = CoSimulation(cfg, net_dir=net_dir, map_path=map_path, track=track, cav_lane_change_model=controller.sumo_lane_change_model)
    result = EvaluationResult(controller_name, controller.backbone, steps, [int(s) for s in seeds], cfg, sim.sumo.lateral_resolution)
    if workers > 1 and len(result.seeds) > 1:
        if observer is not None:
            raise ComocavsError("a step observer (e.g. rendering) needs workers = 1")
        result.per_seed = _evaluate_in_processes(controller_name, cfg, result.seeds, steps, options, net_dir, map_path, trace_path, progress, workers)
        return result
    try:
        with tqdm(total=len(seeds) * steps, desc=f"evaluate {controller_name}", unit="step", disable=not progress, leave=False) as bar:
            with TraceWriter(trace_path) if trace_path is not None else _NoTrace() as trace:

                def observe(seed: int, snap: Snapshot, commands: Commands, events: CollisionEvents) -> None:
                    trace.write_step(seed, snap, commands.target_lane)
                    if observer is not None:
                        observer(seed, snap, commands, events)

                for seed in result.seeds:
                    bar.set_postfix(seed=seed)
                    result.per_seed.append(run_episode(controller, sim, seed, steps, observe, bar.update))
    finally:
        sim.close()
    return result


def _evaluate_one_seed(
    controller_name: str, cfg: ScenarioConfig, seed: int, steps: int, options: ControllerOptions | None,
    net_dir: Path, map_path: Path, trace_path: Path | None,
) -> SeedResult:
    """One seed in a worker process (module level, so that it pickles)."""
    return evaluate(controller_name, cfg, [seed], steps, options, net_dir=net_dir, map_path=map_path, trace_path=trace_path, progress=False).per_seed[0]


def _single_threaded_worker() -> None:
    """One torch thread per worker process: with several processes on few cores, torch's own threads
    spin against each other and made a policy's decision 10-20 times slower (measured)."""
    import torch

    torch.set_num_threads(1)


def _evaluate_in_processes(
    controller_name: str, cfg: ScenarioConfig, seeds: list[int], steps: int, options: ControllerOptions | None,
    net_dir: Path, map_path: Path, trace_path: Path | None, progress: bool, workers: int,
) -> list[SeedResult]:
    import multiprocessing as mp
    import tempfile
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from comocavs_sumo.trace import merge_traces

    with tempfile.TemporaryDirectory(dir=None if trace_path is None else Path(trace_path).parent, prefix=".trace-parts-") as tmp:
        parts = [None if trace_path is None else Path(tmp) / f"seed{seed}.csv" for seed in seeds]
        with ProcessPoolExecutor(
            max_workers=min(workers, len(seeds)), mp_context=mp.get_context("forkserver"), initializer=_single_threaded_worker
        ) as pool:
            futures = [
                pool.submit(_evaluate_one_seed, controller_name, cfg, seed, steps, options, net_dir, map_path, part)
                for seed, part in zip(seeds, parts, strict=True)
            ]
            with tqdm(total=len(seeds) * steps, desc=f"evaluate {controller_name} ({workers} processes)", unit="step", disable=not progress, leave=False) as bar:
                for future in as_completed(futures):
                    future.result()
                    bar.update(steps)
            per_seed = [f.result() for f in futures]
        if trace_path is not None:
            merge_traces(parts, Path(trace_path))
    return per_seed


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
    options: dict[str, ControllerOptions] | None = None,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    progress: bool = True,
    workers: int = 1,
) -> list[EvaluationResult]:
    """Evaluate several controllers on the same seeds (the same traffic), one after the other."""
    options = options or {}
    return [
        evaluate(name, cfg, seeds, steps, options.get(name), net_dir=net_dir, map_path=map_path, progress=progress, workers=workers)
        for name in controller_names
    ]


COMPARISON_COLUMNS = (
    "controller", "collisions avg", "std", "best", "CAV-CAV", "CAV-slow", "road dep.",
    "mean speed (m/s)", "lane changes /CAV/min", "min gap (m)", "hesitations",
)


def comparison_rows(results: Sequence[EvaluationResult]) -> list[tuple[str, ...]]:
    rows = []
    for r in results:
        s = r.summary()
        name = r.controller + (f" ({r.backbone})" if r.backbone else "")
        rows.append((
            name, f"{s['collisions_avg']:.2f}", f"{s['collisions_std']:.2f}", str(s["collisions_best"]),
            f"{s['cav_cav_avg']:.2f}", f"{s['cav_slow_avg']:.2f}", f"{s['road_departures_avg']:.2f}",
            f"{s['mean_speed']:.3f}", f"{s['lane_changes_per_cav_per_min']:.2f}", _fmt_gap(s["min_gap"]), f"{s['hesitations_avg']:.1f}",
        ))
    return rows


def comparison_markdown(results: Sequence[EvaluationResult]) -> str:
    """A side-by-side Markdown table (collisions are per run of ``steps`` steps, averaged over seeds)."""
    r0 = results[0]
    lines = [
        f"Seeds {', '.join(map(str, r0.seeds))}; {r0.steps} steps of {r0.scenario.dt} s; {r0.scenario.n_cavs} CAVs, "
        f"{r0.scenario.n_slow} slow vehicles. Collisions are onsets per run (CAV-CAV + CAV-slow + road departures), "
        "std is the population standard deviation over seeds.",
        "",
        "| " + " | ".join(COMPARISON_COLUMNS) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(COMPARISON_COLUMNS))) + "|",
    ]
    lines += ["| " + " | ".join(row) + " |" for row in comparison_rows(results)]
    return "\n".join(lines) + "\n"


def comparison_text(results: Sequence[EvaluationResult]) -> str:
    """The comparison as aligned plain text for the terminal."""
    rows = comparison_rows(results)
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(COMPARISON_COLUMNS)]
    lines = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(COMPARISON_COLUMNS, widths, strict=True)))]
    lines += ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True))) for row in rows]
    return "\n".join(lines)
