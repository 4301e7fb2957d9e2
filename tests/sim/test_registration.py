"""SUMO registers a moved CAV in every lane its turned box reaches into, and in no other (real SUMO).

SUMO's vehicles follow a moved CAV only in the lanes SUMO has it in. Here a slow vehicle comes up behind a
parked CAV whose centre is in the other lane but whose turned box reaches into the slow vehicle's lane.
"""

from __future__ import annotations

import libsumo
import numpy as np
import pytest

from comocavs_sumo.base.config import SumoParams
from comocavs_sumo.sim.sumo_sim import PARTIAL_LANES_MAX_DT, SumoSimulation

pytestmark = pytest.mark.sumo

TURN = 0.25
"""rad: the CAV's heading against the road, as in a lane change."""
PHASES = {
    # nose over the line: the centre 6 cm into the other lane, turned towards the slow vehicle's lane;
    # centre and half width (5.35 cm) stay out of it, the front corner reaches 1.9 cm in
    "nose": (0.06, TURN),
    # tail over the line: the centre 3 cm into the other lane, turned away; the rear corner is 4.9 cm in
    "tail": (0.03, -TURN),
}


def park(sim, track, beyond: float, turn: float, ahead: float = 0.6) -> int:
    """Park the CAV ``ahead`` m in front of the slow vehicle with its centre ``beyond`` m past the lane line (into
    the other lane; negative: in the slow vehicle's lane), turned by ``turn`` towards the slow vehicle's lane;
    returns the slow vehicle's lane."""
    snap = sim.snapshot
    lane = int(snap.lane[1])
    xy, road = track.lane_pose(lane, snap.s_on_lane[1, lane] + ahead)
    into_other = -1.0 if lane == 0 else 1.0  # lane 0 is left: the other lane is to the right (offsets are + left)
    normal = np.stack([-np.sin(road), np.cos(road)], axis=1)
    xy = xy + (track.lane_width / 2 + beyond) * into_other * normal
    sim.set_cav_poses(np.array([0]), xy, road - turn * into_other, np.array([0.0]))
    return lane


def drive_up(sim, steps: int = 120):
    """Step with the CAV parked: the last snapshot, the contacts counted and the slow vehicle's leaders as SUMO
    reports them (None: no leader)."""
    contacts, leaders = 0, set()
    for _ in range(steps):
        res = sim.step(np.zeros(1), np.zeros(1))
        contacts += res.events.total
        leader = libsumo.vehicle.getLeader(sim.slow_ids[0], 100.0)
        leaders.add(leader[0] if leader else None)
    return res.snapshot, contacts, leaders


@pytest.mark.parametrize("phase", sorted(PHASES))
@pytest.mark.parametrize("partial_lanes", [True, False])
def test_a_slow_vehicle_brakes_for_a_moved_cav_whose_box_reaches_into_its_lane(make_cosim, track, phase, partial_lanes):
    sim = make_cosim(n_cavs=1, n_slow=1, sumo=SumoParams(partial_lanes=partial_lanes))
    sim.reset(0)
    lane = park(sim, track, *PHASES[phase])
    snap = sim.step(np.zeros(1), np.zeros(1)).snapshot
    right, left = snap.lateral_extent[0]
    assert (left > 0 and right < 0) and snap.lane[0] != lane  # centre in the other lane, box across the line
    # by its centre and half width the CAV would not reach in ("nose"), by its turned box it does
    half_w = 0.5 * snap.width[0]
    assert phase == "tail" or abs(snap.offset[0]) - half_w > 0
    snap, contacts, leaders = drive_up(sim)
    if partial_lanes:
        assert leaders == {"cav0"}  # SUMO registers the CAV in the slow vehicle's lane the whole time
        assert contacts == 0 and snap.speed[1] < 0.01  # and the slow vehicle stops behind it
    else:
        assert "cav0" not in leaders  # SUMO has the CAV only in the lane of its front bumper
        assert contacts > 0  # the slow vehicle drives into its corner


@pytest.mark.parametrize("beyond", [-0.05, -0.03])
def test_a_slow_vehicle_brakes_for_a_straddling_cav_in_its_own_lane(make_cosim, track, beyond):
    """The CAV's centre and front bumper in the slow vehicle's lane, its box reaching over the line into the other:
    SUMO has it in both lanes, and the refresh that registers it there must not take it out of its own lane for
    SUMO's planning (with a hop every step the slow vehicle planned without it and drove into it)."""
    sim = make_cosim(n_cavs=1, n_slow=1)
    sim.reset(0)
    lane = park(sim, track, beyond, -TURN)
    snap = sim.step(np.zeros(1), np.zeros(1)).snapshot
    right, left = snap.lateral_extent[0]
    assert right < 0 < left and snap.lane[0] == lane
    snap, contacts, leaders = drive_up(sim)
    assert leaders == {"cav0"} and contacts == 0 and snap.speed[1] < 0.01


def test_a_box_reaching_over_the_line_by_a_hair_is_registered_there(make_cosim, track):
    """SUMO registers a second lane only past its numerical epsilon (0.1 mm here); a box just over the line must be
    registered too, since the next moves along the lane keep whatever SUMO decided at this re-insertion."""
    hair, beyond = 5e-5, 0.05
    for probe in (True, False):  # the road bends there: find the centre's offset that puts a corner a hair over
        sim = make_cosim(n_cavs=1, n_slow=1)
        sim.reset(0)
        lane = park(sim, track, beyond, 0.0)
        snap = sim.step(np.zeros(1), np.zeros(1)).snapshot
        reach = -snap.lateral_extent[0, 0] if lane == 1 else snap.lateral_extent[0, 1]
        beyond += reach - hair
        if probe:
            sim.close()
    assert snap.lane[0] != lane and 0 < reach < 1e-4  # over the line by less than SUMO's epsilon
    snap, contacts, leaders = drive_up(sim)
    assert leaders == {"cav0"} and contacts == 0 and snap.speed[1] < 0.01


def test_a_cav_that_has_left_the_lane_is_not_followed_there(make_cosim, track):
    """After a straddle the CAV moves wholly into the other lane: SUMO must let go of it in the old one."""
    sim = make_cosim(n_cavs=1, n_slow=1)
    sim.reset(0)
    park(sim, track, *PHASES["tail"], ahead=1.0)
    _, _, leaders = drive_up(sim, steps=5)
    assert leaders == {"cav0"}
    park(sim, track, track.lane_width / 2, 0.0, ahead=1.0)  # on the other lane's centre, along the road
    snap, contacts, leaders = drive_up(sim, steps=60)
    assert leaders == {None} and contacts == 0
    assert snap.speed[1] > 0.19  # nothing ahead in its lane: it keeps its speed


def test_sumo_alone_keeps_a_moved_cav_in_a_lane_it_has_left(make_cosim, track, monkeypatch):
    """Why the registration is refreshed: with SUMO's shadow-lane bookkeeping on but no re-insertion forced, the
    shadow lane that a crossing gave the CAV stays behind after it has left that lane (SUMO issue #7496)."""
    monkeypatch.setattr(SumoSimulation, "_refresh_registration", lambda *args: None)
    sim = make_cosim(n_cavs=1, n_slow=1)
    sim.reset(0)
    park(sim, track, -track.lane_width / 2, 0.0, ahead=1.0)  # in the slow vehicle's lane
    drive_up(sim, steps=2)
    park(sim, track, 0.01, 0.0, ahead=1.0)  # just across the line: re-inserted there, its box still reaching back
    drive_up(sim, steps=2)
    park(sim, track, track.lane_width / 2, 0.0, ahead=1.0)  # wholly in the other lane
    _, _, leaders = drive_up(sim, steps=10)
    assert leaders == {"cav0"}  # a phantom: the slow vehicle follows a CAV in the other lane


def test_at_the_end_of_a_lane_change_the_cav_stays_registered_where_sumos_rule_cannot_say_so(make_cosim, track):
    """Front bumper past the new lane's centre, rear corner still over the line: SUMO's rule would look towards the
    road's edge, so the CAV is not re-inserted there and keeps the shadow lane it got while crossing."""
    sim = make_cosim(n_cavs=1, n_slow=1)
    sim.reset(0)
    park(sim, track, *PHASES["tail"], ahead=1.0)
    drive_up(sim, steps=3)
    park(sim, track, 0.06, -TURN, ahead=1.0)  # centre 6 cm in: the front 8.7 cm (past 7.5), the rear corner -1.9 cm
    snap, _, leaders = drive_up(sim, steps=5)
    right, left = snap.lateral_extent[0]
    assert right < 0 < left  # across the line
    assert sim.unregistrable_steps == 5 and leaders == {"cav0"}
    park(sim, track, track.lane_width / 2, 0.0, ahead=1.0)
    _, _, leaders = drive_up(sim, steps=5)
    assert leaders == {None}


def test_time_steps_longer_than_sumo_takes_it_for_run_without_it(make_cosim):
    """SUMO crashed with its shadow-lane bookkeeping and moved CAVs at time steps of 0.3 s and longer."""
    assert make_cosim(dt=PARTIAL_LANES_MAX_DT).sumo.registers_partial_lanes
    sim = make_cosim(dt=0.3)
    assert not sim.sumo.registers_partial_lanes and "--lanechange.duration" not in sim.sumo._args(0, None)
