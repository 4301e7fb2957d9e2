"""Observation schemas (field -> slice, in one place) and their compiled (numba) builders.

Everything is in the ego frame (x forward, y left) and normalised to roughly [-1, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.lanes import N_LANES, NO_LANE, current_lanes
from comocavs_sumo.base.tables import kernel_args
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.geometry.track import PointTable, RingTrack, lane_point_tables, point_at
from comocavs_sumo.sim.snapshot import Snapshot, SnapshotArrays


@dataclass(frozen=True)
class ObservationSchema:
    """Named fields of a flat observation vector, in order."""

    fields: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        return sum(n for _, n in self.fields)

    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, n in self.fields:
            out[name] = slice(start, start + n)
            start += n
        return out

    def to_dict(self) -> dict[str, int]:
        return dict(self.fields)


@dataclass(frozen=True)
class ExpertObservationParams:
    """Sizes and scales of the low-level (expert) observation; the defaults give the paper's length 57."""

    reference_points: int = 6
    """Points of the ego's short-term reference path."""
    reference_spacing: float = 0.1
    """Arc length (m) between reference points; the first lies this far ahead."""
    neighbours: int = 3
    """Nearest surrounding vehicles observed."""
    neighbour_reference_points: int = 3
    sensing_range: float = 2.0
    """Vehicles farther than this (m, centre to centre) are not observed; also the position scale."""
    reference_scale: float = 0.6
    """Position scale (m) of the ego's reference-path points."""

    def schema(self) -> ObservationSchema:
        per_vehicle = 2 + 1 + 1 + 1 + 1 + 2 * self.neighbour_reference_points
        return ObservationSchema(
            (
                ("ego_ring_phase", 2),
                ("ego_heading_error", 1),
                ("ego_speed_steering", 2),
                ("ego_reference_path", 2 * self.reference_points),
                ("ego_reference_distance", 1),
                ("ego_boundaries_offset", 3),
                ("neighbours", per_vehicle * self.neighbours),
            )
        )

    def reference_distances(self, count: int | None = None) -> np.ndarray:
        count = self.reference_points if count is None else count
        return self.reference_spacing * np.arange(1, count + 1)


NEIGHBOUR_FIELDS = ("rel_x", "rel_y", "rel_heading", "speed", "lane", "distance")
"""Per-neighbour fields before its reference-path points (see ExpertObservationParams.schema); the kernels write them in
this order."""
_REL_X, _REL_Y, _REL_HEADING, _SPEED, _LANE, _DISTANCE = range(len(NEIGHBOUR_FIELDS))


@njit(cache=True)
def _nearest_others(xy: np.ndarray, ego: int, m: int, chosen: np.ndarray, dist: np.ndarray) -> None:
    """The ``m`` vehicles nearest to vehicle ``ego`` (centre distance; ties to the lower index, like a stable sort)
    into ``chosen``/``dist``."""
    for r in range(m):
        best, best_d = -1, np.inf
        for j in range(xy.shape[0]):
            if j == ego:
                continue
            taken = False
            for q in range(r):
                taken |= chosen[q] == j
            if taken:
                continue
            d = math.hypot(xy[j, 0] - xy[ego, 0], xy[j, 1] - xy[ego, 1])
            if d < best_d or best < 0:
                best, best_d = j, d
        chosen[r], dist[r] = best, best_d


@njit(cache=True)
def _write_ego_point(
    out: np.ndarray, at: int, px: float, py: float, ox: float, oy: float, c: float, s: float, scale: float
) -> None:
    """Point (px, py) in the frame of an ego at (ox, oy) with heading cos c, sin s, divided by ``scale``, into
    out[at], out[at + 1]."""
    dx, dy = px - ox, py - oy
    out[at] = (c * dx + s * dy) / scale
    out[at + 1] = (c * dy - s * dx) / scale


