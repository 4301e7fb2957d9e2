"""Kinematic bicycle model (centre-of-gravity reference), vectorised over all CAVs.

State per vehicle: x, y (centre of gravity = box centre), heading psi, speed v, steering delta.
Slip angle beta = atan(lr / (lf + lr) * tan(delta)); the velocity points along psi + beta and the
heading turns at v * sin(beta) / lr. For commands held over one step the motion is an exact
circular arc, so the update is closed-form (no integration error on circles or straights).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import register_jitable

from comocavs_sumo.base.config import VehicleParams
from comocavs_sumo.base.tables import kernel_args
from comocavs_sumo.base.units import wrap_angle

_STRAIGHT_EPS = 1e-9
"""Yaw rates below this (rad/s) use the straight-line limit of the arc formula."""
_NO_LIMIT = -1.0
"""Rate-limit value meaning "not limited" inside the compiled step."""


@register_jitable
def slip_angle(lr_ratio: float, delta):
    """Slip angle beta = atan(lr / (lf + lr) * tan(delta)) (numpy, or scalars in compiled kernels)."""
    return np.arctan(lr_ratio * np.tan(delta))


class BicycleTable(NamedTuple):
    """The vehicle and the step as :func:`_arc_step` reads them."""

    v_min: float
    v_max: float
    steer_max: float
    max_speed_change: float
    """Per step; ``_NO_LIMIT`` when not limited."""
    max_steering_change: float
    """Per step; ``_NO_LIMIT`` when not limited."""
    lr: float
    lr_ratio: float
    """lr / (lf + lr), the factor of the slip angle."""
    dt: float


@njit(cache=True, inline="always")  # in the inner loops of the step and the shield's preview
def arc_step_one(
    x: float, y: float, psi: float, v0: float, delta0: float, v_cmd: float, delta_cmd: float, table: BicycleTable
) -> tuple[float, float, float, float, float]:
    """One vehicle's step (compiled code only): (x, y, psi, v, delta) after ``dt`` with the commands clipped to the
    ranges and rate limits of ``table`` and held."""
    v = min(max(v_cmd, table.v_min), table.v_max)
    delta = min(max(delta_cmd, -table.steer_max), table.steer_max)
    if table.max_speed_change != _NO_LIMIT:
        v = min(max(v, v0 - table.max_speed_change), v0 + table.max_speed_change)
    if table.max_steering_change != _NO_LIMIT:
        delta = min(max(delta, delta0 - table.max_steering_change), delta0 + table.max_steering_change)
    beta = slip_angle(table.lr_ratio, delta)
    omega = v * math.sin(beta) / table.lr
    course = psi + beta
    turn = omega * table.dt
    if abs(omega) < _STRAIGHT_EPS:
        dx, dy = v * table.dt * math.cos(course), v * table.dt * math.sin(course)
    else:
        # Exact arc: displacement = (v/omega) * [sin(c + w dt) - sin c, cos c - cos(c + w dt)].
        dx = v / omega * (math.sin(course + turn) - math.sin(course))
        dy = v / omega * (math.cos(course) - math.cos(course + turn))
    return x + dx, y + dy, wrap_angle(psi + turn), v, delta


@njit(cache=True)
def _arc_step(
    x: np.ndarray,
    y: np.ndarray,
    psi: np.ndarray,
    v0: np.ndarray,
    delta0: np.ndarray,
    v_cmd: np.ndarray,
    delta_cmd: np.ndarray,
    table: tuple,
    out: np.ndarray,
) -> None:
    """Compiled step of every vehicle into ``out`` (5, n) = x, y, psi, v, delta; ``table`` has the fields of
    :class:`BicycleTable`."""
    table = BicycleTable(*table)
    for i in range(len(x)):
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = arc_step_one(
            x[i], y[i], psi[i], v0[i], delta0[i], v_cmd[i], delta_cmd[i], table
        )


@dataclass
class BicycleState:
    """Arrays of shape (n,), lab metres / radians / m/s."""

    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    v: np.ndarray
    delta: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> BicycleState:
        return cls(*(np.zeros(n) for _ in range(5)))

    @property
    def xy(self) -> np.ndarray:
        """Positions (n, 2): a read-only view when the state is one block, else a new array."""
        block = self._block()
        if block is not None:
            view = block[:2].T
            view.flags.writeable = False
            return view
        out = np.empty((len(self.x), 2))
        out[:, 0], out[:, 1] = self.x, self.y
        return out

    def _block(self) -> np.ndarray | None:
        """The (5, n) array whose rows x, y, psi, v, delta are, if they are the rows of one (as
        :meth:`KinematicBicycle.step` returns them)."""
        base = self.x.base
        if (
            base is not None
            and base.shape == (5, len(self.x))
            and self.y.base is base
            and self.psi.base is base
            and self.v.base is base
            and self.delta.base is base
        ):
            return base
        return None

    def as_block(self) -> np.ndarray:
        """The state as one (5, n) array (x, y, psi, v, delta), for compiled kernels; no copy when it already is
        one block."""
        block = self._block()
        return block if block is not None else np.stack([self.x, self.y, self.psi, self.v, self.delta])

    def copy(self) -> BicycleState:
        return BicycleState(self.x.copy(), self.y.copy(), self.psi.copy(), self.v.copy(), self.delta.copy())


def _per_vehicle(values: np.ndarray | float, n: int) -> np.ndarray:
    """A float array of shape (n,) (one command for all, or one each)."""
    values = np.asarray(values, dtype=float)
    return values if values.shape == (n,) else np.broadcast_to(values, (n,))


class KinematicBicycle:
    """Applies speed/steering commands with the vehicle's ranges and optional rate limits."""

    def __init__(self, params: VehicleParams, dt: float) -> None:
        self.p = params
        self.dt = dt
        self._lr_ratio = params.lr / (params.lf + params.lr)
        dv, dd = (
            _NO_LIMIT if rate is None else float(rate * dt) for rate in (params.accel_limit, params.steer_rate_limit)
        )
        self.table = BicycleTable(
            v_min=float(params.v_min),
            v_max=float(params.v_max),
            steer_max=float(params.steer_max),
            max_speed_change=dv,
            max_steering_change=dd,
            lr=float(params.lr),
            lr_ratio=float(self._lr_ratio),
            dt=float(dt),
        )
        self._table_args = kernel_args(self.table)

    @property
    def table_args(self) -> tuple:
        """:attr:`table` as compiled kernels take it (for :func:`arc_step_one`)."""
        return self._table_args

    def clip_commands(
        self, state: BicycleState, v_cmd: np.ndarray, delta_cmd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Commands limited to the ranges and, if configured, to the acceleration and steering-rate limits."""
        p = self.p
        v = np.clip(v_cmd, p.v_min, p.v_max)
        delta = np.clip(delta_cmd, -p.steer_max, p.steer_max)
        if p.accel_limit is not None:
            dv = p.accel_limit * self.dt
            v = np.clip(v, state.v - dv, state.v + dv)
        if p.steer_rate_limit is not None:
            dd = p.steer_rate_limit * self.dt
            delta = np.clip(delta, state.delta - dd, state.delta + dd)
        return v, delta

    @property
    def lr_ratio(self) -> float:
        """lr / (lf + lr), the factor of the slip angle."""
        return self._lr_ratio

    def slip_angle(self, delta: np.ndarray) -> np.ndarray:
        return slip_angle(self._lr_ratio, delta)

    def step(self, state: BicycleState, v_cmd: np.ndarray, delta_cmd: np.ndarray) -> BicycleState:
        """State after one step of ``dt`` with the (clipped) commands held constant (compiled; see
        :func:`_arc_step`)."""
        n = len(state.x)
        v_cmd, delta_cmd = (_per_vehicle(cmd, n) for cmd in (v_cmd, delta_cmd))
        out = np.empty((5, n))
        _arc_step(state.x, state.y, state.psi, state.v, state.delta, v_cmd, delta_cmd, self._table_args, out)
        return BicycleState(out[0], out[1], out[2], out[3], out[4])

    def turning_radius(self, delta: float) -> float:
        """Radius of the circle the centre of gravity follows at constant steering ``delta``."""
        return self.p.lr / np.sin(self.slip_angle(delta))
