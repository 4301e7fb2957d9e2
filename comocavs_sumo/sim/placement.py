"""Seeded placement of vehicles at reset and free places for re-spawns.

Initial placement cuts each lane into slots of (vehicle length + spawn gap) along the lane's own
centre line, shuffles them with the scenario's RNG, and fills them: slow vehicles first (never
two on different lanes closer than ``slow.side_by_side_gap``, so that they do not block both
lanes), then CAVs. The same seed always gives the same scenario.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ConfigError, SimulationError
from comocavs_sumo.base.lanes import N_LANES
from comocavs_sumo.geometry.track import RingTrack, lane_point_tables, point_at

RESPAWN_CANDIDATES = 256
"""Random places tried for a re-spawn; the one farthest from every vehicle wins."""


@dataclass(frozen=True)
class Placement:
    """Where every vehicle starts: paper lanes and lane arc lengths (lab m), slow speeds (m/s)."""

    cav_lane: np.ndarray
    cav_lane_s: np.ndarray
    cav_offset: np.ndarray
    """Lateral error from the lane centre (+left)."""
    cav_heading_error: np.ndarray
    slow_lane: np.ndarray
    slow_lane_s: np.ndarray
    slow_speed: np.ndarray


def slot_length(cfg: ScenarioConfig) -> float:
    return max(cfg.cav.length, cfg.slow.length) + cfg.spawn.min_gap


def ring_capacity(track: RingTrack, cfg: ScenarioConfig) -> int:
    """How many vehicles fit at spawn, bumper gaps of ``spawn.min_gap`` included."""
    return int(sum(np.floor(track.lane_lengths / slot_length(cfg))))


def check_capacity(track: RingTrack, cfg: ScenarioConfig) -> None:
    capacity = ring_capacity(track, cfg)
    if cfg.n_cavs + cfg.n_slow > capacity:
        raise ConfigError(
            f"n_cavs + n_slow = {cfg.n_cavs + cfg.n_slow} vehicles do not fit on the ring; allowed: at most {capacity} "
            f"(vehicle length {max(cfg.cav.length, cfg.slow.length):g} m plus spawn.min_gap {cfg.spawn.min_gap:g} m "
            "per slot)"
        )


def place_vehicles(track: RingTrack, cfg: ScenarioConfig, rng: np.random.Generator) -> Placement:
    """Seeded start positions of all vehicles (see module docstring)."""
    check_capacity(track, cfg)
    slot = slot_length(cfg)
    lanes, lane_s, centre_s = [], [], []
    for lane in range(N_LANES):
        n = int(np.floor(track.lane_lengths[lane] / slot))
        spacing = track.lane_lengths[lane] / n
        s = (rng.uniform(0.0, spacing) + spacing * np.arange(n)) % track.lane_lengths[lane]
        lanes.append(np.full(n, lane))
        lane_s.append(s)
        centre_s.append(track.centre_s_from_lane_s(lane, s))
    lanes, lane_s, centre_s = np.concatenate(lanes), np.concatenate(lane_s), np.concatenate(centre_s)
    order = rng.permutation(len(lanes))
    slow_slots: list[int] = []
    for k in order:
        if len(slow_slots) == cfg.n_slow:
            break
        other = [m for m in slow_slots if lanes[m] != lanes[k]]
        if other:
            gap = np.abs(centre_s[other] - centre_s[k])
            gap = np.minimum(gap, track.length - gap)
            if np.any(gap < cfg.slow.side_by_side_gap):
                continue
        slow_slots.append(int(k))
    if len(slow_slots) < cfg.n_slow:
        raise ConfigError(
            f"n_slow = {cfg.n_slow} slow vehicles cannot be placed with slow.side_by_side_gap = "
            f"{cfg.slow.side_by_side_gap} m; "
            f"allowed: fewer slow vehicles or a smaller side_by_side_gap"
        )
    taken = set(slow_slots)
    cav_slots = [int(k) for k in order if k not in taken][: cfg.n_cavs]
    sp = cfg.spawn
    n = cfg.n_cavs
    return Placement(
        cav_lane=lanes[cav_slots].astype(int),
        cav_lane_s=lane_s[cav_slots],
        cav_offset=rng.uniform(-sp.max_offset_error, sp.max_offset_error, n),
        cav_heading_error=rng.uniform(-sp.max_heading_error, sp.max_heading_error, n),
        slow_lane=lanes[slow_slots].astype(int),
        slow_lane_s=lane_s[slow_slots],
        slow_speed=rng.uniform(cfg.slow.speed_min, cfg.slow.speed_max, cfg.n_slow),
    )


def free_places(
    track: RingTrack,
    occupied_xy: np.ndarray,
    count: int,
    clearance: float,
    rng: np.random.Generator,
    min_clearance: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` (lane, lane_s) places on lane centres, each farthest among random candidates from every vehicle.

    Places are chosen one after another, so two re-spawned CAVs keep clear of each other too. A place should be
    ``clearance`` away from all vehicles; on a crowded ring, where none is, the farthest place is taken if it is at
    least ``min_clearance`` away (24 vehicles spread evenly over both lanes leave none 0.5 m from all of them).
    Raises SimulationError when not even that is free.
    """
    floor = clearance if min_clearance is None else min(min_clearance, clearance)
    lanes = np.empty(count, dtype=int)
    lane_s = np.empty(count)
    occupied = np.asarray(occupied_xy, dtype=float).reshape(-1, 2)
    lines = track.lane_point_tables
    for k in range(count):
        cand_lane = rng.integers(0, N_LANES, RESPAWN_CANDIDATES)
        cand_s = rng.uniform(0.0, 1.0, RESPAWN_CANDIDATES) * track.lane_lengths[cand_lane]
        best, clear, best_xy = _farthest_candidate(cand_lane, cand_s, lines, occupied)
        if clear < floor:
            raise SimulationError(
                f"no free place on the ring with {floor} m clearance for a re-spawn; the ring is too full"
            )
        lanes[k], lane_s[k] = cand_lane[best], cand_s[best]
        occupied = np.vstack([occupied, best_xy[None]])
    return lanes, lane_s


@njit(cache=True)
def _farthest_candidate(
    cand_lane: np.ndarray, cand_s: np.ndarray, lines: tuple, occupied: np.ndarray
) -> tuple[int, float, np.ndarray]:
    """(index, distance to the nearest vehicle, point) of the candidate place farthest from every occupied point
    (first on ties)."""
    lines = lane_point_tables(lines)  # named once, outside the loop
    best, best_d, best_xy = 0, -1.0, np.zeros(2)
    for c in range(len(cand_s)):
        x, y = point_at(cand_s[c], lines[cand_lane[c]])
        d2 = np.inf
        for o in range(occupied.shape[0]):
            d2 = min(d2, (x - occupied[o, 0]) ** 2 + (y - occupied[o, 1]) ** 2)
        d = math.sqrt(d2)  # the square root of the smallest square: exactly the smallest distance
        if d > best_d:
            best, best_d = c, d
            best_xy[0], best_xy[1] = x, y
    return best, best_d, best_xy