@njit(cache=True)
def _write_ring_pose(
    o: np.ndarray,
    at_phase: int,
    at_heading_error: int,
    s: float,
    ring_length: float,
    heading: float,
    road_heading: float,
) -> None:
    """The ego's ring phase (cos, sin) and heading error against the road (per pi), shared by both observations."""
    phase = 2.0 * np.pi * s / ring_length
    o[at_phase], o[at_phase + 1] = math.cos(phase), math.sin(phase)
    o[at_heading_error] = wrap_angle(heading - road_heading) / np.pi


@njit(cache=True, inline="always")  # inlined: a call would copy and reference-count all 11 snapshot arrays
def _write_neighbour(
    o: np.ndarray,
    at: int,
    i: int,
    j: int,
    d: float,
    snap: SnapshotArrays,
    c: float,
    sn: float,
    v_max: float,
    sensing: float,
) -> None:
    """The NEIGHBOUR_FIELDS of vehicle ``j`` seen from ego ``i`` (cos c, sin sn of its heading) at distance ``d``,
    from ``o[at]`` on."""
    xy = snap.xy
    _write_ego_point(o, at + _REL_X, xy[j, 0], xy[j, 1], xy[i, 0], xy[i, 1], c, sn, sensing)
    o[at + _REL_HEADING] = wrap_angle(snap.heading[j] - snap.heading[i]) / np.pi
    o[at + _SPEED] = snap.speed[j] / v_max
    o[at + _LANE] = lane_code(snap.lane[j])
    o[at + _DISTANCE] = d / sensing


@njit(cache=True)
def lane_code(lane: int) -> float:
    """Paper lane as an observation value: left +1, right -1, off the road 0."""
    return 0.0 if lane == NO_LANE else 1.0 - 2.0 * lane


ExpertFieldStarts = NamedTuple(
    "ExpertFieldStarts", [(name, int) for name, _ in ExpertObservationParams().schema().fields]
)
"""Where each field of :meth:`ExpertObservationParams.schema` starts in the flat vector (named as the schema)."""


class ExpertObservationTable(NamedTuple):
    """What :func:`_expert_kernel` reads besides the snapshot: the track's lanes, the scales and the layout."""

    lane_points: tuple[PointTable, ...]
    ring_length: float
    lane_width: float
    half_width: float
    lane_centre_offset: np.ndarray
    """Offset of each paper lane's centre line from the dashed line."""
    v_max: float
    steer_max: float
    reference_scale: float
    sensing_range: float
    reference_distances: np.ndarray
    """Arc lengths ahead of the ego's reference-path points."""
    neighbour_reference_distances: np.ndarray
    neighbours: int
    starts: ExpertFieldStarts


