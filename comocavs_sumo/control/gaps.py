"""Gaps to the nearest vehicles ahead and behind each CAV, per lane (a compiled kernel).

Gaps are bumper to bumper along each lane's own centre line; a vehicle occupies a lane when its
turned box (a corner, not only its centre and half width) reaches over that lane's half of the road, so a
vehicle changing lanes counts in both. A CAV
may also count in the lane it has announced (its target lane), before its box gets there: what
connected vehicles tell each other.
Used by the rule driver and by the safety shield of the learned controllers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from comocavs_sumo.base.lanes import LEFT_LANE, N_LANES
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.snapshot import Snapshot, SnapshotArrays

NO_VEHICLE_GAP = 1e3
"""Gap (m) reported when a lane holds no other vehicle."""


@dataclass
class LaneGaps:
    """Arrays (n_cavs, N_LANES)."""

    front_gap: np.ndarray
    front_speed: np.ndarray
    """Speed of the vehicle ahead; ``free_speed`` where there is none."""
    rear_gap: np.ndarray
    rear_speed: np.ndarray
    """Speed of the vehicle behind; 0 where there is none."""


def lane_gaps(
    snap: Snapshot,
    track: RingTrack,
    occupancy_margin: float,
    free_speed: float,
    announced: np.ndarray | None = None,
) -> LaneGaps:
    """Bumper gaps and speeds of the nearest vehicle ahead and behind each CAV, per lane (compiled:
    :func:`_lane_gaps_kernel`); with ``announced`` (n_cavs,) each CAV counts in that lane too."""
    claimed = np.full(snap.n_vehicles, -1, dtype=np.int64)
    if announced is not None:
        claimed[: snap.n_cavs] = announced
    out = np.empty((4, snap.n_cavs, N_LANES))
    _lane_gaps_kernel(snap.arrays(), track.lane_lengths, track.half_width, occupancy_margin, free_speed, claimed, out)
    return LaneGaps(out[0], out[1], out[2], out[3])


@njit(cache=True)
def _lane_gaps_kernel(
    snap: tuple,
    lane_lengths: np.ndarray,
    half_road: float,
    margin: float,
    free_speed: float,
    claimed: np.ndarray,
    out: np.ndarray,
) -> None:
    """Into ``out`` (4, n_cavs, N_LANES): front gap, front speed, rear gap, rear speed (the nearest vehicle on each
    side; ties to the lower index); vehicle ``j`` counts in lane ``claimed[j]`` (-1: none) as well as in those its box
    reaches."""
    snap = SnapshotArrays(*snap)  # the fields of SnapshotArrays
    extent, length, s_on_lane, speed = snap.lateral_extent, snap.length, snap.s_on_lane, snap.speed
    n, v = out.shape[1], len(speed)
    for lane in range(N_LANES):
        lane_length = lane_lengths[lane]
        for i in range(n):
            best_front, best_rear, jf, jr = np.inf, np.inf, 0, 0
            for j in range(v):
                side = extent[j, 1] > margin if lane == LEFT_LANE else extent[j, 0] < -margin
                side = side or claimed[j] == lane
                on_road = extent[j, 0] < half_road and extent[j, 1] > -half_road
                valid = j != i and side and on_road
                ahead = (s_on_lane[j, lane] - s_on_lane[i, lane]) % lane_length
                reach = 0.5 * length[i] + 0.5 * length[j]
                front = ahead - reach if valid else NO_VEHICLE_GAP
                rear = (lane_length - ahead) - reach if valid else NO_VEHICLE_GAP
                if front < best_front:
                    best_front, jf = front, j
                if rear < best_rear:
                    best_rear, jr = rear, j
            out[0, i, lane], out[2, i, lane] = best_front, best_rear
            out[1, i, lane] = speed[jf] if best_front < NO_VEHICLE_GAP else free_speed
            out[3, i, lane] = speed[jr] if best_rear < NO_VEHICLE_GAP else 0.0
