"""The co-simulation core: SUMO drives the slow traffic, Python's bicycle model drives the CAVs.

One :meth:`CoSimulation.step` integrates every CAV's bicycle model, places the CAVs in SUMO with
``moveToXY``, advances SUMO by ``dt``, reads the slow vehicles back, projects every vehicle onto
the track in one vectorised call, and counts collision onsets.
Vehicle order in every array: CAVs ``0..n_cavs-1`` first, then the slow vehicles.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ConfigError, SimulationError
from comocavs_sumo.base.lanes import N_LANES, NO_LANE, lane_at_offset
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.base.tables import kernel_args
from comocavs_sumo.geometry.track import LANE_WIDTH, RingTrack, load_track, road_frame_into
from comocavs_sumo.sim.bicycle import BicycleState, KinematicBicycle, slip_angle
from comocavs_sumo.sim.collisions import CollisionEvents, CollisionTracker, contacts_into, corners_into
from comocavs_sumo.sim.placement import free_places, place_vehicles
from comocavs_sumo.sim.registration import LaneRegistration, lane_registration
from comocavs_sumo.sim.snapshot import Snapshot, lateral_half_extent
from comocavs_sumo.sim.sumo_net import CAV_TYPE, SUMO_DRIVEN_CAV_TYPES, NetFiles
from comocavs_sumo.sim.sumo_sim import LIBSUMO, SumoBackend, SumoSimulation, convert_readback, readback_into

JUNCTION_NUDGE = 0.01
"""Lab metres a slow vehicle's start moves forward while its front would be on a junction (0.03 m long)."""
RESPAWN_CLEARANCE = 0.5
"""A re-spawned CAV starts at least this far (m, centre to centre) from every other vehicle, where the ring has room."""
RESPAWN_MIN_GAP = 0.1
"""On a ring too crowded for that, the freest place is taken if it is a CAV length plus this (m) from everyone."""


_REAL_ROWS = (
    "s",
    "road_heading",
    "road_curvature",
    "fraction",
    "offset",
    "heading",
    "speed",
    "lane_s",
    "lateral_speed",
)
"""Rows of the float block :func:`_snapshot_kernel` fills: road quantities of every centre and CAV corner, then
per-vehicle states."""
_S, _ROAD_HEADING, _ROAD_CURVATURE, _FRACTION, _OFFSET, _HEADING, _SPEED, _LANE_S, _LATERAL = range(len(_REAL_ROWS))
_SEGMENT, _LANE = 0, 1
"""Rows of the integer block."""


class VehicleTable(NamedTuple):
    """What :func:`_snapshot_kernel` reads of the vehicles that stays the same all run."""

    dims: np.ndarray
    """(2, n): every vehicle's length and width."""
    pairs: np.ndarray
    """(2, P): the candidate pairs of the collision check."""
    half_width: float
    """Distance from the dashed line to each solid boundary."""
    lr_ratio: float
    """The bicycle model's lr / (lf + lr), for the lateral speed of bicycle-model CAVs."""
    sumo_driven: bool
    """Whether SUMO drives the CAVs (their lateral speed is then SUMO's)."""


class SnapshotBlocks(NamedTuple):
    """Output arrays of :func:`_snapshot_kernel`.

    The road quantities cover every vehicle's centre, then the 4 corners of each CAV; a few
    blocks instead of one array per quantity keep the compiled call cheap.
    """

    xy: np.ndarray
    corners: np.ndarray
    s_on_lane: np.ndarray
    real: np.ndarray
    """Rows ``_REAL_ROWS``."""
    ints: np.ndarray
    """Rows segment, lane."""
    flags: np.ndarray
    """Road departure of each CAV, then contact of each candidate pair."""
    extent: np.ndarray
    """(n, 2): right-most and left-most lateral offset of each vehicle's turned box."""

    @classmethod
    def empty(cls, n: int, n_cavs: int, n_pairs: int) -> SnapshotBlocks:
        """Blocks for ``n`` vehicles (the first ``n_cavs`` CAVs) and ``n_pairs`` candidate pairs."""
        points = n + 4 * n_cavs
        # Positional, in field order: this runs every step, and keywords cost a third more.
        return cls(
            np.empty((n, 2)),
            np.empty((n, 4, 2)),
            np.empty((points, N_LANES)),
            np.empty((len(_REAL_ROWS), points)),
            np.empty((2, points), dtype=np.int64),
            np.empty(n_cavs + n_pairs, dtype=bool),
            np.empty((n, 2)),
        )