@njit(cache=True)
def _expert_kernel(snap: tuple, target: np.ndarray, table: tuple, obs: np.ndarray) -> None:
    """Compiled :meth:`ExpertObservationBuilder.build` into ``obs`` (n_cavs, size), zero-filled by the caller.

    ``snap`` and ``table`` have the fields of :class:`SnapshotArrays` and :class:`ExpertObservationTable`.
    """
    snap, table = SnapshotArrays(*snap), ExpertObservationTable(*table)
    at, lines = ExpertFieldStarts(*table.starts), lane_point_tables(table.lane_points)
    xy, heading, s_on_lane, offset = snap.xy, snap.heading, snap.s_on_lane, snap.offset
    lane_width, half_width, sensing = table.lane_width, table.half_width, table.sensing_range
    ref_d, nref_d, k = table.reference_distances, table.neighbour_reference_distances, table.neighbours
    n, v = obs.shape[0], xy.shape[0]
    per = len(NEIGHBOUR_FIELDS) + 2 * len(nref_d)
    m = min(k, v - 1)
    chosen, dist = np.empty(max(m, 1), dtype=np.int64), np.empty(max(m, 1))
    for i in range(n):
        o = obs[i]
        c, sn = math.cos(heading[i]), math.sin(heading[i])
        _write_ring_pose(
            o, at.ego_ring_phase, at.ego_heading_error, snap.s[i], table.ring_length, heading[i], snap.road_heading[i]
        )
        o[at.ego_speed_steering], o[at.ego_speed_steering + 1] = (
            snap.speed[i] / table.v_max,
            snap.steering[i] / table.steer_max,
        )
        tl = target[i]
        for r in range(len(ref_d)):
            px, py = point_at(s_on_lane[i, tl] + ref_d[r], lines[tl])
            _write_ego_point(o, at.ego_reference_path + 2 * r, px, py, xy[i, 0], xy[i, 1], c, sn, table.reference_scale)
        o[at.ego_reference_distance] = (offset[i] - table.lane_centre_offset[tl]) / lane_width
        b = at.ego_boundaries_offset
        o[b], o[b + 1], o[b + 2] = (
            (half_width - offset[i]) / lane_width,
            (half_width + offset[i]) / lane_width,
            offset[i] / half_width,
        )
        for q in range(k):
            o[at.neighbours + q * per + _DISTANCE] = 1.0  # "nobody there"
        if m <= 0:
            continue
        _nearest_others(xy, i, m, chosen, dist)
        for q in range(m):
            j, d = chosen[q], dist[q]
            if d > sensing:
                continue
            first = at.neighbours + q * per
            _write_neighbour(o, first, i, j, d, snap, c, sn, table.v_max, sensing)
            # Each vehicle's own reference path: a CAV's target lane, a slow vehicle's lane.
            own = target[j] if j < n else (0 if snap.lane[j] == NO_LANE else snap.lane[j])
            for r in range(len(nref_d)):
                px, py = point_at(s_on_lane[j, own] + nref_d[r], lines[own])
                _write_ego_point(o, first + len(NEIGHBOUR_FIELDS) + 2 * r, px, py, xy[i, 0], xy[i, 1], c, sn, sensing)


class ExpertObservationBuilder:
    """Builds the (n_cavs, 57) low-level observations of all CAVs of a snapshot at once."""

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, params: ExpertObservationParams | None = None) -> None:
        self.track = track
        self.cfg = cfg
        self.p = params or ExpertObservationParams()
        self.schema = self.p.schema()
        self.size = self.schema.size
        self._table = kernel_args(
            ExpertObservationTable(
                lane_points=track.lane_point_tables,
                ring_length=float(track.length),
                lane_width=float(track.lane_width),
                half_width=float(track.half_width),
                lane_centre_offset=track.lane_centre_offset,
                v_max=float(cfg.cav.v_max),
                steer_max=float(cfg.cav.steer_max),
                reference_scale=float(self.p.reference_scale),
                sensing_range=float(self.p.sensing_range),
                reference_distances=self.p.reference_distances(),
                neighbour_reference_distances=self.p.reference_distances(self.p.neighbour_reference_points),
                neighbours=int(self.p.neighbours),
                starts=ExpertFieldStarts(**{name: sl.start for name, sl in self.schema.slices().items()}),
            )
        )

    def build(self, snap: Snapshot, target_lane: np.ndarray) -> np.ndarray:
        """Observations of every CAV; ``target_lane`` (n_cavs,) is the lane each CAV's reference path follows
        (compiled: :func:`_expert_kernel`)."""
        obs = np.zeros((snap.n_cavs, self.size), dtype=np.float32)
        _expert_kernel(snap.arrays(), np.asarray(target_lane, dtype=np.int64), self._table, obs)
        return obs


@dataclass(frozen=True)
class GateObservationParams:
    """Sizes and scales of the high-level (gate) observation; the defaults give the paper's length 33."""

    neighbours: int = 4
    sensing_range: float = 3.0
    """Vehicles farther than this (m, centre to centre) are not observed; also the position scale."""

    def schema(self) -> ObservationSchema:
        return ObservationSchema(
            (
                ("ego_ring_phase", 2),
                ("ego_heading_error", 1),
                ("ego_speed", 1),
                ("ego_target_lane", 1),
                ("neighbours", len(GATE_NEIGHBOUR_FIELDS) * self.neighbours),
            )
        )


