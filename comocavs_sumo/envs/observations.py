"""Observation schemas (field -> slice, in one place) and their compiled (numba) builders.

Everything is in the ego frame (x forward, y left) and normalised to roughly [-1, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.lanes import N_LANES, NO_LANE, current_lanes
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.geometry.track import RingTrack, point_at
from comocavs_sumo.sim.snapshot import Snapshot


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
        return ObservationSchema((
            ("ego_ring_phase", 2),
            ("ego_heading_error", 1),
            ("ego_speed_steering", 2),
            ("ego_reference_path", 2 * self.reference_points),
            ("ego_reference_distance", 1),
            ("ego_boundaries_offset", 3),
            ("neighbours", per_vehicle * self.neighbours),
        ))

    def reference_distances(self, count: int | None = None) -> np.ndarray:
        count = self.reference_points if count is None else count
        return self.reference_spacing * np.arange(1, count + 1)


NEIGHBOUR_FIELDS = ("rel_x", "rel_y", "rel_heading", "speed", "lane", "distance")
"""Per-neighbour fields before its reference-path points (see ExpertObservationParams.schema); the kernels write them in this order."""
_REL_X, _REL_Y, _REL_HEADING, _SPEED, _LANE, _DISTANCE = range(len(NEIGHBOUR_FIELDS))


@njit(cache=True)
def _nearest_others(xy: np.ndarray, ego: int, m: int, chosen: np.ndarray, dist: np.ndarray) -> None:
    """The ``m`` vehicles nearest to vehicle ``ego`` (centre distance; ties to the lower index, like a stable sort) into ``chosen``/``dist``."""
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
def _write_ego_point(out: np.ndarray, at: int, px: float, py: float, ox: float, oy: float, c: float, s: float, scale: float) -> None:
    """Point (px, py) in the frame of an ego at (ox, oy) with heading cos c, sin s, divided by ``scale``, into out[at], out[at + 1]."""
    dx, dy = px - ox, py - oy
    out[at] = (c * dx + s * dy) / scale
    out[at + 1] = (c * dy - s * dx) / scale


@njit(cache=True)
def _write_ring_pose(o: np.ndarray, at_phase: int, at_heading_error: int, s: float, ring_length: float, heading: float, road_heading: float) -> None:
    """The ego's ring phase (cos, sin) and heading error against the road (per pi), shared by both observations."""
    phase = 2.0 * np.pi * s / ring_length
    o[at_phase], o[at_phase + 1] = math.cos(phase), math.sin(phase)
    o[at_heading_error] = wrap_angle(heading - road_heading) / np.pi


@njit(cache=True)
def _write_neighbour(
    o: np.ndarray, at: int, i: int, j: int, d: float, xy: np.ndarray, heading: np.ndarray, speed: np.ndarray, lane: np.ndarray,
    c: float, sn: float, v_max: float, sensing: float,
) -> None:
    """The NEIGHBOUR_FIELDS of vehicle ``j`` seen from ego ``i`` (cos c, sin sn of its heading) at distance ``d``, from ``o[at]`` on."""
    _write_ego_point(o, at + _REL_X, xy[j, 0], xy[j, 1], xy[i, 0], xy[i, 1], c, sn, sensing)
    o[at + _REL_HEADING] = wrap_angle(heading[j] - heading[i]) / np.pi
    o[at + _SPEED] = speed[j] / v_max
    o[at + _LANE] = lane_code(lane[j])
    o[at + _DISTANCE] = d / sensing


@njit(cache=True)
def lane_code(lane: int) -> float:
    """Paper lane as an observation value: left +1, right -1, off the road 0."""
    return 0.0 if lane == NO_LANE else 1.0 - 2.0 * lane


