"""Kinematic bicycle model against closed-form motion (pure math)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comocavs_sumo.base.config import VehicleParams
from comocavs_sumo.sim.bicycle import BicycleState, KinematicBicycle

FREE = VehicleParams(accel_limit=None, steer_rate_limit=None)


def _state(n=1, v=0.5, psi=0.0):
    return BicycleState(np.zeros(n), np.zeros(n), np.full(n, psi), np.full(n, v), np.zeros(n))


def test_straight_line():
    model = KinematicBicycle(FREE, dt=0.1)
    s = _state(v=0.5, psi=math.radians(30))
    for _ in range(10):
        s = model.step(s, np.array([0.5]), np.array([0.0]))
    assert s.x[0] == pytest.approx(0.5 * math.cos(math.radians(30)), abs=1e-12)
    assert s.y[0] == pytest.approx(0.5 * math.sin(math.radians(30)), abs=1e-12)
    assert s.psi[0] == pytest.approx(math.radians(30))


def test_constant_radius_circle_closes():
    model = KinematicBicycle(FREE, dt=0.1)
    delta = math.radians(20)
    beta = math.atan(0.5 * math.tan(delta))
    radius = FREE.lr / math.sin(beta)
    assert model.turning_radius(delta) == pytest.approx(radius)
    v = 0.6
    period = 2 * math.pi * radius / v
    # Circle centre: the velocity points along psi + beta = beta; the centre is to its left.
    centre = np.array([-radius * math.sin(beta), radius * math.cos(beta)])
    s = _state(v=v)
    s.delta[:] = delta
    steps = 200
    for _ in range(steps):
        s = model.step(s, np.array([v]), np.array([delta]))
        assert math.hypot(s.x[0] - centre[0], s.y[0] - centre[1]) == pytest.approx(radius, abs=1e-9)
    expected_turn = v * math.sin(beta) / FREE.lr * 0.1 * steps
    assert s.psi[0] == pytest.approx((expected_turn + math.pi) % (2 * math.pi) - math.pi, abs=1e-9)
    assert period > 0


def test_vectorised_matches_one_by_one():
    model = KinematicBicycle(VehicleParams(), dt=0.1)
    rng = np.random.default_rng(0)
    n = 7
    s = BicycleState(
        rng.normal(size=n), rng.normal(size=n), rng.uniform(-3, 3, n), rng.uniform(0, 1, n), rng.uniform(-0.3, 0.3, n)
    )
    v_cmd, d_cmd = rng.uniform(-1, 2, n), rng.uniform(-1, 1, n)
    batch = model.step(s, v_cmd, d_cmd)
    for i in range(n):
        one = BicycleState(*(np.array([getattr(s, f)[i]]) for f in ("x", "y", "psi", "v", "delta")))
        single = model.step(one, v_cmd[i : i + 1], d_cmd[i : i + 1])
        for f in ("x", "y", "psi", "v", "delta"):
            assert getattr(single, f)[0] == pytest.approx(getattr(batch, f)[i], abs=1e-12)


def test_command_ranges_and_rate_limits():
    p = VehicleParams()
    model = KinematicBicycle(p, dt=0.1)
    s = _state(v=0.0)
    s = model.step(s, np.array([5.0]), np.array([2.0]))
    assert s.v[0] == pytest.approx(p.accel_limit * 0.1)  # 0.5 m/s after one step at 5 m/s^2
    assert s.delta[0] == pytest.approx(p.steer_rate_limit * 0.1)
    for _ in range(20):
        s = model.step(s, np.array([5.0]), np.array([2.0]))
    assert s.v[0] == pytest.approx(p.v_max)
    assert s.delta[0] == pytest.approx(p.steer_max)
    s = model.step(s, np.array([-3.0]), np.array([0.0]))
    assert s.v[0] == pytest.approx(p.v_max - p.accel_limit * 0.1)
