"""The one place where lane numbering conventions meet.

Paper (and every public API, config and output of this project): lane 0 is the LEFT (outer)
lane, lane 1 the RIGHT (inner) lane of the clockwise CPM Lab ring. SUMO numbers lanes of an
edge from the right, so SUMO lane index 0 is the inner (right) lane.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

LEFT_LANE = 0
"""Paper lane 0: the outer lane, left of the dashed line in driving direction."""
RIGHT_LANE = 1
"""Paper lane 1: the inner lane, right of the dashed line in driving direction."""
N_LANES = 2
PAPER_LANES = (LEFT_LANE, RIGHT_LANE)
NO_LANE = -1
"""Lane number for a vehicle that is off the road."""


@register_jitable
def paper_to_sumo_lane(lane: int | np.ndarray) -> int | np.ndarray:
    """Paper lane number -> SUMO lane index on a two-lane edge."""
    return (N_LANES - 1) - lane


@register_jitable
def sumo_to_paper_lane(sumo_index: int | np.ndarray) -> int | np.ndarray:
    """SUMO lane index on a two-lane edge -> paper lane number."""
    return (N_LANES - 1) - sumo_index


@register_jitable
def lane_at_offset(lateral_offset: float) -> int:
    """:func:`lane_from_offset` for one point (compiled kernels)."""
    return LEFT_LANE if lateral_offset >= 0.0 else RIGHT_LANE


def lane_from_offset(lateral_offset: np.ndarray) -> np.ndarray:
    """Paper lane of points at a signed lateral offset from the dashed line (+left); 0 on the line counts as left."""
    return np.where(np.asarray(lateral_offset) >= 0.0, LEFT_LANE, RIGHT_LANE)


def current_lanes(snap) -> np.ndarray:
    """The lane each CAV of a snapshot is in; a CAV off the road counts for the side its centre is on."""
    n = snap.n_cavs
    lane = snap.lane[:n]
    return np.where(lane == NO_LANE, lane_from_offset(snap.offset[:n]), lane).astype(int)
