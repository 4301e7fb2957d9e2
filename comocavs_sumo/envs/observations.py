"""Observation schemas (field -> slice, in one place) and their vectorised builders.

Everything is in the ego frame (x forward, y left) and normalised to roughly [-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.cosim import Snapshot
from comocavs_sumo.lanes import N_LANES, NO_LANE, current_lanes
from comocavs_sumo.track import RingTrack
from comocavs_sumo.units import wrap_angle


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
"""Per-neighbour fields before its reference-path points (see ExpertObservationParams.schema)."""


def _to_ego(points: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Points (n, ..., 2) in the frame of each ego (origin (n, 2), heading (n,))."""
    shape = (len(origin),) + (1,) * (points.ndim - 2)
    c, s = np.cos(heading).reshape(shape), np.sin(heading).reshape(shape)
    dx = points[..., 0] - origin[:, 0].reshape(shape)
    dy = points[..., 1] - origin[:, 1].reshape(shape)
    out = np.empty(points.shape)
    out[..., 0] = c * dx + s * dy
    out[..., 1] = c * dy - s * dx
    return out


def lane_code(lane: np.ndarray) -> np.ndarray:
    """Paper lane as an observation value: left +1, right -1, off the road 0."""
    lane = np.asarray(lane)
    return np.where(lane == NO_LANE, 0.0, 1.0 - 2.0 * lane)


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

    def reference_points(self, snap: Snapshot, lanes: np.ndarray, rows: np.ndarray, distances: np.ndarray) -> np.ndarray:
        """Points (len(rows), K, 2) on each vehicle's lane ``lanes`` ahead of the foot point of vehicle ``rows``."""
        lane_s = snap.s_on_lane[rows, lanes]
        return self.track.lane_points_ahead(lanes, lane_s, distances)

    def build(self, snap: Snapshot, target_lane: np.ndarray) -> np.ndarray:
        """Observations of every CAV; ``target_lane`` (n_cavs,) is the lane each CAV's reference path follows."""
        p, t, cfg = self.p, self.track, self.cfg
        n = snap.n_cavs
        rows = np.arange(n)
        target = np.asarray(target_lane, dtype=int)
        xy, heading = snap.xy[:n], snap.heading[:n]
        obs = np.zeros((n, self.size), dtype=np.float32)
        sl = self.schema.slices()
        phase = 2.0 * np.pi * snap.s[:n] / t.length
        obs[:, sl["ego_ring_phase"]] = np.stack([np.cos(phase), np.sin(phase)], axis=1)
        obs[:, sl["ego_heading_error"]] = (wrap_angle(heading - snap.road_heading[:n]) / np.pi)[:, None]
        obs[:, sl["ego_speed_steering"]] = np.stack([snap.speed[:n] / cfg.cav.v_max, snap.steering / cfg.cav.steer_max], axis=1)
        ref = _to_ego(self.reference_points(snap, target, rows, self._ref_d), xy, heading) / p.reference_scale
        obs[:, sl["ego_reference_path"]] = ref.reshape(n, -1)
        offset = snap.offset[:n]
        obs[:, sl["ego_reference_distance"]] = ((offset - t.lane_centre_offset[target]) / t.lane_width)[:, None]
        obs[:, sl["ego_boundaries_offset"]] = np.stack(
            [(t.half_width - offset) / t.lane_width, (t.half_width + offset) / t.lane_width, offset / t.half_width], axis=1
        )
        obs[:, sl["neighbours"]] = self._neighbours(snap, target).reshape(n, -1)
        return obs

    def _neighbours(self, snap: Snapshot, target: np.ndarray) -> np.ndarray:
        p = self.p
        n, v = snap.n_cavs, snap.n_vehicles
        k = p.neighbours
        per = len(NEIGHBOUR_FIELDS) + 2 * p.neighbour_reference_points
        out = np.zeros((n, k, per))
        out[:, :, NEIGHBOUR_FIELDS.index("distance")] = 1.0  # "nobody there"
        if v < 2 or k == 0:
            return out
        dist = np.hypot(*(snap.xy[None, :, :] - snap.xy[:n, None, :]).transpose(2, 0, 1))
        dist[np.arange(n), np.arange(n)] = np.inf
        m = min(k, v - 1)
        nearest = np.argsort(dist, axis=1, kind="stable")[:, :m]  # (n, m)
        d = np.take_along_axis(dist, nearest, axis=1)
        seen = d <= p.sensing_range
        heading = snap.heading[:n]
        rel = _to_ego(snap.xy[nearest], snap.xy[:n], heading) / p.sensing_range
        # Each vehicle's own reference path: a CAV's target lane, a slow vehicle's lane.
        lanes_all = np.concatenate([target, np.where(snap.lane[n:] == NO_LANE, 0, snap.lane[n:])]).astype(int)
        flat = nearest.reshape(-1)
        nref = self.reference_points(snap, lanes_all[flat], flat, self._nref_d).reshape(n, m, -1, 2)
        nref = _to_ego(nref, snap.xy[:n], heading) / p.sensing_range
        feats = np.concatenate(
            [
                rel,
                (wrap_angle(snap.heading[nearest] - heading[:, None]) / np.pi)[..., None],
                (snap.speed[nearest] / self.cfg.cav.v_max)[..., None],
                lane_code(snap.lane[nearest])[..., None],
                (d / p.sensing_range)[..., None],
                nref.reshape(n, m, -1),
            ],
            axis=2,
        )
        out[:, :m] = np.where(seen[..., None], feats, out[:, :m])
        return out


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
"""Per-neighbour fields of the gate observation (the entity tokens of the gate's backbones)."""


