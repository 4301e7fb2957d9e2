"""Track geometry against hand-checked points of the CPM Lab ring (pure numpy, no SUMO)."""

from __future__ import annotations

import numpy as np
import pytest

from comocavs_sumo.base.lanes import LEFT_LANE, RIGHT_LANE, lane_from_offset, paper_to_sumo_lane, sumo_to_paper_lane
from comocavs_sumo.base.paths import MAP_PATH
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.geometry.cpm_map import read_ring


def test_ring_lanelet_order_from_map():
    ring = read_ring(MAP_PATH)
    assert ring.left_lanelets == (2, 4, 6, 8, 60, 58, 56, 54, 80, 82, 84, 86, 34, 32, 30, 28)
    assert ring.right_lanelets == (1, 3, 5, 7, 59, 57, 55, 53, 79, 81, 83, 85, 33, 31, 29, 27)


def test_lane_lengths_match_map(track):
    assert track.lane_lengths[LEFT_LANE] == pytest.approx(14.20, rel=0.01)
    assert track.lane_lengths[RIGHT_LANE] == pytest.approx(13.26, rel=0.01)
    assert track.lane_lengths[RIGHT_LANE] < track.length < track.lane_lengths[LEFT_LANE]


def test_lane_convention_is_one_mapping():
    assert paper_to_sumo_lane(LEFT_LANE) == 1 and paper_to_sumo_lane(RIGHT_LANE) == 0
    assert sumo_to_paper_lane(paper_to_sumo_lane(np.array([0, 1]))).tolist() == [0, 1]
    assert lane_from_offset(np.array([0.07, -0.07])).tolist() == [LEFT_LANE, RIGHT_LANE]


def test_hand_checked_points_on_top_straight(track):
    # The ring starts at the middle of the top straight (x = 2.25, dashed line y = 3.82), driving +x.
    pts = np.array([[2.25, 3.82], [2.25 + 0.5, 3.82 + 0.075], [2.25 + 0.5, 3.82 - 0.075], [2.25 + 0.5, 3.82 + 0.2]])
    p = track.project(pts)
    np.testing.assert_allclose(p.s[:3], [0.0, 0.5, 0.5], atol=2e-3)
    np.testing.assert_allclose(p.offset, [0.0, 0.075, -0.075, 0.2], atol=1e-3)
    np.testing.assert_allclose(p.heading, 0.0, atol=2e-3)
    assert np.all(np.abs(p.curvature[:3]) < 0.05)  # a straight
    left, right = track.boundary_distances(p)
    np.testing.assert_allclose(left, [0.15, 0.075, 0.225, -0.05], atol=1e-3)  # the last point is beyond the outer edge
    np.testing.assert_allclose(right, [0.15, 0.225, 0.075, 0.35], atol=1e-3)


def test_right_side_heads_south_and_bottom_heads_west(track):
    # Clockwise: the right straight (x ~ 4.32) is driven in -y, the bottom one (y ~ 0.18) in -x.
    p = track.project(np.array([[4.32, 2.0], [2.25, 0.18]]))
    np.testing.assert_allclose(wrap_angle(p.heading - np.array([-np.pi / 2, np.pi])), 0.0, atol=5e-3)
    assert p.s[1] == pytest.approx(track.length / 2, abs=2e-3)  # bottom middle: halfway by symmetry


def test_corners_turn_right_with_minimum_radius(track):
    kappa = track.centre.vertex_curvature
    assert kappa.min() < 0 and kappa.max() < 0.05  # only right turns on a clockwise loop
    assert 1.0 / -kappa.min() == pytest.approx(0.725, abs=0.05)  # between the 0.80 outer and 0.65 inner minimum radius
    assert 1.0 / -track.lane_lines[LEFT_LANE].vertex_curvature.min() == pytest.approx(0.80, abs=0.05)
    assert 1.0 / -track.lane_lines[RIGHT_LANE].vertex_curvature.min() == pytest.approx(0.65, abs=0.05)


def test_wraparound_at_the_seam(track):
    just_before = track.centre.at(np.array([track.length - 0.01]))
    just_after = track.centre.at(np.array([0.01]))
    p = track.project(np.vstack([just_before, just_after]))
    assert p.s[0] == pytest.approx(track.length - 0.01, abs=1e-6)
    assert p.s[1] == pytest.approx(0.01, abs=1e-6)
    assert track.forward_gap(p.s[0], p.s[1], track.length) == pytest.approx(0.02, abs=1e-6)
    ahead = track.lane_points_ahead(LEFT_LANE, np.array([track.lane_lengths[0] - 0.05]), np.array([0.0, 0.1]))
    np.testing.assert_allclose(ahead[0, 1], track.lane_lines[0].at(np.array([0.05]))[0], atol=1e-9)
    assert np.linalg.norm(ahead[0, 1] - ahead[0, 0]) == pytest.approx(0.1, abs=1e-3)


def test_points_ahead_are_on_the_lane_centre(track):
    ahead = track.lane_points_ahead(np.array([0, 1]), np.array([3.0, 7.0]), np.linspace(0, 1.0, 6))
    assert ahead.shape == (2, 6, 2)
    p = track.project(ahead)
    np.testing.assert_allclose(p.offset[0], 0.075, atol=2e-3)
    np.testing.assert_allclose(p.offset[1], -0.075, atol=2e-3)


def test_boundary_distances_match_the_map_boundaries(track):
    rng = np.random.default_rng(0)
    s = rng.uniform(0, track.length, 300)
    base = track.centre.at(s)
    heading = track.centre.heading_at_s(s)
    offset = rng.uniform(-0.14, 0.14, 300)
    pts = base + offset[:, None] * np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    left, right = track.boundary_distances(track.project(pts))

    def dist_to(line, q):
        a, v = line.points, line.seg_vec
        d = q[:, None, :] - a[None]
        t = np.clip((d * v[None]).sum(-1) / (v**2).sum(-1), 0, 1)
        return np.sqrt(((d - t[..., None] * v[None]) ** 2).sum(-1)).min(1)

    np.testing.assert_allclose(left, dist_to(track.outer_boundary, pts), atol=3e-3)
    np.testing.assert_allclose(right, dist_to(track.inner_boundary, pts), atol=3e-3)


def test_projection_matches_brute_force(track):
    rng = np.random.default_rng(1)
    s = rng.uniform(0, track.length, 500)
    pts = track.centre.at(s) + rng.uniform(-0.3, 0.3, (500, 2))
    p = track.project(pts)
    a, v = track.centre.points, track.centre.seg_vec
    d = pts[:, None, :] - a[None]
    t = np.clip((d * v[None]).sum(-1) / (v**2).sum(-1), 0, 1)
    brute = np.sqrt(((d - t[..., None] * v[None]) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(np.abs(p.offset), brute, atol=1e-9)


def test_lane_s_maps_between_lines(track):
    p = track.project(track.lane_lines[RIGHT_LANE].at(np.array([5.0])))
    # Vertex-wise correspondence between the lines: exact at vertices, within a millimetre between them.
    assert track.lane_s(RIGHT_LANE, p)[0] == pytest.approx(5.0, abs=1e-3)
    assert track.centre_s_from_lane_s(RIGHT_LANE, np.array([5.0]))[0] == pytest.approx(p.s[0], abs=1e-3)
