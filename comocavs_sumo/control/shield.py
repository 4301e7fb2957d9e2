"""A safety shield around learned controllers: a safe-speed cap and a lane-change check.

The experts are learned, so their car following is only as good as their training; the gate's
lane choices likewise. The shield makes two kinds of mistake impossible without taking the
decisions away from the policies:

- **Speed cap** (every step): a CAV's commanded speed is capped by Krauss' safe speed behind the
  nearest vehicle ahead in any lane its box occupies or its target lane; it can always stop
  behind a leader that brakes at ``decel``. Free road leaves the command untouched.
- **Lane-change speed** (every step): while a CAV is far from its target lane's centre line it
  moves at no more than ``lane_change_speed``.
- **Edge guard** (every step, with ``edge_horizon``): the fastest speed at which, with this step's
  steering command held, no corner of the CAV's box crosses a road edge within ``edge_horizon``.
  The experts end lane changes still turned towards the far side (0.22 rad off the road's heading,
  median, when the lane-change cap lets go); released to full speed, some ran over the outer edge
  in bends.
- **Steering preview** (every step, with ``steering_preview_steps``): a steering command after which the box
  would cross a road edge (moved ahead with the bicycle model, then steered back along the road) is replaced by the
  closest reachable one that keeps it on the road. The experts taught by the fast-changing rule driver (the
  imitation teacher, which previews its own commands) need it: their steering is a little off the teacher's, and
  without it they left the road (1.33 departures per 1,000 CAV steps in the last imitation round).
- **Lane-change check** (gate decisions only): a decision to change the target lane is kept only
  when the new lane has room and the road ahead bends no more than ``max_change_curvature``;
  otherwise the CAV keeps its current target lane. The gate decides again at the next step.
  "Room" is one of two rules (``lane_change_check``):
  - ``gaps`` (what the shipped gates were trained with): flat gaps, ``min_front_gap`` ahead and,
    behind, ``min_rear_gap`` plus the closing speed times ``rear_time_gap``;
  - ``safe_speed`` (derived from the situation), by Krauss' safe speed (``headway``, ``decel``):
    behind the new lane's leader the CAV need not slow below the slower of its own and the
    leader's speed by more than one step of braking at ``decel``; the new follower may keep its
    speed, give or take that one step; and both bumper gaps stay above ``min_gap`` for
    ``lane_change_time`` at today's speeds.

With ``announced_lanes`` the CAVs tell each other their target lanes: a CAV counts in the lane it
has announced as soon as it announces it (for the speed cap behind it and for other CAVs' lane
checks), not only once its box reaches over the lane line; otherwise a follower sees a merging
CAV only when it is already half across, too late to brake at low gaps.

Everything is vectorised over CAVs; ``enabled: false`` turns all of it off (the paper's setting).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from comocavs_sumo.base.config import ScenarioConfig, VehicleParams
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.lanes import N_LANES
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.control.gaps import LaneGaps, lane_gaps
from comocavs_sumo.geometry.track import GridTable, LineTable, RingTrack, project_point
from comocavs_sumo.sim.bicycle import BicycleTable, KinematicBicycle, arc_step_one
from comocavs_sumo.sim.collisions import CORNER_SIGNS
from comocavs_sumo.sim.snapshot import Snapshot

LANE_CHANGE_CHECKS = ("gaps", "safe_speed")
_STEERING_CANDIDATES = 9
"""Reachable steering angles (evenly spaced) the steering preview tries when a command fails it."""
_SPREAD = np.linspace(0.0, 1.0, _STEERING_CANDIDATES)
_EDGE_FRACTIONS = np.array([1.0, 0.85, 0.7, 0.55, 0.4, 0.3, 0.2, 0.1, 0.05])
"""The speeds the edge guard tries, as fractions of the command, fastest first (then 0)."""


class SpeedCaps(NamedTuple):
    """Commanded speeds under the shield, and per CAV which rule lowered each."""

    speed: np.ndarray
    by_safe_speed: np.ndarray
    by_lane_change: np.ndarray
    by_edge: np.ndarray


def curve_steering(road_curvature: np.ndarray, offset: np.ndarray, cav: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """(slip angle, steering) that keep a bicycle on the curve at ``offset`` from a line of ``road_curvature``: the
    feed-forward of lane keeping."""
    kappa = road_curvature / np.maximum(1.0 - road_curvature * offset, 0.1)
    beta = np.arcsin(np.clip(kappa * cav.lr, -1.0, 1.0))
    return beta, np.arctan(np.tan(beta) * (cav.lf + cav.lr) / cav.lr)


def edge_safe_steering(
    track: RingTrack,
    bicycle: KinematicBicycle,
    snap: Snapshot,
    speed: np.ndarray,
    steering: np.ndarray,
    steps: int,
    margin: float,
    accel: float,
    top_speed: float,
) -> np.ndarray:
    """``steering``, or where it would take a corner over a road edge, the closest reachable steering that does not.

    Each CAV's box is moved ahead with the bicycle model: one step at the command (and ``speed``), then ``steps`` - 1
    steps steering its course back along the road while speeding up at ``accel`` to ``top_speed`` (more road covered:
    the check errs on the safe side). A command after which a corner comes within ``margin`` of an edge is replaced by
    the closest of a few reachable steering angles that keeps every corner inside, or, where none does, by the one
    that leaves the road least (the command itself, clipped to what is reachable, is the first of them). One compiled
    kernel for all CAVs (:func:`_previewed_steering`); the other candidates are tried only where the command fails."""
    cav = bicycle.p
    n = snap.n_cavs
    step = np.inf if cav.steer_rate_limit is None else cav.steer_rate_limit * bicycle.dt
    low = np.maximum(snap.steering[:n] - step, -cav.steer_max)
    high = np.minimum(snap.steering[:n] + step, cav.steer_max)
    nominal = np.clip(steering, low, high)
    candidates = np.concatenate([nominal[:, None], low[:, None] + (high - low)[:, None] * _SPREAD], axis=1)
    out = np.ascontiguousarray(steering, dtype=float).copy()
    _previewed_steering(
        np.ascontiguousarray(snap.xy[:n], dtype=float),
        *(np.ascontiguousarray(a[:n], dtype=float) for a in (snap.heading, snap.speed, snap.steering)),
        *(np.ascontiguousarray(a[:n], dtype=float) for a in (snap.length, snap.width)),
        np.ascontiguousarray(np.broadcast_to(np.asarray(speed, dtype=float), (n,))),
        candidates,
        (int(steps), float(accel), float(top_speed), float(cav.lf), float(cav.lr), float(track.half_width - margin)),
        bicycle.table_args,
        track.line_tables(),
        out,
    )
    return out


@njit(cache=True)
def _preview_reach(
    x: float,
    y: float,
    psi: float,
    v: float,
    delta: float,
    half_length: float,
    half_width: float,
    v_next: float,
    command: float,
    preview: tuple,
    table: BicycleTable,
    centre: LineTable,
    grid: GridTable,
) -> float:
    """The farthest any corner of one box gets from the dashed line over the preview of :func:`edge_safe_steering`,
    from the state (x, y, psi, v, delta) under the first step's commands (v_next, command)."""
    steps, accel, top_speed, lf, lr, _ = preview
    n_vertices = centre.points.shape[0]
    farthest = 0.0
    for _ in range(steps):
        x, y, psi, v, delta = arc_step_one(x, y, psi, v, delta, v_next, command, table)
        c, s = math.cos(psi), math.sin(psi)
        for k in range(4):
            lon, lat = CORNER_SIGNS[k, 0] * half_length, CORNER_SIGNS[k, 1] * half_width
            _, _, offset = project_point(x + lon * c - lat * s, y + lon * s + lat * c, centre, grid)
            farthest = max(farthest, abs(offset))
        # Then the course back along the road: the lane-keeping feed-forward plus the heading error.
        seg, f, offset = project_point(x, y, centre, grid)
        nxt = (seg + 1) % n_vertices
        h0, k0 = centre.vertex_heading[seg], centre.vertex_curvature[seg]
        road_heading = wrap_angle(h0 + f * wrap_angle(centre.vertex_heading[nxt] - h0))
        road_curvature = k0 + f * (centre.vertex_curvature[nxt] - k0)
        kappa = road_curvature / max(1.0 - road_curvature * offset, 0.1)
        beta = np.arcsin(min(max(kappa * lr, -1.0), 1.0))
        command = np.arctan(np.tan(beta) * (lf + lr) / lr) + wrap_angle(road_heading - beta - psi)
        v_next = min(v_next + accel * table.dt, top_speed)
    return farthest


