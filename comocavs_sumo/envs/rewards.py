"""The paper's low-level reward table, one weighted term each, vectorised over CAVs.

Forward progress is measured along the target lane's centre line (arc length gained per step),
so circling or parking earns nothing; "high velocity" counts only speed along the road.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from comocavs_sumo.collisions import CollisionEvents
from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.cosim import Snapshot
from comocavs_sumo.track import RingTrack
from comocavs_sumo.units import wrap_angle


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


REWARD_TERMS = (
    "road_boundary_collision", "agent_collision", "too_close", "lane_centre_deviation",
    "reference_deviation", "steering_rate", "forward_progress", "velocity",
)


def along_road_speed(snap: Snapshot) -> np.ndarray:
    """Each CAV's speed along the road direction (negative when driving against it)."""
    n = snap.n_cavs
    return snap.speed[:n] * np.cos(wrap_angle(snap.heading[:n] - snap.road_heading[:n]))


def expert_reward_terms(
    snap: Snapshot,
    events: CollisionEvents,
    target_lane: np.ndarray,
    prev_target_s: np.ndarray,
    prev_steering: np.ndarray,
    track: RingTrack,
    cfg: ScenarioConfig,
    w: ExpertRewardWeights,
) -> dict[str, np.ndarray]:
    """Signed, weighted reward terms per CAV (their sum is the reward); ``prev_target_s`` is the last step's target-lane arc length."""
    n = snap.n_cavs
    rows = np.arange(n)
    target = np.asarray(target_lane, dtype=int)
    departed = np.zeros(n, dtype=bool)
    departed[[i for i in events.road_departures if i < n]] = True
    touched = np.zeros(n, dtype=bool)
    for pair in events.cav_cav:
        touched[list(pair)] = True
    for i, _ in events.cav_slow:
        touched[i] = True
    # Safety ellipse: other vehicles' centres in the ego frame.
    d = snap.xy[None, :, :] - snap.xy[:n, None, :]
    c, s = np.cos(snap.heading[:n])[:, None], np.sin(snap.heading[:n])[:, None]
    lon, lat = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    r = np.hypot(lon / w.close_longitudinal, lat / w.close_lateral)
    r[rows, rows] = np.inf
    closeness = np.maximum(0.0, 1.0 - r).sum(axis=1)
    offset = snap.offset[:n]
    centres = track.lane_centre_offset
    lane_dev = np.min(np.abs(offset[:, None] - centres[None, :]), axis=1) / (0.5 * track.lane_width)
    ref_dev = np.abs(offset - centres[target]) / track.lane_width
    max_steer_step = cfg.cav.steer_max * 2.0 if cfg.cav.steer_rate_limit is None else cfg.cav.steer_rate_limit * cfg.dt
    steer_rate = np.abs(snap.steering - prev_steering) / max_steer_step
    target_s = snap.s_on_lane[rows, target]
    lane_len = track.lane_lengths[target]
    gained = np.mod(target_s - prev_target_s + 0.5 * lane_len, lane_len) - 0.5 * lane_len
    step_scale = cfg.cav.v_max * cfg.dt
    along = along_road_speed(snap)
    return {
        "road_boundary_collision": -w.road_boundary_collision * departed,
        "agent_collision": -w.agent_collision * touched,
        "too_close": -w.too_close * closeness,
        "lane_centre_deviation": -w.lane_centre_deviation * lane_dev,
        "reference_deviation": -w.reference_deviation * ref_dev,
        "steering_rate": -w.steering_rate * steer_rate,
        "forward_progress": w.forward_progress * gained / step_scale,
        "velocity": w.velocity * np.maximum(along, 0.0) / cfg.cav.v_max,
    }



@dataclass(frozen=True)
class GateRewardWeights:
    """Weights of the paper's high-level reward table."""

    agent_collision: float = 10.0
    """Fixed penalty when a CAV touches another vehicle or leaves the road."""
    lane_change: float = 0.5
    """Fixed penalty for every change of the target lane."""
    risky_lane: float = 1.0
    """Proportional penalty: a slower vehicle ahead in the target lane closer than the safety threshold (more when closer)."""
    safe_lane: float = 0.1
    """Fixed reward for a step on a target lane without such a vehicle."""
    speed: float = 0.0
    """Proportional to the CAV's speed along the road (per v_max). Not in the paper's table (0 there):
    the shield never lets a CAV run into a slow leader, so staying behind one costs only time."""


GATE_REWARD_TERMS = ("agent_collision", "lane_change", "risky_lane", "safe_lane", "speed")


def slower_leader_gap(snap: Snapshot, lanes: np.ndarray, track: RingTrack) -> np.ndarray:
    """Bumper gap (m) from each CAV to the nearest slower vehicle ahead in lane ``lanes[i]``; inf when there is none."""
    n = snap.n_cavs
    gaps = np.full(n, np.inf)
    half = 0.5 * snap.length
    for lane in (0, 1):
        rows = np.flatnonzero(lanes == lane)
        if len(rows) == 0:
            continue
        s = snap.s_on_lane[:, lane]
        ahead = np.mod(s[None, :] - s[rows, None], track.lane_lengths[lane]) - half[rows, None] - half[None, :]
        valid = (snap.lane[None, :] == lane) & (snap.speed[None, :] < snap.speed[rows, None]) & (np.arange(snap.n_vehicles)[None, :] != rows[:, None])
        valid &= ahead < 0.5 * track.lane_lengths[lane]
        gaps[rows] = np.where(valid, ahead, np.inf).min(axis=1)
    return gaps


def gate_reward_terms(
    snap: Snapshot, events: CollisionEvents, target_lane: np.ndarray, changed: np.ndarray, safety_threshold: float,
    track: RingTrack, w: GateRewardWeights, v_max: float,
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
