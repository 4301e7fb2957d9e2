"""The paper's low-level reward table, one weighted term each, vectorised over CAVs.

Forward progress is measured along the target lane's centre line (arc length gained per step),
so circling or parking earns nothing; "high velocity" counts only speed along the road.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import register_jitable

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.tables import kernel_args
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.snapshot import Snapshot, SnapshotArrays


@dataclass(frozen=True)
class ExpertRewardWeights:
    """Weights of the low-level reward terms (penalties are subtracted)."""

    road_boundary_collision: float = 20.0
    """Fixed penalty when a CAV corner crosses a solid boundary."""
    agent_collision: float = 20.0
    """Fixed penalty when a CAV touches another vehicle."""
    too_close: float = 1.0
    """Proportional to how deep another vehicle is inside the ego's safety ellipse (summed)."""
    lane_centre_deviation: float = 0.5
    """Proportional to the distance from the centre line of the lane the CAV is in (per half lane)."""
    reference_deviation: float = 1.0
    """Proportional to the distance from the target lane's centre line (per lane width)."""
    steering_rate: float = 0.2
    """Proportional to the steering change per step (per largest change the rate limit allows)."""
    forward_progress: float = 1.0
    """Proportional to arc length gained along the target lane per step (per v_max * dt)."""
    velocity: float = 0.2
    """Proportional to speed along the road (per v_max)."""
    close_longitudinal: float = 0.35
    """Half-length (m) of the safety ellipse along the ego's heading."""
    close_lateral: float = 0.13
    """Half-width (m) of the safety ellipse across the ego (below the 0.15 m lane spacing)."""


ExpertRewardWeightValues = NamedTuple(
    "ExpertRewardWeightValues", [(f.name, float) for f in dataclasses.fields(ExpertRewardWeights)]
)
""":class:`ExpertRewardWeights` as the compiled kernel reads them: a NamedTuple made from its fields, in their order."""


REWARD_TERMS = (
    "road_boundary_collision",
    "agent_collision",
    "too_close",
    "lane_centre_deviation",
    "reference_deviation",
    "steering_rate",
    "forward_progress",
    "velocity",
)


@register_jitable
def _along(speed, heading, road_heading):
    return speed * np.cos(wrap_angle(heading - road_heading))


def along_road_speed(snap: Snapshot) -> np.ndarray:
    """Each CAV's speed along the road direction (negative when driving against it)."""
    n = snap.n_cavs
    return _along(snap.speed[:n], snap.heading[:n], snap.road_heading[:n])


class ExpertRewardTable(NamedTuple):
    """What :func:`_expert_reward_kernel` reads besides the snapshot and the step's events: weights, track and
    scales."""

    weights: ExpertRewardWeightValues
    lane_centre_offset: np.ndarray
    lane_lengths: np.ndarray
    lane_width: float
    max_steer_step: float
    """Largest steering change per step."""
    step_scale: float
    """v_max * dt: the arc length of a step at full speed."""
    v_max: float


@njit(cache=True)
def _expert_reward_kernel(
    snap: tuple,
    target: np.ndarray,
    prev_target_s: np.ndarray,
    prev_steering: np.ndarray,
    departed: np.ndarray,
    touched: np.ndarray,
    table: tuple,
    out: np.ndarray,
) -> None:
    """Compiled :meth:`ExpertRewards.terms` into ``out`` (len(REWARD_TERMS), n_cavs), one row per term in
    REWARD_TERMS order; ``snap`` and ``table`` have the fields of :class:`SnapshotArrays` and
    :class:`ExpertRewardTable`."""
    snap, table = SnapshotArrays(*snap), ExpertRewardTable(*table)
    w, xy, heading, offset = ExpertRewardWeightValues(*table.weights), snap.xy, snap.heading, snap.offset
    centre = table.lane_centre_offset
    n = len(target)
    for i in range(n):
        c, sn = math.cos(heading[i]), math.sin(heading[i])
        closeness = 0.0
        for j in range(xy.shape[0]):
            if j == i:
                continue
            dx, dy = xy[j, 0] - xy[i, 0], xy[j, 1] - xy[i, 1]
            r = math.hypot((c * dx + sn * dy) / w.close_longitudinal, (-sn * dx + c * dy) / w.close_lateral)
            closeness += max(0.0, 1.0 - r)
        lane_dev = min(abs(offset[i] - centre[0]), abs(offset[i] - centre[1])) / (0.5 * table.lane_width)
        tl = target[i]
        length = table.lane_lengths[tl]
        gained = (snap.s_on_lane[i, tl] - prev_target_s[i] + 0.5 * length) % length - 0.5 * length
        out[0, i] = -w.road_boundary_collision * departed[i]
        out[1, i] = -w.agent_collision * touched[i]
        out[2, i] = -w.too_close * closeness
        out[3, i] = -w.lane_centre_deviation * lane_dev
        out[4, i] = -w.reference_deviation * (abs(offset[i] - centre[tl]) / table.lane_width)
        out[5, i] = -w.steering_rate * (abs(snap.steering[i] - prev_steering[i]) / table.max_steer_step)
        out[6, i] = w.forward_progress * gained / table.step_scale
        out[7, i] = w.velocity * max(_along(snap.speed[i], heading[i], snap.road_heading[i]), 0.0) / table.v_max