@njit(cache=True)
def _previewed_steering(
    xy: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    steering: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    v_cmd: np.ndarray,
    candidates: np.ndarray,
    preview: tuple,
    bicycle: tuple,
    line: tuple,
    out: np.ndarray,
) -> None:
    """:func:`edge_safe_steering`'s choice per CAV, into ``out`` (which holds the commands): ``preview`` = steps,
    accel, top speed, lf, lr and the farthest a corner may get from the dashed line."""
    limit = preview[5]
    table, centre = BicycleTable(*bicycle), LineTable(*line)
    grid = GridTable(*centre.grid)
    excess = np.empty(candidates.shape[1])
    for i in range(candidates.shape[0]):
        hl, hw = 0.5 * length[i], 0.5 * width[i]
        x, y, psi, v, delta, v_first = xy[i, 0], xy[i, 1], heading[i], speed[i], steering[i], v_cmd[i]
        for j in range(candidates.shape[1]):
            reach = _preview_reach(x, y, psi, v, delta, hl, hw, v_first, candidates[i, j], preview, table, centre, grid)
            excess[j] = reach - limit
            if j == 0 and excess[0] <= 0.0:
                break  # the command keeps the box on the road: it stands
        if excess[0] <= 0.0:
            continue
        best, best_distance = -1, np.inf  # the safe candidate closest to the (clipped) command, the first of equals
        for j in range(1, candidates.shape[1]):
            distance = abs(candidates[i, j] - candidates[i, 0])
            if excess[j] <= 0.0 and distance < best_distance:
                best, best_distance = j, distance
        if best < 0:  # none is safe: the one that leaves the road least, the first of equals
            best = 0
            for j in range(1, candidates.shape[1]):
                if excess[j] < excess[best]:
                    best = j
        out[i] = candidates[i, best]


