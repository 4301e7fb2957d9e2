"""The state of every vehicle after a step, as one snapshot: the type every layer above the simulation reads.

It imports nothing that loads SUMO, so controllers, observations, rewards and their tests can
use snapshots (also hand-built ones) without a simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import attrgetter
from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable


class SnapshotArrays(NamedTuple):
    """The per-vehicle arrays of a :class:`Snapshot` that compiled kernels read (observations, rewards, gaps)."""

    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    lane: np.ndarray
    s: np.ndarray
    offset: np.ndarray
    s_on_lane: np.ndarray
    road_heading: np.ndarray
    length: np.ndarray
    width: np.ndarray
    steering: np.ndarray
    lateral_extent: np.ndarray


@register_jitable
def lateral_half_extent(length: float, width: float, relative_heading: float) -> float:
    """How far a box reaches to either side of its centre, across a road it is turned ``relative_heading`` against:
    a box turned into a lane change reaches farther than its half width."""
    return 0.5 * (length * abs(math.sin(relative_heading)) + width * abs(math.cos(relative_heading)))


@dataclass(slots=True)
class Snapshot:
    """All vehicle states after a step, one array entry per vehicle (CAVs first), lab units.

    Treat it as read-only. It is not a frozen dataclass only because a frozen one takes 5x as
    long to build (3.6 us against 0.7 us), and one is built every step.
    """

    step: int
    time: float
    """Seconds since reset."""
    n_cavs: int
    ids: tuple[str, ...]
    xy: np.ndarray
    """Box centres (V, 2)."""
    heading: np.ndarray
    speed: np.ndarray
    lane: np.ndarray
    """Paper lane of the box centre; NO_LANE (-1) when the centre is off the road."""
    s: np.ndarray
    """Arc length along the dashed centre line (the ring's common coordinate)."""
    offset: np.ndarray
    """Signed lateral offset from the dashed centre line, + left."""
    lane_s: np.ndarray
    """Arc length along the centre line of the lane the vehicle is in (nearest lane if off road)."""
    s_on_lane: np.ndarray
    """(V, 2): arc length of each vehicle's normal foot point along each paper lane's centre line."""
    road_heading: np.ndarray
    """Heading of the road (dashed line) at each vehicle."""
    road_curvature: np.ndarray
    """Signed curvature of the dashed line at each vehicle (1/m, + = left turn)."""
    lateral_speed: np.ndarray
    """Speed across the road, + towards the left (m/s)."""
    length: np.ndarray
    width: np.ndarray
    corners: np.ndarray
    """Box corners (V, 4, 2)."""
    steering: np.ndarray
    """Current steering angle of each CAV (n_cavs,)."""
    lateral_extent: np.ndarray
    """(V, 2): the lateral offsets (from the dashed line, + left) of the right-most and left-most point of each
    vehicle's turned box: where it occupies the road, which lanes it reaches into."""

    @property
    def n_vehicles(self) -> int:
        return len(self.ids)

    @property
    def is_cav(self) -> np.ndarray:
        return np.arange(self.n_vehicles) < self.n_cavs

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays the compiled kernels read: the fields of :class:`SnapshotArrays`, as the plain tuple kernels
        take."""
        return _KERNEL_ARRAYS(self)


_KERNEL_ARRAYS = attrgetter(*SnapshotArrays._fields)
"""A snapshot's :class:`SnapshotArrays` fields in one C call (this runs several times per step)."""