class ExpertRewards:
    """The low-level reward terms for one track, vehicle and set of weights (the kernel's table is built once).

    The safety ellipse term sums, over every other vehicle, how deep its centre lies inside the
    ego's ellipse; progress is arc length gained along the target lane's centre line.
    """

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, weights: ExpertRewardWeights) -> None:
        steer_step = cfg.cav.steer_max * 2.0 if cfg.cav.steer_rate_limit is None else cfg.cav.steer_rate_limit * cfg.dt
        self.table = ExpertRewardTable(
            weights=ExpertRewardWeightValues(*(float(v) for v in dataclasses.astuple(weights))),
            lane_centre_offset=track.lane_centre_offset,
            lane_lengths=track.lane_lengths,
            lane_width=float(track.lane_width),
            max_steer_step=float(steer_step),
            step_scale=float(cfg.cav.v_max * cfg.dt),
            v_max=float(cfg.cav.v_max),
        )
        self._table_args = kernel_args(self.table)

    def terms(
        self,
        snap: Snapshot,
        events: CollisionEvents,
        target_lane: np.ndarray,
        prev_target_s: np.ndarray,
        prev_steering: np.ndarray,
    ) -> dict[str, np.ndarray]:
        """Signed, weighted reward terms per CAV (their sum is the reward); ``prev_target_s`` is the last step's
        target-lane arc length."""
        n = snap.n_cavs
        departed = np.zeros(n)
        touched = np.zeros(n)
        if events.total:
            departed[[i for i in events.road_departures if i < n]] = 1.0
            for pair in events.cav_cav:
                touched[list(pair)] = 1.0
            for i, _ in events.cav_slow:
                touched[i] = 1.0
        out = np.empty((len(REWARD_TERMS), n))
        target = np.asarray(target_lane, dtype=np.int64)
        _expert_reward_kernel(
            snap.arrays(), target, prev_target_s, prev_steering, departed, touched, self._table_args, out
        )
        return dict(zip(REWARD_TERMS, out, strict=True))


@dataclass(frozen=True)
class GateRewardWeights:
    """Weights of the paper's high-level reward table."""

    agent_collision: float = 10.0
    """Fixed penalty when a CAV touches another vehicle or leaves the road."""
    lane_change: float = 0.5
    """Fixed penalty for every change of the target lane."""
    risky_lane: float = 1.0
    """Proportional penalty: a slower vehicle ahead in the target lane closer than the safety threshold (more when
    closer)."""
    safe_lane: float = 0.1
    """Fixed reward for a step on a target lane without such a vehicle."""
    speed: float = 0.0
    """Proportional to the CAV's speed along the road (per v_max). Not in the paper's table (0 there):
    the shield never lets a CAV run into a slow leader, so staying behind one costs only time."""


GATE_REWARD_TERMS = ("agent_collision", "lane_change", "risky_lane", "safe_lane", "speed")


def slower_leader_gap(snap: Snapshot, lanes: np.ndarray, track: RingTrack) -> np.ndarray:
    """Bumper gap (m) from each CAV to the nearest slower vehicle ahead in lane ``lanes[i]``; inf when there is none."""
    gaps = np.empty(snap.n_cavs)
    _slower_leader_gap_kernel(snap.arrays(), np.asarray(lanes, dtype=np.int64), track.lane_lengths, gaps)
    return gaps


@njit(cache=True)
def _slower_leader_gap_kernel(snap: tuple, lanes: np.ndarray, lane_lengths: np.ndarray, gaps: np.ndarray) -> None:
    """Compiled :func:`slower_leader_gap`: vehicles in the lane, slower than the CAV, less than half a lap ahead."""
    snap = SnapshotArrays(*snap)
    s_on_lane, length, lane, speed = snap.s_on_lane, snap.length, snap.lane, snap.speed
    for i in range(len(gaps)):
        own = lanes[i]
        loop = lane_lengths[own]
        gaps[i] = np.inf
        for j in range(len(speed)):
            if j == i or lane[j] != own or not speed[j] < speed[i]:
                continue
            ahead = (s_on_lane[j, own] - s_on_lane[i, own]) % loop - 0.5 * length[i] - 0.5 * length[j]
            if ahead < 0.5 * loop:
                gaps[i] = min(gaps[i], ahead)


def gate_reward_terms(
    snap: Snapshot,
    events: CollisionEvents,
    target_lane: np.ndarray,
    changed: np.ndarray,
    safety_threshold: float,
    track: RingTrack,
    w: GateRewardWeights,
    v_max: float,
) -> dict[str, np.ndarray]:
    """Signed, weighted high-level reward terms per CAV (their sum is the reward)."""
    n = snap.n_cavs
    hit = np.zeros(n, dtype=bool)
    hit[events.involved_cavs()] = True
    gap = slower_leader_gap(snap, np.asarray(target_lane, dtype=int), track)
    risky = gap < safety_threshold
    closeness = np.where(risky, (safety_threshold - np.maximum(gap, 0.0)) / safety_threshold, 0.0)
    return {
        "agent_collision": -w.agent_collision * hit,
        "lane_change": -w.lane_change * np.asarray(changed, dtype=bool),
        "risky_lane": -w.risky_lane * closeness,
        "safe_lane": w.safe_lane * ~risky,
        "speed": w.speed * np.maximum(along_road_speed(snap), 0.0) / v_max,
    }