@njit(cache=True)
def _snapshot_kernel(
    cav: np.ndarray,
    cav_sumo_lateral: np.ndarray,
    slow_raw: np.ndarray,
    slow_half_length: np.ndarray,
    vehicles: tuple,
    frame: tuple,
    out: tuple,
) -> None:
    """Compiled snapshot of every vehicle (CAVs first): box corners, one projection of every centre and CAV corner,
    lanes, lateral speeds, road departures (a CAV corner beyond a solid boundary) and contacts per candidate pair.

    ``cav`` is the CAVs' bicycle state (5, n_cavs) = x, y, psi, v, delta; ``cav_sumo_lateral`` SUMO's
    lateral speed of SUMO-driven CAVs; ``slow_raw`` the slow vehicles' states as SUMO reports them
    (converted here by sumo_sim's kernel). The tables have the fields of :class:`VehicleTable`,
    :class:`~comocavs_sumo.geometry.track.RoadFrameTables` and :class:`SnapshotBlocks`.
    """
    vehicles, out = VehicleTable(*vehicles), SnapshotBlocks(*out)
    dims, half_width = vehicles.dims, vehicles.half_width
    xy, corners, real, ints, flags = out.xy, out.corners, out.real, out.ints, out.flags
    n_cavs = cav.shape[1]
    n = n_cavs + len(slow_raw)
    heading, speed, lateral = real[_HEADING, :n], real[_SPEED, :n], real[_LATERAL, :n]
    for i in range(n_cavs):
        xy[i, 0], xy[i, 1], heading[i], speed[i] = cav[0, i], cav[1, i], cav[2, i], cav[3, i]
    # SUMO's lane is not part of the snapshot (the lane comes from the geometry).
    sumo_lane = np.empty(n - n_cavs, dtype=np.int64)
    readback_into(
        slow_raw, slow_half_length, xy[n_cavs:], heading[n_cavs:], speed[n_cavs:], sumo_lane, lateral[n_cavs:]
    )
    corners_into(corners, xy, heading, dims[0], dims[1])
    points = np.empty((n + 4 * n_cavs, 2))
    points[:n] = xy
    points[n:] = corners[:n_cavs].reshape(-1, 2)
    offset, road_heading = real[_OFFSET], real[_ROAD_HEADING]
    road_frame_into(
        points,
        frame,
        real[_S],
        out.s_on_lane,
        road_heading,
        real[_ROAD_CURVATURE],
        ints[_SEGMENT],
        real[_FRACTION],
        offset,
    )
    for i in range(n):
        side = lane_at_offset(offset[i])
        ints[_LANE, i] = NO_LANE if abs(offset[i]) > half_width else side
        real[_LANE_S, i] = out.s_on_lane[i, side]
    extent = out.extent
    for i in range(n_cavs):
        if vehicles.sumo_driven:
            lateral[i] = cav_sumo_lateral[i]
        else:
            course = cav[2, i] + slip_angle(vehicles.lr_ratio, cav[4, i])
            lateral[i] = cav[3, i] * math.sin(course - road_heading[i])
        flags[i] = False
        extent[i, 0], extent[i, 1] = np.inf, -np.inf
        for k in range(4):
            corner_offset = offset[n + 4 * i + k]
            flags[i] |= abs(corner_offset) > half_width
            extent[i, 0], extent[i, 1] = min(extent[i, 0], corner_offset), max(extent[i, 1], corner_offset)
    # SUMO keeps its vehicles' boxes along their lanes; their corners are not projected, the turn is small.
    for i in range(n_cavs, n):
        reach = lateral_half_extent(dims[0, i], dims[1, i], heading[i] - road_heading[i])
        extent[i, 0], extent[i, 1] = offset[i] - reach, offset[i] + reach
    contacts_into(flags[n_cavs:], xy, heading, dims[0], dims[1], corners, vehicles.pairs[0], vehicles.pairs[1])


