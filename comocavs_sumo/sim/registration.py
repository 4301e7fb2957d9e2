"""Which lanes SUMO must register a moved CAV in: every lane its turned box reaches into (a compiled kernel).

SUMO registers one of its own lane changers in both lanes while it changes (its *shadow lane*), so SUMO's
vehicles in either lane follow it. It does so only with its sublane bookkeeping on, and for a vehicle moved
with moveToXY only when the move re-inserts it on another lane; and it decides with a box that is not turned
and is centred on the vehicle's front bumper (SUMO's position): overlap = |posLat| + width / 2 - lane width / 2
towards the side posLat points to. This kernel finds, for each CAV's new pose, the lane of its front bumper
(SUMO's lane for it), whether its turned box reaches into the other lane, and the width with which SUMO's rule
gives exactly that answer. :meth:`comocavs_sumo.sim.sumo_sim.SumoSimulation.move` uses them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from comocavs_sumo.base.lanes import LEFT_LANE, lane_at_offset
from comocavs_sumo.base.units import from_sumo_length
from comocavs_sumo.geometry.track import road_frame_into
from comocavs_sumo.sim.collisions import corners_into

SHADOW_MARGIN = 2.0 * from_sumo_length(0.001)
"""lab m: SUMO registers a second lane only where the overlap exceeds its NUMERICAL_EPS (0.001 SUMO m,
``MSAbstractLaneChangeModel::getShadowLane``): a box that reaches over the line is given this much more width, so
that one just reaching over is registered too."""


class LaneRegistration(NamedTuple):
    """Per moved CAV (arrays in the order of the ids moved)."""

    front_lane: np.ndarray
    """Paper lane of the front bumper: the lane SUMO puts the CAV on."""
    both_lanes: np.ndarray
    """Whether the turned box reaches over the dashed line into the other lane too."""
    sumo_width: np.ndarray
    """Width (lab m) with which SUMO's own rule, applied at a re-insertion, registers exactly the lanes the box
    reaches: twice the box's reach past the front bumper towards the other lane (plus ``SHADOW_MARGIN`` where it reaches
    over the line). Where the front bumper lies
    beyond its lane's centre, away from the other lane, SUMO looks towards the road's edge and registers no second
    lane whatever the width: there it is the true width (``registrable`` is False if the box reaches over)."""
    registrable: np.ndarray
    """Whether SUMO's rule can give the box's answer at all (see ``sumo_width``)."""


def lane_registration(
    xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray, frame: tuple, lane_width: float
) -> LaneRegistration:
    """:class:`LaneRegistration` of boxes centred at ``xy`` (n, 2) with ``heading``, ``length`` and ``width`` (n,) on
    the road of ``frame`` (:meth:`RingTrack.frame_tables`)."""
    n = len(heading)
    out = LaneRegistration(np.empty(n, dtype=np.int64), np.empty(n, dtype=bool), np.empty(n), np.empty(n, dtype=bool))
    _registration_kernel(xy, heading, length, width, frame, lane_width, *out)
    return out


@njit(cache=True)
def _registration_kernel(
    xy: np.ndarray,
    heading: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    frame: tuple,
    lane_width: float,
    front_lane: np.ndarray,
    both_lanes: np.ndarray,
    sumo_width: np.ndarray,
    registrable: np.ndarray,
) -> None:
    """Compiled :func:`lane_registration`: projects each front bumper and the 4 corners of each box."""
    n = len(heading)
    corners = np.empty((n, 4, 2))
    corners_into(corners, xy, heading, length, width)
    points = np.empty((5 * n, 2))
    for i in range(n):
        points[i, 0] = xy[i, 0] + 0.5 * length[i] * math.cos(heading[i])
        points[i, 1] = xy[i, 1] + 0.5 * length[i] * math.sin(heading[i])
    points[n:] = corners.reshape(-1, 2)
    m = 5 * n
    offset = np.empty(m)
    road_frame_into(
        points,
        frame,
        np.empty(m),
        np.empty((m, 2)),
        np.empty(m),
        np.empty(m),
        np.empty(m, dtype=np.int64),
        np.empty(m),
        offset,
    )
    for i in range(n):
        front = offset[i]
        lane = lane_at_offset(front)
        towards = -1.0 if lane == LEFT_LANE else 1.0  # the other lane's side (offsets are + left)
        reach = 0.0  # how far the box reaches past the front bumper towards the other lane
        for k in range(4):
            reach = max(reach, (offset[n + 4 * i + k] - front) * towards)
        pos_lat = (front - (0.5 * lane_width if lane == LEFT_LANE else -0.5 * lane_width)) * towards
        front_lane[i] = lane
        both_lanes[i] = front * towards + reach > 0.0
        registrable[i] = pos_lat > 0.0 or not both_lanes[i]
        if pos_lat <= 0.0:
            sumo_width[i] = width[i]
        elif both_lanes[i]:
            sumo_width[i] = 2.0 * (reach + SHADOW_MARGIN)
        else:
            sumo_width[i] = 2.0 * reach