def krauss_safe_speed(gap: np.ndarray, v_lead: np.ndarray, v: np.ndarray, headway: float, decel: float) -> np.ndarray:
    """Krauss' safe speed: the fastest a follower at ``v`` may go ``gap`` (m, bumpers, past the kept minimum) behind a
    leader at ``v_lead`` so that it can still stop behind it when both brake at ``decel`` after ``headway``."""
    return v_lead + (gap - v_lead * headway) / ((v_lead + v) / (2.0 * decel) + headway)


@dataclass(frozen=True)
class ShieldParams:
    """Settings of the safety shield (lab metres and seconds)."""

    enabled: bool = True
    headway: float = 0.5
    """Reaction time (s) of the safe speed (Krauss' tau)."""
    decel: float = 2.0
    """Braking (m/s^2) assumed of the CAV and of its leader."""
    min_gap: float = 0.05
    """Bumper gap (m) kept to a standing leader."""
    min_front_gap: float = 0.3
    """A lane change needs this much free road (m) ahead in the new lane."""
    min_rear_gap: float = 0.2
    rear_time_gap: float = 0.5
    """... and min_rear_gap + closing speed x this time (s) behind."""
    lane_change_check: str = "gaps"
    """Which rule gives a lane change room: "gaps" (the flat gaps above) or "safe_speed" (see the module)."""
    lane_change_time: float = 1.0
    """How long (s) the "safe_speed" rule keeps both gaps open at today's speeds: the shipped experts' lane changes
    take 0.7 s (median) and 0.9 s (90th percentile) to reach the new centre line (default scenario, seeds 0-2)."""
    occupancy_margin: float = 0.01
    """A vehicle occupies a lane once its box reaches this far (m) over the lane line."""
    announced_lanes: bool = False
    """Each CAV also counts in its target lane of the last step (what it announced), see the module docstring."""
    lane_change_speed: float | None = 0.6
    """Speed cap (m/s) while a CAV is more than ``lane_change_tolerance`` from its target lane's centre
    line; None turns it off. The experts learned to merge from low speeds; at full speed they overshoot."""
    lane_change_tolerance: float = 0.03
    max_change_curvature: float | None = 1.0
    """No lane change starts where the road within ``curvature_preview`` ahead bends more sharply than this
    (1/m); None turns it off. Merging outwards in the ring's tightest bends, the experts left the road."""
    curvature_preview: float = 0.6
    """Road length (m) ahead checked for bends (about what a lane change needs at ``lane_change_speed``)."""
    steering_preview_steps: int = 0
    """Steering preview (see :func:`edge_safe_steering`): with > 0, a steering command that would take the box over a
    road edge within this many steps is replaced by the closest reachable one that does not; 0 turns it off (as the
    shipped gates were trained)."""
    steering_preview_margin: float = 0.003
    """Distance (m) the previewed corners keep from the edges."""
    steering_preview_accel: float = 2.5
    """Speed-up (m/s^2) the preview assumes after its first step."""
    edge_horizon: float | None = None
    """Look-ahead (s) of the edge guard (see the module docstring); None turns it off (as the shipped gates were
    trained)."""

    def __post_init__(self) -> None:
        if self.lane_change_check not in LANE_CHANGE_CHECKS:
            raise ConfigError(
                f"shield.lane_change_check = {self.lane_change_check!r} is not a rule; allowed: "
                f"{', '.join(LANE_CHANGE_CHECKS)}"
            )
        for name in ("headway", "decel"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"shield.{name} = {getattr(self, name)} is out of range; allowed: > 0")
        if self.lane_change_speed is not None and not self.lane_change_speed > 0:
            raise ConfigError(
                f"shield.lane_change_speed = {self.lane_change_speed} is out of range; allowed: > 0 m/s, or null (off)"
            )
        if self.edge_horizon is not None and not self.edge_horizon > 0:
            raise ConfigError(
                f"shield.edge_horizon = {self.edge_horizon} is out of range; allowed: > 0 s, or null (off)"
            )
        if self.max_change_curvature is not None and not self.max_change_curvature > 0:
            raise ConfigError(
                f"shield.max_change_curvature = {self.max_change_curvature} is out of range; allowed: > 0 1/m, or null "
                "(off)"
            )
        if not (isinstance(self.steering_preview_steps, int) and 0 <= self.steering_preview_steps <= 50):
            raise ConfigError(
                f"shield.steering_preview_steps = {self.steering_preview_steps!r} is out of range; allowed: an integer "
                "0 to 50 (0: off)"
            )
        for name in (
            "steering_preview_margin",
            "steering_preview_accel",
            "min_gap",
            "min_front_gap",
            "min_rear_gap",
            "rear_time_gap",
            "occupancy_margin",
            "lane_change_tolerance",
            "curvature_preview",
            "lane_change_time",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(f"shield.{name} = {getattr(self, name)} is out of range; allowed: >= 0")


class SafetyShield:
    """The shield of one scenario (see the module docstring)."""

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, params: ShieldParams | None = None) -> None:
        self.track = track
        self.cfg = cfg
        self.p = params or ShieldParams()
        self._preview = np.linspace(0.0, self.p.curvature_preview, 7)
        self.bicycle = KinematicBicycle(cfg.cav, cfg.dt)
        self._edge_steps = max(1, round(self.p.edge_horizon / cfg.dt)) if self.p.edge_horizon is not None else 0

    @property
    def enabled(self) -> bool:
        return self.p.enabled

    def gaps(self, snap: Snapshot, announced: np.ndarray | None = None) -> LaneGaps:
        """The gaps both rules use; ``announced`` (the CAVs' target lanes) counts only with ``announced_lanes``."""
        announced = announced if self.p.announced_lanes else None
        return lane_gaps(snap, self.track, self.p.occupancy_margin, free_speed=np.inf, announced=announced)

    def lanes(self, snap: Snapshot, gaps: LaneGaps, current: np.ndarray, chosen: np.ndarray) -> np.ndarray:
        """The target lanes after the lane-change check: ``chosen`` where changing to it is safe, else ``current``."""
        current, chosen = np.asarray(current, dtype=int), np.asarray(chosen, dtype=int)
        if not self.p.enabled:
            return chosen
        rows = np.arange(snap.n_cavs)
        if self.p.lane_change_check == "safe_speed":
            safe = self._room_by_safe_speed(snap, gaps, chosen)
        else:
            closing = np.maximum(gaps.rear_speed[rows, chosen] - snap.speed[: snap.n_cavs], 0.0)
            safe = (gaps.front_gap[rows, chosen] >= self.p.min_front_gap) & (
                gaps.rear_gap[rows, chosen] >= self.p.min_rear_gap + closing * self.p.rear_time_gap
            )
        if self.p.max_change_curvature is not None:
            ahead = snap.s[: snap.n_cavs, None] + self._preview[None, :]
            safe &= np.abs(self.track.centre.curvature_at_s(ahead)).max(axis=1) <= self.p.max_change_curvature
        return np.where((chosen == current) | safe, chosen, current)

    def open_lanes(self, snap: Snapshot, gaps: LaneGaps, current: np.ndarray) -> np.ndarray:
        """(n_cavs, N_LANES): whether :meth:`lanes` would let each CAV target each lane (its current one always)."""
        n = snap.n_cavs
        return np.stack([self.lanes(snap, gaps, current, np.full(n, lane)) == lane for lane in range(N_LANES)], axis=1)

    def _room_by_safe_speed(self, snap: Snapshot, gaps: LaneGaps, lane: np.ndarray) -> np.ndarray:
        """Per CAV, whether ``lane`` has room by the "safe_speed" rule (see the module docstring)."""
        p, n = self.p, snap.n_cavs
        rows = np.arange(n)
        v = snap.speed[:n]
        slack = p.decel * self.cfg.dt  # one step of normal braking
        front = gaps.front_gap[rows, lane] - p.min_gap
        v_lead = np.where(np.isfinite(gaps.front_speed[rows, lane]), gaps.front_speed[rows, lane], 0.0)
        rear = gaps.rear_gap[rows, lane] - p.min_gap
        v_follow = np.where(np.isfinite(gaps.rear_speed[rows, lane]), gaps.rear_speed[rows, lane], 0.0)
        t = p.lane_change_time
        ego_follows = krauss_safe_speed(front, v_lead, v, p.headway, p.decel) >= np.minimum(v, v_lead) - slack
        follower_follows = krauss_safe_speed(rear, v, v_follow, p.headway, p.decel) >= v_follow - slack
        stays_open = (front + (v_lead - v) * t >= 0.0) & (rear + (v - v_follow) * t >= 0.0)
        return (front >= 0.0) & (rear >= 0.0) & ego_follows & follower_follows & stays_open

    def speed(
        self, snap: Snapshot, gaps: LaneGaps, target_lane: np.ndarray, speed: np.ndarray, steering: np.ndarray
    ) -> np.ndarray:
        """``speed`` under every speed rule (see the module docstring)."""
        return self.capped_speed(snap, gaps, target_lane, speed, steering).speed

    def capped_speed(
        self, snap: Snapshot, gaps: LaneGaps, target_lane: np.ndarray, speed: np.ndarray, steering: np.ndarray
    ) -> SpeedCaps:
        """:meth:`speed`, and per CAV which rules lowered the command."""
        n = snap.n_cavs
        asked = np.asarray(speed, dtype=float)
        none = np.zeros(n, dtype=bool)
        if not self.p.enabled:
            return SpeedCaps(asked, none, none, none)
        p = self.p
        extent = snap.lateral_extent[:n]
        # Columns in paper lane order, as in comocavs_sumo.control.gaps: left (offset > 0), then right (turned box).
        watched = np.stack([extent[:, 1] > p.occupancy_margin, extent[:, 0] < -p.occupancy_margin], axis=1)
        watched[np.arange(n), np.asarray(target_lane, dtype=int)] = True
        gap = np.where(watched, gaps.front_gap, np.inf)
        leader = np.argmin(gap, axis=1)
        rows = np.arange(n)
        g = np.maximum(gap[rows, leader] - p.min_gap, 0.0)
        v_lead = np.where(np.isfinite(gaps.front_speed[rows, leader]), gaps.front_speed[rows, leader], 0.0)
        v_safe = krauss_safe_speed(g, v_lead, snap.speed[:n], p.headway, p.decel)
        capped = np.minimum(asked, np.maximum(v_safe, 0.0))
        by_safe_speed = capped < asked
        by_lane_change = none
        if p.lane_change_speed is not None:
            away = (
                np.abs(snap.offset[:n] - self.track.lane_centre_offset[np.asarray(target_lane, dtype=int)])
                > p.lane_change_tolerance
            )
            by_lane_change = away & (capped > p.lane_change_speed)
            capped = np.where(away, np.minimum(capped, p.lane_change_speed), capped)
        by_edge = none
        if p.edge_horizon is not None:
            on_road = self.edge_speed(snap, capped, steering)
            by_edge, capped = on_road < capped, on_road
        return SpeedCaps(capped, by_safe_speed, by_lane_change, by_edge)

    def steering(self, snap: Snapshot, speed: np.ndarray, steering: np.ndarray) -> np.ndarray:
        """``steering`` under the steering preview (unchanged with it off); ``speed`` is the capped command."""
        if not self.p.enabled or self.p.steering_preview_steps == 0:
            return steering
        return edge_safe_steering(
            self.track,
            self.bicycle,
            snap,
            speed,
            steering,
            self.p.steering_preview_steps,
            self.p.steering_preview_margin,
            self.p.steering_preview_accel,
            self.cfg.cav.v_max,
        )

    def edge_speed(self, snap: Snapshot, speed: np.ndarray, steering: np.ndarray) -> np.ndarray:
        """The edge guard: the fastest of a few fractions of ``speed`` at which, with ``steering`` held, the bicycle
        model keeps every corner of the box on the road (as the snapshot's departure check sees it) for
        ``edge_horizon``; where none does, 0 (the hardest braking the bicycle allows). One compiled kernel for all
        CAVs (:func:`_edge_safe_speed`); most keep the first fraction."""
        n = snap.n_cavs
        out = np.zeros(n)
        _edge_safe_speed(
            np.ascontiguousarray(snap.xy[:n], dtype=float),
            *(np.ascontiguousarray(a[:n], dtype=float) for a in (snap.heading, snap.speed, snap.steering)),
            *(np.ascontiguousarray(a[:n], dtype=float) for a in (snap.length, snap.width)),
            np.ascontiguousarray(np.broadcast_to(np.asarray(speed, dtype=float), (n,))),
            np.ascontiguousarray(np.broadcast_to(np.asarray(steering, dtype=float), (n,))),
            _EDGE_FRACTIONS,
            (int(self._edge_steps), float(self.track.half_width)),
            self.bicycle.table_args,
            self.track.line_tables(),
            out,
        )
        return out


