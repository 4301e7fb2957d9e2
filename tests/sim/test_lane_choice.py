"""SUMO's LC2013 chooses lanes for moved CAVs through SUMO-driven twins in a second SUMO (real SUMO, both)."""

from __future__ import annotations

import numpy as np
import pytest

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.lanes import LEFT_LANE, RIGHT_LANE
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.control.rule import RuleController
from comocavs_sumo.evaluation.registry import make_controller
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.sim.cosim import CoSimulation
from comocavs_sumo.sim.lane_choice import Lc2013LaneChoice

pytestmark = pytest.mark.sumo


def drive_on_lane(sim, track, lane: int, steps: int) -> tuple[list[int], list]:
    """Drive CAV 0 along ``lane`` with the rule tracker, asking LC2013's twins every step. Returns the lanes LC2013
    chose and the (snapshot, twins' states) of every step."""
    snap = sim.snapshot
    driver = RuleController(track, sim.cfg, ControllerOptions(lane=lane))
    driver.reset(snap)
    choice = Lc2013LaneChoice(sim.sumo.files, sim.cfg, track)
    chosen, states = [], []
    try:
        choice.start(snap, np.array([lane]))
        for _ in range(steps):
            cmd = driver.act(snap)
            snap = sim.step(cmd.speed, cmd.steering).snapshot
            chosen.append(int(choice.choose(snap, np.array([lane]))[0]))
            states.append((snap, choice.sumo.read_unsubscribed(list(snap.ids))))
    finally:
        choice.close()
    return chosen, states


def test_lc2013_overtakes_a_slow_leader_and_stays_in_its_lane_on_a_free_road(make_cosim, track):
    sim = make_cosim(n_cavs=1, n_slow=1)
    snap = sim.reset(0)
    lane = int(snap.lane[1])
    xy, road = track.lane_pose(lane, snap.s_on_lane[1, lane] - 0.45)  # right behind the slow vehicle
    sim.set_cav_poses(np.array([0]), xy, road, snap.speed[1:2])
    chosen, _ = drive_on_lane(sim, track, lane, steps=60)
    assert (1 - lane) in chosen  # LC2013 wants past the slow vehicle

    sim.close()  # one libsumo simulation per process
    free = make_cosim(n_cavs=1, n_slow=0)
    free.reset(0)
    for lane in (RIGHT_LANE, LEFT_LANE):
        chosen, _ = drive_on_lane(free, track, lane, steps=60)
        assert set(chosen) == {lane}  # nothing to gain in the other lane


def test_every_twin_is_where_its_vehicle_is(make_cosim, track):
    sim = make_cosim(n_cavs=1, n_slow=3)
    sim.reset(2)
    _, states = drive_on_lane(sim, track, lane=RIGHT_LANE, steps=40)
    for snap, twins in states:
        # The twins were placed at the snapshot's poses and driven one step by SUMO: about one step's travel ahead.
        travel = np.linalg.norm(twins.xy - snap.xy, axis=1)
        assert np.all(travel <= snap.speed * sim.cfg.dt + 0.02)
        assert twins.sumo_paper_lane[0] in (RIGHT_LANE, LEFT_LANE)


def test_a_twin_sumo_removes_is_put_back(make_cosim, track):
    """A twin SUMO removes (at the end of its route, which place_on_lanes keeps from happening) comes back where its
    vehicle is at the step after, and the lane choice goes on."""
    sim = make_cosim(n_cavs=2, n_slow=2)
    snap = sim.reset(1)
    choice = Lc2013LaneChoice(sim.sumo.files, sim.cfg, track)
    lanes = snap.lane[:2].copy()
    twin_step = choice.sumo.step

    def step_losing_two_twins() -> None:  # as if they had driven past their routes' ends in this step
        choice.sumo.remove("cav1")
        choice.sumo.remove("slow0")
        twin_step()

    try:
        choice.start(snap, lanes)
        for step in range(30):
            choice.sumo.step = step_losing_two_twins if step == 10 else twin_step
            snap = sim.step(snap.speed[:2], np.zeros(2)).snapshot
            chosen = choice.choose(snap, lanes)
            if step == 10:
                assert np.array_equal(chosen, lanes)  # no choice from the step that lost them
        twins = choice.sumo.read_unsubscribed(list(snap.ids))
    finally:
        choice.close()
    assert np.all(np.linalg.norm(twins.xy - snap.xy, axis=1) <= snap.speed * sim.cfg.dt + 0.02)


def test_rule_lc2013_drives_by_lc2013s_choices_and_closes_its_sumo(track):
    result = evaluate("rule-lc2013", ScenarioConfig(), [1], steps=600, progress=False).per_seed[0]
    rule = evaluate("rule", ScenarioConfig(), [1], steps=600, progress=False).per_seed[0]
    assert result.collisions == 0
    assert result.lane_changes > 0 and result.lane_changes != rule.lane_changes  # its own decisions, not the rule's

    controller = make_controller("rule-lc2013", track, ScenarioConfig())
    with CoSimulation(ScenarioConfig(), track=track) as sim:
        snap = sim.reset(1)
        with pytest.raises(ComocavsError, match="use_net"):
            controller.reset(snap)
        controller.use_net(sim.sumo.files)
        controller.reset(snap)
        twins = controller._lane_choice.sumo._process
        assert twins.poll() is None  # the twins' SUMO runs beside the libsumo one
        controller.close()
        assert twins.poll() is not None
