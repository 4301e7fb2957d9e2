"""Replay a recorded trace in SUMO: every vehicle placed by moveToXY where the trace says, no policy run.

A trace row shows a vehicle after its step, so step k's poses are placed before SUMO's step k
and SUMO reports them after it, at the same SUMO time as in the run that wrote the trace. Re-spawns are jumps like any
other placement. SUMO's positions are read back after every step and compared with the trace,
so a replay also checks that SUMO, the trace and the net agree. Vehicle sizes come from the
scenario (the trace does not record them); the time step comes from the trace.
"""

from __future__ import annotations

import dataclasses
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import atomic_path
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.evaluation.fcd import fcd_paths
from comocavs_sumo.evaluation.trace import CAV_KIND, SLOW_KIND, Trace, read_trace
from comocavs_sumo.geometry.track import RingTrack, load_track
from comocavs_sumo.sim.sumo_net import CAV_TYPE, SLOW_TYPE, NetFiles
from comocavs_sumo.sim.sumo_sim import LIBSUMO, SumoBackend, SumoSimulation, convert_readback

OFF_ROAD_TOLERANCE = 0.3
"""Lab m beyond a solid boundary that a recorded vehicle's centre may be (a CAV leaving the road gets that far before
it counts as a departure and is re-spawned); a vehicle farther out means the trace is of another map or net."""


@dataclass(frozen=True)
class ReplayResult:
    seed: int
    steps: int
    n_cavs: int
    n_slow: int
    dt: float
    max_position_error: float
    """Largest distance (lab m) between a vehicle's box centre as SUMO reports it and as the trace records it."""

    def summary(self) -> str:
        return (
            f"replayed seed {self.seed}: {self.steps} steps of {self.n_cavs} CAVs and {self.n_slow} slow vehicles "
            f"(dt {self.dt:g} s); SUMO put every vehicle within {self.max_position_error:.2e} m of the trace"
        )


@dataclass(frozen=True)
class _Recording:
    """One seed of a trace as arrays by step: ``xy`` (steps, vehicles, 2), ``heading``, ``speed`` and
    ``target_lane`` (steps, vehicles)."""

    ids: list[str]
    kinds: list[str]
    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    target_lane: np.ndarray
    dt: float


def _recording(trace: Trace, seed: int, path: Path) -> _Recording:
    """The seed's rows as per-step arrays; a trace that is not one whole run (steps 1..N, the same vehicles at every
    step) is refused."""
    if len(trace.seed) == 0:
        raise ComocavsError(f"{path} has no rows to replay")
    seeds = sorted(set(trace.seed.tolist()))
    if seed not in seeds:
        raise ComocavsError(f"seed {seed} is not in {path}; allowed: {' '.join(map(str, seeds))}")
    rows = trace.select(trace.seed == seed)
    order = np.lexsort((np.arange(len(rows.step)), rows.step))
    rows = rows.select(order)
    steps = np.unique(rows.step)
    if steps[0] != 1 or not np.array_equal(steps, np.arange(1, len(steps) + 1)):
        raise ComocavsError(f"{path}, seed {seed}: steps are not 1..N without gaps; is the trace whole?")
    n = len(rows.step) // len(steps)
    ids = rows.veh_id[:n].tolist()
    whole = len(rows.step) == n * len(steps)
    if not whole or not np.array_equal(rows.veh_id.reshape(len(steps), n), np.tile(ids, (len(steps), 1))):
        raise ComocavsError(f"{path}, seed {seed}: every step must list the same vehicles in the same order")
    kinds = rows.kind[:n].tolist()
    unknown = sorted(set(kinds) - {CAV_KIND, SLOW_KIND})
    if unknown:
        raise ComocavsError(f"{path}: unknown vehicle kind {unknown[0]!r}; allowed: {CAV_KIND}, {SLOW_KIND}")
    time = rows.time.reshape(len(steps), n)[:, 0]
    dt = float(time[0])
    if not dt > 0 or not np.allclose(time, dt * steps, rtol=0, atol=1e-3):
        raise ComocavsError(f"{path}, seed {seed}: the time column is not step x dt for one time step dt")
    shape = (len(steps), n)
    return _Recording(
        ids,
        kinds,
        np.stack([rows.x.reshape(shape), rows.y.reshape(shape)], axis=-1),
        rows.heading.reshape(shape),
        rows.speed.reshape(shape),
        rows.target_lane.reshape(shape),
        round(dt, 6),
    )