GATE_NEIGHBOUR_FIELDS = ("rel_x", "rel_y", "rel_heading", "speed", "lane", "distance", "is_ahead")
"""Per-neighbour fields of the gate observation (the entity tokens of the gate's backbones); the first six as in
NEIGHBOUR_FIELDS."""
_IS_AHEAD = GATE_NEIGHBOUR_FIELDS.index("is_ahead")

FIELD_MEANINGS = {
    "ego_ring_phase": "cos and sin of the ego's progress around the ring (2 pi x arc length / ring length)",
    "ego_heading_error": "the ego's heading minus the road's, wrapped, per pi",
    "ego_speed_steering": "speed per `cav.v_max`; steering angle per `cav.steer_max`",
    "ego_speed": "speed per `cav.v_max`",
    "ego_target_lane": "the gate's last decision as a lane code (+1 lane 0, the left; -1 lane 1)",
    "ego_reference_path": "the next `reference_points` points of the target lane's centre line, `reference_spacing` "
    "apart, in the ego frame (x ahead, y to the left), per `reference_scale` (m)",
    "ego_reference_distance": "offset from the target lane's centre line, per lane width",
    "ego_boundaries_offset": "distance to each solid boundary (half road width -/+ offset) per lane width, and the "
    "offset from the dashed line per half road width",
    "neighbours": "the `neighbours` nearest vehicles within `sensing_range` (centre to centre), the fields below each; "
    "an empty slot is zeros with distance 1",
}
"""What each observation field means, in its units (the documentation's environment reference is made from it)."""
NEIGHBOUR_FIELD_MEANINGS = {
    "rel_x": "its position ahead of the ego, per `sensing_range`",
    "rel_y": "its position to the ego's left, per `sensing_range`",
    "rel_heading": "its heading minus the ego's, wrapped, per pi",
    "speed": "its speed per `cav.v_max`",
    "lane": "its lane code: +1 lane 0 (left), -1 lane 1 (right), 0 off the road",
    "distance": "centre-to-centre distance per `sensing_range` (1: nobody there)",
    "is_ahead": "1 when it is ahead of the ego along the ring (within half a ring), else 0",
    "reference_points": "(experts) its own next `neighbour_reference_points` reference-path points (a CAV's target "
    "lane, a slow vehicle's lane), in the ego frame per `sensing_range`",
}
"""What each per-neighbour field means (``NEIGHBOUR_FIELDS``, ``GATE_NEIGHBOUR_FIELDS``)."""


GateFieldStarts = NamedTuple("GateFieldStarts", [(name, int) for name, _ in GateObservationParams().schema().fields])
"""Where each field of :meth:`GateObservationParams.schema` starts in the flat vector (named as the schema's fields)."""


class GateObservationTable(NamedTuple):
    """What :func:`_gate_kernel` reads besides the snapshot."""

    ring_length: float
    v_max: float
    sensing_range: float
    neighbours: int
    starts: GateFieldStarts


