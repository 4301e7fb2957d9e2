"""Kinematic bicycle model (centre-of-gravity reference), vectorised over all CAVs.

State per vehicle: x, y (centre of gravity = box centre), heading psi, speed v, steering delta.
Slip angle beta = atan(lr / (lf + lr) * tan(delta)); the velocity points along psi + beta and the
heading turns at v * sin(beta) / lr. For commands held over one step the motion is an exact
circular arc, so the update is closed-form (no integration error on circles or straights).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from comocavs_sumo.config import VehicleParams

_STRAIGHT_EPS = 1e-9
"""Yaw rates below this (rad/s) use the straight-line limit of the arc formula."""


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
        out = np.empty((len(self.x), 2))
        out[:, 0], out[:, 1] = self.x, self.y
        return out

    def copy(self) -> BicycleState:
        return BicycleState(self.x.copy(), self.y.copy(), self.psi.copy(), self.v.copy(), self.delta.copy())


class KinematicBicycle:
    """Applies speed/steering commands with the vehicle's ranges and optional rate limits."""

    def __init__(self, params: VehicleParams, dt: float) -> None:
        self.p = params
        self.dt = dt
        self._lr_ratio = params.lr / (params.lf + params.lr)

    def clip_commands(self, state: BicycleState, v_cmd: np.ndarray, delta_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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

    def slip_angle(self, delta: np.ndarray) -> np.ndarray:
        return np.arctan(self._lr_ratio * np.tan(delta))

    def step(self, state: BicycleState, v_cmd: np.ndarray, delta_cmd: np.ndarray) -> BicycleState:
        """State after one step of ``dt`` with the (clipped) commands held constant."""
        v, delta = self.clip_commands(state, np.asarray(v_cmd, dtype=float), np.asarray(delta_cmd, dtype=float))
        beta = self.slip_angle(delta)
        omega = v * np.sin(beta) / self.p.lr
        course = state.psi + beta
        turn = omega * self.dt
        straight = np.abs(omega) < _STRAIGHT_EPS
        safe_omega = np.where(straight, 1.0, omega)
        # Exact arc: displacement = (v/omega) * [sin(c + w dt) - sin c, cos c - cos(c + w dt)].
        dx = np.where(straight, v * self.dt * np.cos(course), v / safe_omega * (np.sin(course + turn) - np.sin(course)))
        dy = np.where(straight, v * self.dt * np.sin(course), v / safe_omega * (np.cos(course) - np.cos(course + turn)))
        psi = state.psi + turn
        psi = (psi + np.pi) % (2.0 * np.pi) - np.pi
        return BicycleState(state.x + dx, state.y + dy, psi, v, delta)

    def turning_radius(self, delta: float) -> float:
        """Radius of the circle the centre of gravity follows at constant steering ``delta``."""
        return self.p.lr / np.sin(self.slip_angle(delta))