@njit(cache=True)
def _expert_kernel(
    xy: np.ndarray, heading: np.ndarray, speed: np.ndarray, lane: np.ndarray, s: np.ndarray, road_heading: np.ndarray, offset: np.ndarray,
    s_on_lane: np.ndarray, steering: np.ndarray, target: np.ndarray, lane_lines: tuple, geometry: np.ndarray, ref_d: np.ndarray,
    nref_d: np.ndarray, scales: np.ndarray, starts: np.ndarray, k: int, obs: np.ndarray,
) -> None:
    """Compiled :meth:`ExpertObservationBuilder.build` into ``obs`` (n_cavs, size), zero-filled by the caller.

    ``geometry`` = (ring length, lane width, half road width, lane 0 centre offset, lane 1 centre
    offset); ``scales`` = (v_max, steer_max, reference scale, sensing range); ``starts`` the
    schema's field offsets in order.
    """
    ring_length, lane_width, half_width = geometry[0], geometry[1], geometry[2]
    v_max, steer_max, ref_scale, sensing = scales[0], scales[1], scales[2], scales[3]
    n, v = obs.shape[0], xy.shape[0]
    per = len(NEIGHBOUR_FIELDS) + 2 * len(nref_d)
    m = min(k, v - 1)
    chosen, dist = np.empty(max(m, 1), dtype=np.int64), np.empty(max(m, 1))
    for i in range(n):
        o = obs[i]
        c, sn = math.cos(heading[i]), math.sin(heading[i])
        _write_ring_pose(o, starts[0], starts[1], s[i], ring_length, heading[i], road_heading[i])
        o[starts[2]], o[starts[2] + 1] = speed[i] / v_max, steering[i] / steer_max
        tl = target[i]
        for r in range(len(ref_d)):
            px, py = point_at(s_on_lane[i, tl] + ref_d[r], lane_lines[tl])
            _write_ego_point(o, starts[3] + 2 * r, px, py, xy[i, 0], xy[i, 1], c, sn, ref_scale)
        o[starts[4]] = (offset[i] - geometry[3 + tl]) / lane_width
        b = starts[5]
        o[b], o[b + 1], o[b + 2] = (half_width - offset[i]) / lane_width, (half_width + offset[i]) / lane_width, offset[i] / half_width
        for q in range(k):
            o[starts[6] + q * per + _DISTANCE] = 1.0  # "nobody there"
        if m <= 0:
            continue
        _nearest_others(xy, i, m, chosen, dist)
        for q in range(m):
            j, d = chosen[q], dist[q]
            if d > sensing:
                continue
            at = starts[6] + q * per
            _write_neighbour(o, at, i, j, d, xy, heading, speed, lane, c, sn, v_max, sensing)
            # Each vehicle's own reference path: a CAV's target lane, a slow vehicle's lane.
            own = target[j] if j < n else (0 if lane[j] == NO_LANE else lane[j])
            for r in range(len(nref_d)):
                px, py = point_at(s_on_lane[j, own] + nref_d[r], lane_lines[own])
                _write_ego_point(o, at + len(NEIGHBOUR_FIELDS) + 2 * r, px, py, xy[i, 0], xy[i, 1], c, sn, sensing)


class ExpertObservationBuilder:
    """Builds the (n_cavs, 57) low-level observations of all CAVs of a snapshot at once."""

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, params: ExpertObservationParams | None = None) -> None:
        self.track = track
        self.cfg = cfg
        self.p = params or ExpertObservationParams()
        self.schema = self.p.schema()
        self.size = self.schema.size
        self._ref_d = self.p.reference_distances()
        self._nref_d = self.p.reference_distances(self.p.neighbour_reference_points)
        # What the compiled kernel reads, in its order.
        self._lane_lines = track.lane_point_tables
        self._geometry = np.array([track.length, track.lane_width, track.half_width, *track.lane_centre_offset])
        self._scales = np.array([cfg.cav.v_max, cfg.cav.steer_max, self.p.reference_scale, self.p.sensing_range])
        self._starts = np.array([sl.start for sl in self.schema.slices().values()], dtype=np.int64)

    def build(self, snap: Snapshot, target_lane: np.ndarray) -> np.ndarray:
        """Observations of every CAV; ``target_lane`` (n_cavs,) is the lane each CAV's reference path follows (compiled: :func:`_expert_kernel`)."""
        obs = np.zeros((snap.n_cavs, self.size), dtype=np.float32)
        _expert_kernel(
            snap.xy, snap.heading, snap.speed, snap.lane, snap.s, snap.road_heading, snap.offset, snap.s_on_lane, snap.steering,
            np.asarray(target_lane, dtype=np.int64), self._lane_lines, self._geometry, self._ref_d, self._nref_d, self._scales, self._starts,
            self.p.neighbours, obs,
        )
        return obs


@dataclass(frozen=True)
class GateObservationParams:
    """Sizes and scales of the high-level (gate) observation; the defaults give the paper's length 33."""

    neighbours: int = 4
    sensing_range: float = 3.0
    """Vehicles farther than this (m, centre to centre) are not observed; also the position scale."""

    def schema(self) -> ObservationSchema:
        return ObservationSchema((
            ("ego_ring_phase", 2),
            ("ego_heading_error", 1),
            ("ego_speed", 1),
            ("ego_target_lane", 1),
            ("neighbours", len(GATE_NEIGHBOUR_FIELDS) * self.neighbours),
        ))