@njit(cache=True)
def _gate_kernel(snap: tuple, target: np.ndarray, table: tuple, obs: np.ndarray) -> None:
    """Compiled :meth:`GateObservationBuilder.build` into ``obs`` (n_cavs, size), zero-filled by the caller.

    ``snap`` and ``table`` have the fields of :class:`SnapshotArrays` and :class:`GateObservationTable`.
    """
    snap, table = SnapshotArrays(*snap), GateObservationTable(*table)
    at, s, heading = GateFieldStarts(*table.starts), snap.s, snap.heading
    ring_length, sensing, k = table.ring_length, table.sensing_range, table.neighbours
    n, v = obs.shape[0], snap.xy.shape[0]
    per = len(GATE_NEIGHBOUR_FIELDS)
    m = min(k, v - 1)
    chosen, dist = np.empty(max(m, 1), dtype=np.int64), np.empty(max(m, 1))
    for i in range(n):
        o = obs[i]
        c, sn = math.cos(heading[i]), math.sin(heading[i])
        _write_ring_pose(
            o, at.ego_ring_phase, at.ego_heading_error, s[i], ring_length, heading[i], snap.road_heading[i]
        )
        o[at.ego_speed] = snap.speed[i] / table.v_max
        o[at.ego_target_lane] = lane_code(target[i])
        for q in range(k):
            o[at.neighbours + q * per + _DISTANCE] = 1.0  # "nobody there"
        if m <= 0:
            continue
        _nearest_others(snap.xy, i, m, chosen, dist)
        for q in range(m):
            j, d = chosen[q], dist[q]
            if d > sensing:
                continue
            first = at.neighbours + q * per
            _write_neighbour(o, first, i, j, d, snap, c, sn, table.v_max, sensing)
            o[first + _IS_AHEAD] = 1.0 if (s[j] - s[i]) % ring_length < 0.5 * ring_length else 0.0


class GateObservationBuilder:
    """Builds the (n_cavs, 33) high-level observations of all CAVs of a snapshot at once."""

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, params: GateObservationParams | None = None) -> None:
        self.track = track
        self.cfg = cfg
        self.p = params or GateObservationParams()
        self.schema = self.p.schema()
        self.size = self.schema.size
        self._table = kernel_args(
            GateObservationTable(
                ring_length=float(track.length),
                v_max=float(cfg.cav.v_max),
                sensing_range=float(self.p.sensing_range),
                neighbours=int(self.p.neighbours),
                starts=GateFieldStarts(**{name: sl.start for name, sl in self.schema.slices().items()}),
            )
        )

    def build(self, snap: Snapshot, target_lane: np.ndarray) -> np.ndarray:
        """Observations of every CAV; ``target_lane`` is each CAV's current target lane (the gate's last decision).

        The ego's lane is the target lane, not the lane its box is in: the rewards (lane change,
        risky or safe lane) depend on it, so without it the observation would not say what the
        last decision was, and a lane change in progress would look like the lane it leaves.
        Compiled: :func:`_gate_kernel`.
        """
        obs = np.zeros((snap.n_cavs, self.size), dtype=np.float32)
        _gate_kernel(snap.arrays(), np.asarray(target_lane, dtype=np.int64), self._table, obs)
        return obs


def monolithic_schema(expert: ExpertObservationParams, gate: GateObservationParams) -> ObservationSchema:
    """Fields of :class:`MonolithicObservationBuilder`'s observation, prefixed by the part they come from."""
    fields = [(f"lane{lane}_{name}", k) for lane in range(N_LANES) for name, k in expert.schema().fields]
    fields += [(f"gate_{name}", k) for name, k in gate.schema().fields]
    return ObservationSchema(tuple(fields))


class MonolithicObservationBuilder:
    """The monolithic policy's observation: the low-level one towards lane 0, then towards lane 1, then the
    high-level one.

    With the default settings its length is 57 + 57 + 33 = 147.
    """

    def __init__(
        self,
        track: RingTrack,
        cfg: ScenarioConfig,
        expert_params: ExpertObservationParams | None = None,
        gate_params: GateObservationParams | None = None,
    ) -> None:
        self.low = ExpertObservationBuilder(track, cfg, expert_params)
        self.high = GateObservationBuilder(track, cfg, gate_params)
        self.schema = monolithic_schema(self.low.p, self.high.p)
        self.size = self.schema.size

    def build(self, snap: Snapshot) -> np.ndarray:
        n = snap.n_cavs
        towards = [self.low.build(snap, np.full(n, lane, dtype=int)) for lane in range(N_LANES)]
        return np.concatenate([*towards, self.high.build(snap, current_lanes(snap))], axis=1)
