"""The compiled per-lane gap kernel (rule driver and shield) against a numpy reference, on hand-built snapshots."""

from __future__ import annotations

import numpy as np
import pytest
from snapshots import random_snapshot

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.control.gaps import NO_VEHICLE_GAP, lane_gaps

CFG = ScenarioConfig(n_cavs=4, n_slow=3)


def reference(snap, track, margin, free_speed, announced=None):
    n = snap.n_cavs
    out = {k: np.zeros((n, 2)) for k in ("front_gap", "front_speed", "rear_gap", "rear_speed")}
    right, left = snap.lateral_extent.T  # the turned box's reach across the road
    occupies = np.stack([left > margin, right < -margin], axis=1)
    if announced is not None:  # a CAV counts in its announced lane too
        occupies[np.arange(n), announced] = True
    on_road = (right < track.half_width) & (left > -track.half_width)
    for i in range(n):
        for lane in range(2):
            loop = track.lane_lengths[lane]
            others = [j for j in range(snap.n_vehicles) if j != i and occupies[j, lane] and on_road[j]]
            ahead = np.array([(snap.s_on_lane[j, lane] - snap.s_on_lane[i, lane]) % loop for j in others])
            reach = np.array([0.5 * (snap.length[i] + snap.length[j]) for j in others])
            for key, gap in (("front", ahead - reach), ("rear", loop - ahead - reach)):
                if others:
                    k = int(np.argmin(gap))  # the first of equals, as the kernel's strict comparison
                    out[f"{key}_gap"][i, lane], out[f"{key}_speed"][i, lane] = gap[k], snap.speed[others[k]]
                else:
                    out[f"{key}_gap"][i, lane] = NO_VEHICLE_GAP
                    out[f"{key}_speed"][i, lane] = free_speed if key == "front" else 0.0
    return out


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("margin", [0.0, 0.01, 0.05])
def test_lane_gap_kernel_matches_the_numpy_reference(track, seed, margin):
    snap = random_snapshot(track, CFG, np.random.default_rng(seed), spread=2.5)
    got = lane_gaps(snap, track, margin, free_speed=0.9)
    for key, expected in reference(snap, track, margin, 0.9).items():
        np.testing.assert_allclose(getattr(got, key), expected, rtol=0, atol=1e-12, err_msg=key)


@pytest.mark.parametrize("seed", range(12))
def test_announced_lanes_count_like_occupied_ones(track, seed):
    rng = np.random.default_rng(seed)
    snap = random_snapshot(track, CFG, rng, spread=2.5)
    announced = rng.integers(0, 2, CFG.n_cavs)
    got = lane_gaps(snap, track, 0.01, free_speed=0.9, announced=announced)
    for key, expected in reference(snap, track, 0.01, 0.9, announced).items():
        np.testing.assert_allclose(getattr(got, key), expected, rtol=0, atol=1e-12, err_msg=key)


def test_an_empty_lane_reports_no_vehicle(track):
    snap = random_snapshot(track, ScenarioConfig(n_cavs=1, n_slow=0), np.random.default_rng(0))
    got = lane_gaps(snap, track, 0.01, free_speed=0.7)
    assert np.all(got.front_gap == NO_VEHICLE_GAP) and np.all(got.front_speed == 0.7) and np.all(got.rear_speed == 0.0)