GATE_NEIGHBOUR_FIELDS = ("rel_x", "rel_y", "rel_heading", "speed", "lane", "distance", "is_ahead")
"""Per-neighbour fields of the gate observation (the entity tokens of the gate's backbones); the first six as in NEIGHBOUR_FIELDS."""
_IS_AHEAD = GATE_NEIGHBOUR_FIELDS.index("is_ahead")


@njit(cache=True)
def _gate_kernel(
    xy: np.ndarray, heading: np.ndarray, speed: np.ndarray, lane: np.ndarray, s: np.ndarray, road_heading: np.ndarray, target: np.ndarray,
    ring_length: float, v_max: float, sensing: float, starts: np.ndarray, k: int, obs: np.ndarray,
) -> None:
    """Compiled :meth:`GateObservationBuilder.build` into ``obs`` (n_cavs, size), zero-filled by the caller."""
    n, v = obs.shape[0], xy.shape[0]
    per = len(GATE_NEIGHBOUR_FIELDS)
    m = min(k, v - 1)
    chosen, dist = np.empty(max(m, 1), dtype=np.int64), np.empty(max(m, 1))
    for i in range(n):
        o = obs[i]
        c, sn = math.cos(heading[i]), math.sin(heading[i])
        _write_ring_pose(o, starts[0], starts[1], s[i], ring_length, heading[i], road_heading[i])
        o[starts[2]] = speed[i] / v_max
        o[starts[3]] = lane_code(target[i])
        for q in range(k):
            o[starts[4] + q * per + _DISTANCE] = 1.0  # "nobody there"
        if m <= 0:
            continue
        _nearest_others(xy, i, m, chosen, dist)
        for q in range(m):
            j, d = chosen[q], dist[q]
            if d > sensing:
                continue
            at = starts[4] + q * per
            _write_neighbour(o, at, i, j, d, xy, heading, speed, lane, c, sn, v_max, sensing)
            o[at + _IS_AHEAD] = 1.0 if (s[j] - s[i]) % ring_length < 0.5 * ring_length else 0.0


class GateObservationBuilder:
    """Builds the (n_cavs, 33) high-level observations of all CAVs of a snapshot at once."""

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, params: GateObservationParams | None = None) -> None:
        self.track = track
        self.cfg = cfg
        self.p = params or GateObservationParams()
        self.schema = self.p.schema()
        self.size = self.schema.size
        self._starts = np.array([sl.start for sl in self.schema.slices().values()], dtype=np.int64)

    def build(self, snap: Snapshot, target_lane: np.ndarray) -> np.ndarray:
        """Observations of every CAV; ``target_lane`` is each CAV's current target lane (the gate's last decision).

        The ego's lane is the target lane, not the lane its box is in: the rewards (lane change,
        risky or safe lane) depend on it, so without it the observation would not say what the
        last decision was, and a lane change in progress would look like the lane it leaves.
        Compiled: :func:`_gate_kernel`.
        """
        obs = np.zeros((snap.n_cavs, self.size), dtype=np.float32)
        _gate_kernel(
            snap.xy, snap.heading, snap.speed, snap.lane, snap.s, snap.road_heading, np.asarray(target_lane, dtype=np.int64),
            self.track.length, self.cfg.cav.v_max, self.p.sensing_range, self._starts, self.p.neighbours, obs,
        )
        return obs


def monolithic_schema(expert: ExpertObservationParams, gate: GateObservationParams) -> ObservationSchema:
    """Fields of :class:`MonolithicObservationBuilder`'s observation, prefixed by the part they come from."""
    fields = [(f"lane{lane}_{name}", k) for lane in range(N_LANES) for name, k in expert.schema().fields]
    fields += [(f"gate_{name}", k) for name, k in gate.schema().fields]
    return ObservationSchema(tuple(fields))


class MonolithicObservationBuilder:
    """The monolithic policy's observation: the low-level one towards lane 0, then towards lane 1, then the high-level one.

    With the default settings its length is 57 + 57 + 33 = 147.
    """

    def __init__(
        self, track: RingTrack, cfg: ScenarioConfig, expert_params: ExpertObservationParams | None = None,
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
