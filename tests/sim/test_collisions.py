"""Collisions: the separating axis test (pure math) and staged collisions in the real SUMO."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comocavs_sumo.base.config import SumoParams
from comocavs_sumo.base.lanes import LEFT_LANE, RIGHT_LANE
from comocavs_sumo.control.rule import RuleController
from comocavs_sumo.sim.collisions import CollisionTracker, box_corners, boxes_overlap

SUBLANES = SumoParams(lateral_resolution=0.05)
"""SUMO's own check sees cross-lane contacts only with the sublane model on."""


def _overlap(xy_a, h_a, xy_b, h_b, length=0.22, width=0.107):
    xy = np.array([xy_a, xy_b], dtype=float)
    h = np.array([h_a, h_b], dtype=float)
    c = box_corners(xy, h, np.full(2, length), np.full(2, width))
    return bool(boxes_overlap(c[:1], h[:1], c[1:], h[1:])[0])


def test_sat_axis_aligned_cases():
    assert _overlap((0, 0), 0, (0.21, 0), 0)  # 1 cm longitudinal overlap
    assert not _overlap((0, 0), 0, (0.23, 0), 0)  # 1 cm gap
    assert not _overlap((0, 0), 0, (0, 0.11), 0)  # side by side, 3 mm apart
    assert _overlap((0, 0), 0, (0, 0.10), 0)


def test_sat_is_heading_aware():
    # Diagonal gap: axis-aligned boxes would overlap, rotated ones do not (and vice versa).
    # Diagonal neighbours 0.113 m apart sideways: their axis-aligned bounding boxes overlap, the boxes do not.
    assert not _overlap((0, 0), math.pi / 4, (0.08, -0.08), math.pi / 4)
    assert _overlap((0, 0), math.pi / 4, (0.07, -0.07), math.pi / 4)
    # A crossing (T-bone) box.
    assert _overlap((0, 0), 0, (0.15, 0.05), math.pi / 2)
    assert not _overlap((0, 0), 0, (0.17, 0.0), math.pi / 2)
    corners = box_corners(np.zeros((1, 2)), np.array([math.pi / 2]), np.array([0.22]), np.array([0.107]))
    np.testing.assert_allclose(np.sort(corners[0, :, 1]), [-0.11, -0.11, 0.11, 0.11])


def test_tracker_counts_onsets_only():
    tr = CollisionTracker(n_cavs=2, n_vehicles=3)  # pairs (0,1), (0,2), (1,2)
    on = np.array([True, False, False])
    assert len(tr.update(on, np.zeros(2, bool)).cav_cav) == 1
    for _ in range(5):
        assert tr.update(on, np.zeros(2, bool)).total == 0  # a lasting contact counts once
    tr.update(np.zeros(3, bool), np.zeros(2, bool))
    assert len(tr.update(on, np.zeros(2, bool)).cav_cav) == 1  # again after separating
    ev = tr.update(np.array([False, True, True]), np.array([False, True]))
    assert ev.cav_slow == [(0, 2), (1, 2)] and ev.road_departures == [1]


def _place(sim, track, lanes, lane_s, speed, offset=None, heading_delta=None):
    xy, heading = track.lane_pose(np.array(lanes), np.array(lane_s, dtype=float))
    if offset is not None:
        normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
        xy = xy + np.asarray(offset)[:, None] * normal
    if heading_delta is not None:
        heading = heading + np.asarray(heading_delta)
    return sim.set_cav_poses(np.arange(len(lanes)), xy, heading, np.asarray(speed, dtype=float))


@pytest.mark.sumo
def test_staged_rear_end_into_slow_vehicle(make_cosim, track):
    sim = make_cosim(n_cavs=1, n_slow=1, sumo=SUBLANES)
    snap = sim.reset(0)
    lane = int(snap.lane[1])
    _place(sim, track, [lane], [snap.s_on_lane[1, lane] - 0.6], [1.0])
    total, sumo_seen, first = 0, False, None
    for k in range(40):
        res = sim.step(np.array([1.0]), np.array([0.0]))
        total += len(res.events.cav_slow)
        if res.events.cav_slow and first is None:
            first = k
        if res.events.in_contact[0]:
            sumo_seen |= (0, 1) in sim.sumo_contacts()
    assert first is not None and total == 1  # one onset while the CAV keeps pushing
    assert sumo_seen  # SUMO's own check agrees


@pytest.mark.sumo
def test_staged_side_swipe_while_changing_lanes(make_cosim, track):
    sim = make_cosim(n_cavs=2, n_slow=0, sumo=SUBLANES)
    sim.reset(0)
    # Two CAVs side by side on the top straight; CAV 0 (left lane) steers right into CAV 1.
    snap = _place(sim, track, [LEFT_LANE, RIGHT_LANE], [0.5, 0.5 * 13.259 / 14.2015], [0.5, 0.5])
    assert not np.any(snap.xy[:, 0] < 2.3)  # on the straight
    events, sumo_seen = [], False
    for _ in range(8):
        res = sim.step(np.array([0.5, 0.5]), np.array([-0.3, 0.0]))
        events += res.events.cav_cav
        if res.events.in_contact.all():
            sumo_seen |= (0, 1) in sim.sumo_contacts()
    assert events == [(0, 1)]
    # SUMO's lane-aligned boxes see the contact too, a step later than the heading-aware test.
    assert sumo_seen


@pytest.mark.sumo
def test_staged_road_departure(make_cosim, track):
    sim = make_cosim(n_cavs=1, n_slow=0)
    sim.reset(0)
    _place(sim, track, [LEFT_LANE], [0.3], [0.5])
    departures = []
    for k in range(20):
        res = sim.step(np.array([0.5]), np.array([0.4]))  # steer left, off the outer edge
        departures += [k] * len(res.events.road_departures)
        if departures:
            break
    assert departures and res.snapshot.offset[0] < 0.15  # the box leaves before the centre does


@pytest.mark.sumo
def test_crossing_the_dashed_line_is_legal(make_cosim, track):
    sim = make_cosim(n_cavs=1, n_slow=0)
    sim.reset(0)
    snap = _place(sim, track, [LEFT_LANE], [0.3], [0.5])
    driver = RuleController(track, sim.cfg)
    driver.reset(snap)
    driver.target_lane[:] = RIGHT_LANE
    driver.hold[:] = 10**6  # keep the decision
    total = 0
    for _ in range(30):
        cmd = driver.act(sim.snapshot)
        total += sim.step(cmd.speed, cmd.steering).events.total
    assert total == 0 and sim.snapshot.lane[0] == RIGHT_LANE


@pytest.mark.sumo
def test_near_miss_does_not_count(make_cosim, track):
    sim = make_cosim(n_cavs=2, n_slow=0, sumo=SUBLANES)
    sim.reset(0)
    # Same lane, 1 cm bumper gap, same speed; and then side by side on adjacent lanes.
    _place(sim, track, [LEFT_LANE, LEFT_LANE], [0.3, 0.3 + 0.23], [0.4, 0.4])
    total = 0
    for _ in range(10):
        res = sim.step(np.array([0.4, 0.4]), np.array([0.0, 0.0]))
        total += res.events.total
        assert not sim.sumo_contacts()
    _place(sim, track, [LEFT_LANE, RIGHT_LANE], [0.3, 0.3 * 13.259 / 14.2015], [0.4, 0.4])
    for _ in range(10):
        total += sim.step(np.array([0.4, 0.4]), np.array([0.0, 0.0])).events.total
    assert total == 0
