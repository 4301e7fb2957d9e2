"""The one boundary between lab units and SUMO units.

At the CPM Lab's 1:18 scale (0.15 m lanes, 0.65 m radii) SUMO's minimum internal-lane length and
its speed bookkeeping at junctions distort the ring, so the SUMO network is built
``SUMO_SCALE`` times larger. Time is not scaled, so speeds scale like lengths. Only
:mod:`comocavs_sumo.sim.net_builder` and :mod:`comocavs_sumo.sim.sumo_sim` use these functions; everything
else works in lab metres, seconds and radians (counter-clockwise from +x).

The conversions are plain numpy that compiled (numba) step kernels can call too.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

SUMO_SCALE = 10.0
"""SUMO metres per lab metre."""


@register_jitable
def to_sumo_length(lab_m):
    """Lab metres (or m/s, m/s^2) -> SUMO metres (or m/s, m/s^2)."""
    return lab_m * SUMO_SCALE


@register_jitable
def from_sumo_length(sumo_m):
    """SUMO metres (or m/s, m/s^2) -> lab metres (or m/s, m/s^2)."""
    return sumo_m / SUMO_SCALE


@register_jitable
def heading_to_sumo_angle(psi):
    """Math heading (rad, CCW from +x) -> SUMO angle (deg, clockwise from north)."""
    return (90.0 - np.degrees(psi)) % 360.0


@register_jitable
def sumo_angle_to_heading(angle_deg):
    """SUMO angle (deg, clockwise from north) -> math heading (rad, CCW from +x) in (-pi, pi]."""
    psi = np.radians(90.0 - angle_deg)
    return np.arctan2(np.sin(psi), np.cos(psi))


@register_jitable
def wrap_angle(angle):
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi
