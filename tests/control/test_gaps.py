"""The compiled per-lane gap kernel (rule driver and shield) against a numpy reference, on hand-built snapshots."""

from __future__ import annotations

import numpy as np
import pytest
from snapshots import random_snapshot

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.control.gaps import NO_VEHICLE_GAP, lane_gaps

CFG = ScenarioConfig(n_cavs=4, n_slow=3)


def reference(snap, track, margin, free_speed, announced=None, by_box=True):
    """The kernel's gaps in plain numpy; ``by_box=False``: a vehicle in a lane by its centre and half width (the old
    rule)."""
    n = snap.n_cavs
    out = {k: np.zeros((n, 2)) for k in ("front_gap", "front_speed", "rear_gap", "rear_speed")}
    right, left = snap.lateral_extent.T  # the turned box's reach across the road
    if not by_box:
        right, left = snap.offset - 0.5 * snap.width, snap.offset + 0.5 * snap.width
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


@pytest.mark.sumo
def test_a_cav_turned_into_a_lane_counts_there_by_its_box_not_its_centre(make_cosim, track):
    """Real SUMO: a CAV parked with its centre 6 cm into lane 1 but turned towards lane 0, its front corner 1.9 cm
    over the line (by centre and half width it would be 0.65 cm short): the CAV behind in lane 0 sees it ahead."""
    sim = make_cosim(n_cavs=2, n_slow=0)
    sim.reset(0)
    xy, road = track.lane_pose(np.array([0, 0]), np.array([3.0, 2.2]))
    normal = np.stack([-np.sin(road), np.cos(road)], axis=1)
    xy[0] -= (track.lane_width / 2 + 0.06) * normal[0]  # from lane 0's centre over the line, 6 cm into lane 1
    heading = road + np.array([0.25, 0.0])  # the first CAV turned left, towards lane 0
    snap = sim.set_cav_poses(np.array([0, 1]), xy, heading, np.zeros(2))
    snap = sim.step(np.zeros(2), np.zeros(2)).snapshot
    assert snap.lane[0] == 1 and snap.lane[1] == 0
    assert snap.offset[0] + 0.5 * snap.width[0] < 0.0 < snap.lateral_extent[0, 1]  # short by centre, over by box
    gaps = lane_gaps(snap, track, 0.0, free_speed=1.0)
    ahead = np.mod(snap.s_on_lane[0, 0] - snap.s_on_lane[1, 0], track.lane_lengths[0]) - 0.5 * sum(snap.length)
    assert gaps.front_gap[1, 0] == pytest.approx(ahead, abs=1e-12)  # the CAV behind sees it in its lane
    old = reference(snap, track, 0.0, 1.0, by_box=False)  # by centre and half width it would not
    assert old["front_gap"][1, 0] == NO_VEHICLE_GAP