def _check_on_net(rec: _Recording, track: RingTrack, path: Path) -> None:
    """Refuse a trace with a vehicle far from this net's road (recorded on another map, or not a trace of the ring)."""
    beyond = np.abs(track.project(rec.xy).offset) - track.half_width
    worst = np.unravel_index(int(np.argmax(beyond)), beyond.shape)
    if beyond[worst] > OFF_ROAD_TOLERANCE:
        step, vehicle = int(worst[0]) + 1, rec.ids[int(worst[1])]
        raise ComocavsError(
            f"{path} does not match the net: {vehicle} at step {step} is {beyond[worst]:.2f} m beyond the road's edge "
            f"(at most {OFF_ROAD_TOLERANCE} m); was it recorded on another map?"
        )


def replay(
    trace_path: Path,
    cfg: ScenarioConfig,
    seed: int | None = None,
    backend: SumoBackend = LIBSUMO,
    fcd_path: Path | None = None,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    progress: bool = True,
) -> ReplayResult:
    """Replay one seed of ``trace_path`` (default: its first) in SUMO; optionally write SUMO's FCD (atomically)."""
    trace_path = Path(trace_path)
    if fcd_path is not None:
        fcd_paths(fcd_path, [0])  # checked before the run
    trace = read_trace(trace_path)
    if seed is None:
        seed = int(trace.seed[0]) if len(trace.seed) else 0
    rec = _recording(trace, seed, trace_path)
    _check_on_net(rec, load_track(Path(map_path)), trace_path)
    cav = [i for i, k in enumerate(rec.kinds) if k == CAV_KIND]
    cfg = dataclasses.replace(cfg, dt=rec.dt, n_cavs=len(cav), n_slow=len(rec.ids) - len(cav))
    sim = SumoSimulation(NetFiles(Path(net_dir)), cfg, CAV_TYPE, backend)
    cav_ids = [rec.ids[i] for i in cav]
    error = 0.0
    with (
        atomic_path(fcd_path, keep_name=True) if fcd_path is not None else nullcontext() as fcd,
        tqdm(total=len(rec.xy), desc=f"replay seed {seed}", unit="step", disable=not progress, leave=False) as bar,
    ):
        try:
            sim.start(seed, fcd)
            for vid, kind in zip(rec.ids, rec.kinds, strict=True):
                sim.add_moved(vid, CAV_TYPE if kind == CAV_KIND else SLOW_TYPE)
            # The insertion step, as in a run's reset: SUMO's time k x dt is then the trace's step k (step 0, which
            # the trace does not record, shows step 1's poses).
            sim.move(rec.ids, rec.xy[0], rec.heading[0], rec.speed[0])
            sim.step()
            sim.subscribe(rec.ids)  # read back as the step path does: no extra SUMO call per vehicle and step
            for k in range(len(rec.xy)):
                sim.show_target_lanes(cav_ids, rec.target_lane[k, cav])
                sim.move(rec.ids, rec.xy[k], rec.heading[k], rec.speed[k])
                sim.step()
                seen = convert_readback(*sim.read_raw(rec.ids)).xy
                error = max(error, float(np.max(np.linalg.norm(seen - rec.xy[k], axis=1))))
                bar.update()
        finally:
            sim.close()
    return ReplayResult(seed, len(rec.xy), len(cav), len(rec.ids) - len(cav), rec.dt, error)