@njit(cache=True)
def _edge_safe_speed(
    xy: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    steering: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    v_cmd: np.ndarray,
    delta_cmd: np.ndarray,
    fractions: np.ndarray,
    guard: tuple,
    bicycle: tuple,
    line: tuple,
    out: np.ndarray,
) -> None:
    """:meth:`SafetyShield.edge_speed` per CAV, into ``out`` (zeros): ``guard`` = the steps of the look-ahead and the
    farthest a corner may get from the dashed line."""
    steps, half_road = guard
    table, centre = BicycleTable(*bicycle), LineTable(*line)
    grid = GridTable(*centre.grid)
    for i in range(xy.shape[0]):
        hl, hw = 0.5 * length[i], 0.5 * width[i]
        for fraction in fractions:
            v_try = v_cmd[i] * fraction
            x, y, psi, v, delta = xy[i, 0], xy[i, 1], heading[i], speed[i], steering[i]
            stays = True
            for _ in range(steps):
                x, y, psi, v, delta = arc_step_one(x, y, psi, v, delta, v_try, delta_cmd[i], table)
                c, s = math.cos(psi), math.sin(psi)
                for k in range(4):
                    lon, lat = CORNER_SIGNS[k, 0] * hl, CORNER_SIGNS[k, 1] * hw
                    _, _, offset = project_point(x + lon * c - lat * s, y + lon * s + lat * c, centre, grid)
                    if abs(offset) > half_road:
                        stays = False
                if not stays:
                    break
            if stays:
                out[i] = v_try
                break