@dataclass(frozen=True)
class StepResult:
    snapshot: Snapshot
    events: CollisionEvents


class CoSimulation:
    """A SUMO simulation of the ring with ``n_cavs`` bicycle-model CAVs and ``n_slow`` SUMO vehicles.

    With ``cav_lane_change_model`` ("LC2013" or "SL2015") SUMO drives the CAVs too, with that
    lane-change model (the SUMO baselines): :meth:`step` then ignores its commands, and
    everything else (placement, snapshots, collision counting, re-spawns) stays the same.
    ``backend`` says how SUMO runs (libsumo by default; TraCI, or sumo-gui to watch): the numbers are the same.
    """

    def __init__(
        self,
        cfg: ScenarioConfig,
        net_dir: Path = SUMO_NET_DIR,
        map_path: Path = MAP_PATH,
        track: RingTrack | None = None,
        cav_lane_change_model: str | None = None,
        backend: SumoBackend = LIBSUMO,
    ) -> None:
        if cav_lane_change_model is not None and cav_lane_change_model not in SUMO_DRIVEN_CAV_TYPES:
            raise ConfigError(
                f"unknown SUMO lane-change model {cav_lane_change_model!r}; allowed: {', '.join(SUMO_DRIVEN_CAV_TYPES)}"
            )
        self.cfg = cfg
        self.track = track if track is not None else load_track(Path(map_path))
        self.sumo_driven = cav_lane_change_model is not None
        cav_type = SUMO_DRIVEN_CAV_TYPES[cav_lane_change_model] if self.sumo_driven else CAV_TYPE
        self.sumo = SumoSimulation(NetFiles(Path(net_dir)), cfg, cav_type, backend)
        self.bicycle = KinematicBicycle(cfg.cav, cfg.dt)
        self.cav_ids = [f"cav{i}" for i in range(cfg.n_cavs)]
        self.slow_ids = [f"slow{i}" for i in range(cfg.n_slow)]
        self.ids = tuple(self.cav_ids + self.slow_ids)
        n = len(self.ids)
        self._length = np.array([cfg.cav.length] * cfg.n_cavs + [cfg.slow.length] * cfg.n_slow)
        self._width = np.array([cfg.cav.width] * cfg.n_cavs + [cfg.slow.width] * cfg.n_slow)
        self._index = {vid: i for i, vid in enumerate(self.ids)}
        self.tracker = CollisionTracker(cfg.n_cavs, n)
        self._frame_tables = self.track.frame_tables()
        self._dims = np.stack([self._length, self._width])
        self._vehicle_table = self._vehicles()
        self.state = BicycleState.zeros(cfg.n_cavs)
        self._cav_lateral_speed = np.zeros(cfg.n_cavs)
        """SUMO's lateral speed of SUMO-driven CAVs."""
        self._slow_raw: tuple[np.ndarray, np.ndarray] | None = None
        """SUMO's raw states of the slow vehicles after the last step and their half lengths (see
        SumoSimulation.read_raw)."""
        self.rng = np.random.default_rng(cfg.seed)
        self.step_count = 0
        self.snapshot: Snapshot | None = None
        self.last_reset_s = float("nan")
        self.unregistrable_steps = 0
        """CAV steps since reset in which a CAV's box reached into the other lane where SUMO's rule cannot register it
        (see :class:`~comocavs_sumo.sim.registration.LaneRegistration`; SUMO keeps the shadow lane it had)."""

    # -- lifecycle ---------------------------------------------------------------------------
    def reset(self, seed: int | None = None, fcd: Path | None = None) -> Snapshot:
        """Re-seed and re-place everything; the same seed gives the same scenario. With ``fcd`` SUMO writes its
        floating-car data of this run there (see :meth:`SumoSimulation.start`)."""
        t0 = time.perf_counter()
        seed = self.cfg.seed if seed is None else int(seed)
        self.rng = np.random.default_rng(seed)
        placement = place_vehicles(self.track, self.cfg, self.rng)
        self.sumo.start(seed, fcd)
        for k, vid in enumerate(self.slow_ids):
            lane = int(placement.slow_lane[k])
            xy, heading = self._insertion_pose(lane, placement.slow_lane_s[k], self.cfg.slow.length)
            speed = float(placement.slow_speed[k])
            self.sumo.add_slow(vid, lane, xy, heading, speed=speed, max_speed=speed)
        if self.sumo_driven:
            # SUMO inserts its vehicles on lane centres: the placement's offset and heading errors do not apply.
            for k, vid in enumerate(self.cav_ids):
                lane = int(placement.cav_lane[k])
                xy, heading = self._insertion_pose(lane, placement.cav_lane_s[k], self.cfg.cav.length)
                self.sumo.add_sumo_cav(vid, lane, xy, heading, speed=self.cfg.spawn.initial_speed)
            self.sumo.step()
            self.sumo.subscribe(list(self.ids))
        else:
            for vid in self.cav_ids:
                self.sumo.add_cav(vid)
            self.state = self._cav_state_at(
                placement.cav_lane, placement.cav_lane_s, placement.cav_offset, placement.cav_heading_error
            )
            self.sumo.move(self.cav_ids, self.state.xy, self.state.psi, self.state.v)
            self.sumo.step()
            self.sumo.subscribe(self.slow_ids)
        pending = self.sumo.pending_ids()
        if pending:
            raise SimulationError(f"SUMO did not insert {', '.join(pending)} at reset (seed {seed})")
        self._read_sumo()
        self.tracker = CollisionTracker(self.cfg.n_cavs, len(self.ids))
        self._vehicle_table = self._vehicles()
        self.step_count = 0
        self.unregistrable_steps = 0
        # Contacts at the start are not recorded here: a vehicle that starts in contact or off the road counts
        # at step 1.
        self.snapshot, _ = self._observe(count_collisions=False)
        self.last_reset_s = time.perf_counter() - t0
        return self.snapshot

    def close(self) -> None:
        self.sumo.close()

    def __enter__(self) -> CoSimulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- stepping ----------------------------------------------------------------------------
    def step(self, speed_cmd: np.ndarray | None, steer_cmd: np.ndarray | None) -> StepResult:
        """Advance by ``dt`` with one (speed m/s, steering rad) command per CAV; returns the new snapshot and
        collision onsets.

        When SUMO drives the CAVs the commands are ignored (pass None).
        """
        if not self.sumo_driven:
            self.state = self.bicycle.step(self.state, speed_cmd, steer_cmd)
            self.sumo.move(self.cav_ids, self.state.xy, self.state.psi, self.state.v, self._registration())
        self.sumo.step()
        self._read_sumo()
        self.step_count += 1
        self.snapshot, events = self._observe()
        return StepResult(self.snapshot, events)

    def respawn(self, cav_indices: np.ndarray) -> Snapshot:
        """Move the given CAVs to free places (seeded) at ``spawn.initial_speed``, on lane centres heading along
        the lane,
        give or take the ``spawn`` offset and heading errors (only SUMO-driven CAVs start exactly on the centre)."""
        cav_indices = np.asarray(cav_indices, dtype=int)
        if len(cav_indices) == 0:
            return self.snapshot
        keep = np.ones(len(self.ids), dtype=bool)
        keep[cav_indices] = False
        lanes, lane_s = free_places(
            self.track,
            self.snapshot.xy[keep],
            len(cav_indices),
            RESPAWN_CLEARANCE,
            self.rng,
            min_clearance=self.cfg.cav.length + RESPAWN_MIN_GAP,
        )
        sp, k = self.cfg.spawn, len(lanes)
        # Random numbers are drawn only when errors are enabled, so runs without them keep their exact sequence.
        offset = (
            self.rng.uniform(-sp.max_offset_error, sp.max_offset_error, k)
            if sp.max_offset_error > 0 and not self.sumo_driven
            else np.zeros(k)
        )
        heading_error = (
            self.rng.uniform(-sp.max_heading_error, sp.max_heading_error, k)
            if sp.max_heading_error > 0 and not self.sumo_driven
            else np.zeros(k)
        )
        fresh = self._cav_state_at(lanes, lane_s, offset, heading_error)
        for name in ("x", "y", "psi", "v", "delta"):
            getattr(self.state, name)[cav_indices] = getattr(fresh, name)
        if self.sumo_driven:
            # SUMO drives these CAVs on from the new pose (inserted anew, see reinsert_sumo_cav, so with its front
            # off junctions like every insertion); bicycle CAVs are placed by the next step's move anyway.
            for k, i in enumerate(cav_indices):
                xy, heading = self._insertion_pose(int(lanes[k]), float(lane_s[k]), self.cfg.cav.length)
                self.state.x[i], self.state.y[i], self.state.psi[i] = xy[0], xy[1], heading
                self.sumo.reinsert_sumo_cav(self.cav_ids[i], int(lanes[k]), xy, heading, float(fresh.v[k]))
        self._cav_lateral_speed[cav_indices] = 0.0
        self.tracker.forget(cav_indices)
        # The snapshot shows the re-spawned poses now; SUMO shows them after the next step.
        self.snapshot, _ = self._observe(count_collisions=False)
        return self.snapshot

    def set_cav_poses(
        self, cav_indices: np.ndarray, xy: np.ndarray, heading: np.ndarray, speed: np.ndarray
    ) -> Snapshot:
        """Teleport CAVs to given box-centre poses (tests, scripted scenarios); steering is reset to 0."""
        cav_indices = np.asarray(cav_indices, dtype=int)
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        self.state.x[cav_indices], self.state.y[cav_indices] = xy[:, 0], xy[:, 1]
        self.state.psi[cav_indices] = heading
        self.state.v[cav_indices] = speed
        self.state.delta[cav_indices] = 0.0
        self.sumo.move(
            [self.cav_ids[i] for i in cav_indices], xy, self.state.psi[cav_indices], self.state.v[cav_indices]
        )
        self.tracker.forget(cav_indices)
        self.snapshot, _ = self._observe(count_collisions=False)
        return self.snapshot

    def sumo_lane_ids(self) -> list[str]:
        """SUMO's lane id of every vehicle now (CAVs first; '' off the road), for checks outside the step path."""
        return self.sumo.lane_ids(list(self.ids))

    def sumo_cav_positions(self) -> np.ndarray:
        """Box centres of the CAVs as SUMO reports them now (for checks that SUMO follows the bicycle model)."""
        return self.sumo.read_unsubscribed(self.cav_ids).xy

    # -- internals ---------------------------------------------------------------------------
    def _registration(self) -> LaneRegistration | None:
        """The lanes SUMO must register each CAV in at its new pose (None when ``sumo.partial_lanes`` is off, or at a
        time step too long for it: then every straddling CAV step counts as unregistrable)."""
        if not self.cfg.sumo.partial_lanes:
            return None
        n = self.cfg.n_cavs
        xy = np.ascontiguousarray(self.state.xy)
        reg = lane_registration(xy, self.state.psi, self._length[:n], self._width[:n], self._frame_tables, LANE_WIDTH)
        if not self.sumo.registers_partial_lanes:
            self.unregistrable_steps += int(reg.both_lanes.sum())
            return None
        self.unregistrable_steps += n - int(reg.registrable.sum())
        return reg

    def _insertion_pose(self, lane: int, lane_s: float, length: float) -> tuple[np.ndarray, float]:
        """Box-centre pose on a lane centre where SUMO can insert a vehicle (its front not on a junction)."""
        xy, heading = self.track.lane_pose(lane, lane_s)
        while self.sumo.front_on_junction(xy[0], heading[0], length):
            lane_s += JUNCTION_NUDGE  # SUMO inserts vehicles on edges only: move just past the junction
            xy, heading = self.track.lane_pose(lane, lane_s)
        return xy[0], float(heading[0])

    def _read_sumo(self) -> None:
        """Read SUMO's vehicles after a step: the slow ones, and the CAVs too when SUMO drives them."""
        if not self.sumo_driven:
            self._slow_raw = self.sumo.read_raw(self.slow_ids)
            return
        raw, half = self.sumo.read_raw(list(self.ids))
        n = self.cfg.n_cavs
        rb = convert_readback(raw[:n], half[:n])
        self.state = BicycleState(rb.xy[:, 0].copy(), rb.xy[:, 1].copy(), rb.heading, rb.speed, np.zeros(n))
        self._cav_lateral_speed = rb.lateral_speed
        self._slow_raw = raw[n:], half[n:]

    def _cav_state_at(
        self, lanes: np.ndarray, lane_s: np.ndarray, offset: np.ndarray, heading_error: np.ndarray
    ) -> BicycleState:
        n = len(lanes)
        xy, heading = self.track.lane_pose(lanes, lane_s) if n else (np.zeros((0, 2)), np.zeros(0))
        normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
        xy = xy + offset[:, None] * normal
        v = np.full(n, self.cfg.spawn.initial_speed)
        return BicycleState(xy[:, 0].copy(), xy[:, 1].copy(), heading + heading_error, v, np.zeros(n))

    def _vehicles(self) -> tuple:
        """:class:`VehicleTable` of this simulation (and its collision tracker), as the snapshot kernel takes it."""
        return kernel_args(
            VehicleTable(
                dims=self._dims,
                pairs=self.tracker.pair_array,
                half_width=float(self.track.half_width),
                lr_ratio=float(self.bicycle.lr_ratio),
                sumo_driven=self.sumo_driven,
            )
        )

    def _observe(self, count_collisions: bool = True) -> tuple[Snapshot, CollisionEvents]:
        n_cavs, n = self.cfg.n_cavs, len(self.ids)
        st = self.state
        g = SnapshotBlocks.empty(n, n_cavs, self.tracker.pair_array.shape[1])
        slow_raw, slow_half_length = self._slow_raw
        _snapshot_kernel(
            st.as_block(),
            self._cav_lateral_speed,
            slow_raw,
            slow_half_length,
            self._vehicle_table,
            self._frame_tables,
            tuple(g),
        )
        real = g.real
        snap = Snapshot(
            step=self.step_count,
            time=self.step_count * self.cfg.dt,
            n_cavs=n_cavs,
            ids=self.ids,
            xy=g.xy,
            heading=real[_HEADING, :n],
            speed=real[_SPEED, :n],
            lane=g.ints[_LANE, :n],
            s=real[_S, :n],
            offset=real[_OFFSET, :n],
            lane_s=real[_LANE_S, :n],
            s_on_lane=g.s_on_lane[:n],
            road_heading=real[_ROAD_HEADING, :n],
            road_curvature=real[_ROAD_CURVATURE, :n],
            lateral_speed=real[_LATERAL, :n],
            length=self._length,
            width=self._width,
            corners=g.corners,
            steering=st.delta.copy(),
            lateral_extent=g.extent,
        )
        if not count_collisions:
            return snap, CollisionEvents()
        return snap, self.tracker.update(g.flags[n_cavs:], g.flags[:n_cavs])

    def sumo_contacts(self) -> set[tuple[int, int]]:
        """SUMO's own collision reports of the last step as sorted index pairs (a cross-check)."""
        pairs = set()
        for a, b in self.sumo.collisions():
            if a in self._index and b in self._index:
                i, j = sorted((self._index[a], self._index[b]))
                pairs.add((i, j))
        return pairs