class GateObservationBuilder:
    """Builds the (n_cavs, 33) high-level observations of all CAVs of a snapshot at once."""

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, params: GateObservationParams | None = None) -> None:
        self.track = track
        self.cfg = cfg
        self.p = params or GateObservationParams()
        self.schema = self.p.schema()
        self.size = self.schema.size

    def build(self, snap: Snapshot, target_lane: np.ndarray) -> np.ndarray:
        """Observations of every CAV; ``target_lane`` is each CAV's current target lane (the gate's last decision).

        The ego's lane is the target lane, not the lane its box is in: the rewards (lane change,
        risky or safe lane) depend on it, so without it the observation would not say what the
        last decision was, and a lane change in progress would look like the lane it leaves.
        """
        p, t = self.p, self.track
        n, v = snap.n_cavs, snap.n_vehicles
        obs = np.zeros((n, self.size), dtype=np.float32)
        sl = self.schema.slices()
        phase = 2.0 * np.pi * snap.s[:n] / t.length
        obs[:, sl["ego_ring_phase"]] = np.stack([np.cos(phase), np.sin(phase)], axis=1)
        obs[:, sl["ego_heading_error"]] = (wrap_angle(snap.heading[:n] - snap.road_heading[:n]) / np.pi)[:, None]
        obs[:, sl["ego_speed"]] = (snap.speed[:n] / self.cfg.cav.v_max)[:, None]
        obs[:, sl["ego_target_lane"]] = lane_code(np.asarray(target_lane, dtype=int))[:, None]
        k = p.neighbours
        per = len(GATE_NEIGHBOUR_FIELDS)
        out = np.zeros((n, k, per))
        out[:, :, GATE_NEIGHBOUR_FIELDS.index("distance")] = 1.0  # "nobody there"
        m = min(k, v - 1)
        if m > 0:
            dist = np.hypot(*(snap.xy[None, :, :] - snap.xy[:n, None, :]).transpose(2, 0, 1))
            dist[np.arange(n), np.arange(n)] = np.inf
            nearest = np.argsort(dist, axis=1, kind="stable")[:, :m]
            d = np.take_along_axis(dist, nearest, axis=1)
            rel = _to_ego(snap.xy[nearest], snap.xy[:n], snap.heading[:n])
            ahead = np.mod(snap.s[nearest] - snap.s[:n, None], t.length) < 0.5 * t.length
            feats = np.concatenate(
                [
                    rel / p.sensing_range,
                    (wrap_angle(snap.heading[nearest] - snap.heading[:n, None]) / np.pi)[..., None],
                    (snap.speed[nearest] / self.cfg.cav.v_max)[..., None],
                    lane_code(snap.lane[nearest])[..., None],
                    (d / p.sensing_range)[..., None],
                    ahead[..., None].astype(float),
                ],
                axis=2,
            )
            out[:, :m] = np.where((d <= p.sensing_range)[..., None], feats, out[:, :m])
        obs[:, sl["neighbours"]] = out.reshape(n, -1)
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
