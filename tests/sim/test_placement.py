"""The compiled free-place search of re-spawns against a plain numpy reference drawing the same random numbers."""

from __future__ import annotations

import numpy as np
import pytest

from comocavs_sumo.base.errors import SimulationError
from comocavs_sumo.sim.placement import RESPAWN_CANDIDATES, free_places


def reference(track, occupied, count, clearance, rng):
    occupied = np.asarray(occupied, dtype=float).reshape(-1, 2)
    lanes, lane_s = [], []
    for _ in range(count):
        cand_lane = rng.integers(0, 2, RESPAWN_CANDIDATES)
        cand_s = rng.uniform(0.0, 1.0, RESPAWN_CANDIDATES) * track.lane_lengths[cand_lane]
        points = np.array([track.lane_lines[lane].at(s) for lane, s in zip(cand_lane, cand_s, strict=True)])
        clear = np.hypot(*(points[:, None, :] - occupied[None, :, :]).transpose(2, 0, 1)).min(axis=1)
        best = int(np.argmax(clear))  # the first of equals
        if clear[best] < clearance:
            raise SimulationError("no free place")
        lanes.append(cand_lane[best])
        lane_s.append(cand_s[best])
        occupied = np.vstack([occupied, points[best]])
    return np.array(lanes), np.array(lane_s)


@pytest.mark.parametrize("seed", range(10))
def test_free_places_match_the_numpy_reference(track, seed):
    rng = np.random.default_rng(100 + seed)
    occupied = track.lane_lines[0].at(rng.uniform(0, track.lane_lengths[0], 1 + seed))
    got = free_places(track, occupied, 3, 0.3, np.random.default_rng(seed))
    expected = reference(track, occupied, 3, 0.3, np.random.default_rng(seed))
    np.testing.assert_array_equal(got[0], expected[0])
    np.testing.assert_allclose(got[1], expected[1], rtol=0, atol=0)


def test_a_full_ring_is_a_clear_error(track):
    crowded = np.concatenate([line.at(np.linspace(0, line.length, 200, endpoint=False)) for line in track.lane_lines])
    with pytest.raises(SimulationError, match="no free place"):
        free_places(track, crowded, 1, 0.5, np.random.default_rng(0))


def test_a_crowded_ring_takes_the_freest_place_above_the_floor(track):
    # 12 vehicles per lane, spread evenly, the lanes half a spacing apart: no place on a lane centre is 0.5 m from
    # all of them, some are 0.3 m.
    left, right = track.lane_lines
    spread = np.concatenate(
        [
            left.at(np.linspace(0, left.length, 12, endpoint=False)),
            right.at(np.linspace(0, right.length, 12, endpoint=False) + right.length / 24),
        ]
    )
    with pytest.raises(SimulationError, match=r"0\.5 m clearance"):
        free_places(track, spread, 1, 0.5, np.random.default_rng(0))
    lanes, lane_s = free_places(track, spread, 1, 0.5, np.random.default_rng(0), min_clearance=0.3)
    place = track.lane_lines[int(lanes[0])].at(lane_s[:1])
    clear = np.hypot(*(spread - place).T).min()
    assert 0.3 <= clear < 0.5
    # The same place as the search without a floor would take, were it allowed: the floor draws no other numbers.
    expected = reference(track, spread, 1, 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(lanes, expected[0])
    np.testing.assert_array_equal(lane_s, expected[1])
    with pytest.raises(SimulationError, match=r"0\.35 m clearance"):
        free_places(track, spread, 1, 0.5, np.random.default_rng(0), min_clearance=0.35)
