"""The steering recomputed from poses: it inverts the bicycle model, and tells SUMO's lane changes from the moved
CAVs' (which obey the vehicle's limits by construction)."""

from __future__ import annotations

import numpy as np
import pytest

from comocavs_sumo.base.config import ScenarioConfig, VehicleParams
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.evaluation.metrics import steering_from_poses
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.sim.bicycle import BicycleState, KinematicBicycle


def test_steering_from_poses_inverts_the_bicycle_model():
    vehicle, dt = VehicleParams(), 0.1
    rng = np.random.default_rng(0)
    n = 500
    state = BicycleState(
        rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1, n), np.zeros(n)
    )
    bike = KinematicBicycle(vehicle.__class__(steer_rate_limit=None, accel_limit=None), dt)
    delta = rng.uniform(-vehicle.steer_max, vehicle.steer_max, n)
    after = bike.step(state, rng.uniform(0.05, 1.0, n), delta)
    got = steering_from_poses(wrap_angle(after.psi - state.psi), after.v, vehicle, dt)
    np.testing.assert_allclose(got, after.delta, atol=1e-9)


def test_a_turn_no_steering_makes_is_infinite_and_standstill_tells_nothing():
    vehicle = VehicleParams()
    got = steering_from_poses(np.array([1.0, 0.0]), np.array([0.1, 0.0]), vehicle, 0.1)
    assert np.isinf(got[0]) and np.isnan(got[1])


@pytest.mark.long
@pytest.mark.sumo
def test_moved_cavs_stay_within_the_limits_and_sumo_lane_changes_do_not():
    cfg = ScenarioConfig()
    rule = evaluate("rule", cfg, [0, 1], steps=2000, progress=False, workers=2).summary()
    lc2013 = evaluate("sumo-lc2013", cfg, [0, 1], steps=2000, progress=False, workers=2).summary()
    assert rule["steering_beyond_limit"] == rule["steering_rate_beyond_limit"] == 0.0
    assert lc2013["steering_beyond_limit"] > 0 and lc2013["steering_rate_beyond_limit"] > 0
