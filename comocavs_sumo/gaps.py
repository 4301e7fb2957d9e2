"""Gaps to the nearest vehicles ahead and behind each CAV, per lane, vectorised over CAVs.

Gaps are bumper to bumper along each lane's own centre line; a vehicle occupies a lane when its
box reaches over that lane's half of the road, so a vehicle changing lanes counts in both.
Used by the rule driver and by the safety shield of the learned controllers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from comocavs_sumo.cosim import Snapshot
from comocavs_sumo.lanes import LEFT_LANE, N_LANES, RIGHT_LANE
from comocavs_sumo.track import RingTrack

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


def lane_gaps(snap: Snapshot, track: RingTrack, occupancy_margin: float, free_speed: float) -> LaneGaps:
    """Bumper gaps and speeds of the nearest vehicle ahead and behind each CAV, per lane."""
    n = snap.n_cavs
    half_w = 0.5 * snap.width
    m = occupancy_margin
    occupies = np.stack([snap.offset + half_w > m, snap.offset - half_w < -m], axis=1)  # (V, lanes)
    occupies &= (np.abs(snap.offset) < track.half_width + half_w)[:, None]
    gaps = LaneGaps(*(np.full((n, N_LANES), v) for v in (NO_VEHICLE_GAP, 0.0, NO_VEHICLE_GAP, 0.0)))
    half_len = 0.5 * snap.length
    rows = np.arange(n)
    for lane in (LEFT_LANE, RIGHT_LANE):
        length = track.lane_lengths[lane]
        s = snap.s_on_lane[:, lane]
        ahead = np.mod(s[None, :] - s[:n, None], length)  # (cav, vehicle) distance forward
        reach = half_len[:n, None] + half_len[None, :]
        valid = occupies[None, :, lane] & (np.arange(len(s))[None, :] != rows[:, None])
        front = np.where(valid, ahead - reach, NO_VEHICLE_GAP)
        rear = np.where(valid, (length - ahead) - reach, NO_VEHICLE_GAP)
        jf, jr = np.argmin(front, axis=1), np.argmin(rear, axis=1)
        gaps.front_gap[:, lane] = front[rows, jf]
        gaps.front_speed[:, lane] = np.where(front[rows, jf] < NO_VEHICLE_GAP, snap.speed[jf], free_speed)
        gaps.rear_gap[:, lane] = rear[rows, jr]
        gaps.rear_speed[:, lane] = np.where(rear[rows, jr] < NO_VEHICLE_GAP, snap.speed[jr], 0.0)
    return gaps
