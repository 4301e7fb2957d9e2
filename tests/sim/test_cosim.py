"""The co-simulation against the real SUMO: placement, moveToXY, looping, reset, determinism, guard."""

from __future__ import annotations

import subprocess
import sys

import libsumo
import numpy as np
import pytest

from comocavs_sumo.base.config import ScenarioConfig, SlowTrafficParams, SumoDriverParams, VehicleParams
from comocavs_sumo.base.errors import SimulationError
from comocavs_sumo.base.lanes import NO_LANE
from comocavs_sumo.base.units import to_sumo_length
from comocavs_sumo.sim.cosim import CoSimulation
from comocavs_sumo.sim.placement import Placement, place_vehicles
from comocavs_sumo.sim.sumo_net import CAV_TYPE, SLOW_TYPE, SUMO_DRIVEN_CAV_TYPES

pytestmark = pytest.mark.sumo  # every test here runs SUMO


def test_reset_places_every_vehicle_on_its_lane(make_cosim):
    sim = make_cosim()
    snap = sim.reset(0)
    assert snap.n_vehicles == 9 and snap.n_cavs == 6
    assert set(sim.sumo.vehicle_ids()) == set(snap.ids)
    assert np.all(snap.lane != NO_LANE)
    np.testing.assert_allclose(np.abs(snap.offset[:6]), 0.075, atol=1e-3)
    # SUMO drives a straight box along its lane: on curves its centre sits a few mm inside the lane centre.
    np.testing.assert_allclose(np.abs(snap.offset[6:]), 0.075, atol=5e-3)
    # SUMO shows the CAVs exactly where the bicycle model put them.
    np.testing.assert_allclose(sim.sumo_cav_positions(), snap.xy[:6], atol=1e-6)


def test_slow_vehicles_do_not_block_both_lanes_at_start(track):
    cfg = ScenarioConfig(n_slow=5)
    for seed in range(20):
        p = place_vehicles(track, cfg, np.random.default_rng(seed))
        s = track.centre_s_from_lane_s(0, p.slow_lane_s) * (p.slow_lane == 0) + track.centre_s_from_lane_s(
            1, p.slow_lane_s
        ) * (p.slow_lane == 1)
        for a in range(5):
            for b in range(a + 1, 5):
                if p.slow_lane[a] != p.slow_lane[b]:
                    gap = abs(s[a] - s[b])
                    assert min(gap, track.length - gap) >= cfg.slow.side_by_side_gap


def test_same_seed_same_scenario_other_seed_other_scenario(make_cosim):
    sim = make_cosim()
    a = sim.reset(3)
    xy_a, speeds_a = a.xy.copy(), None
    for _ in range(30):
        res = sim.step(np.full(6, 0.5), np.zeros(6))
    speeds_a = res.snapshot.speed.copy()
    b = sim.reset(3)
    np.testing.assert_array_equal(b.xy, xy_a)
    for _ in range(30):
        res = sim.step(np.full(6, 0.5), np.zeros(6))
    np.testing.assert_array_equal(res.snapshot.speed, speeds_a)
    c = sim.reset(4)
    assert not np.allclose(c.xy, xy_a)


def test_slow_vehicles_loop_forever_with_lane_discipline(make_cosim):
    sim = make_cosim(n_cavs=0, n_slow=3)
    snap = sim.reset(1)
    slow_lanes = snap.lane.copy()
    travelled = np.zeros(3)
    prev_s = snap.s.copy()
    for _ in range(1000):  # 100 s: more than a full loop at 0.2 m/s, through both junctions
        snap = sim.step(np.zeros(0), np.zeros(0)).snapshot
        travelled += np.mod(snap.s - prev_s, sim.track.length)
        prev_s = snap.s.copy()
        assert np.array_equal(snap.lane, slow_lanes)  # lane discipline
    assert np.all(travelled > sim.track.length)  # looped past the route's end
    assert set(sim.sumo.vehicle_ids()) == set(snap.ids)  # nobody lost
    assert np.all((snap.speed > 0.19) & (snap.speed <= 0.4 + 1e-9))  # the seeded speed range


def test_sumo_vehicles_react_to_a_moved_cav(make_cosim, track):
    """A slow vehicle stops behind a CAV parked in its lane (SUMO sees moveToXY vehicles)."""
    sim = make_cosim(n_cavs=1, n_slow=1)
    snap = sim.reset(0)
    lane, s_slow = int(snap.lane[1]), snap.s_on_lane[1, snap.lane[1]]
    xy, heading = track.lane_pose(lane, s_slow + 1.0)
    sim.set_cav_poses(np.array([0]), xy, heading, np.array([0.0]))
    collisions = 0
    for _ in range(300):
        res = sim.step(np.array([0.0]), np.array([0.0]))
        collisions += res.events.total
    assert collisions == 0
    assert res.snapshot.speed[1] < 0.01
    gap = np.mod(res.snapshot.s_on_lane[0, lane] - res.snapshot.s_on_lane[1, lane], track.lane_lengths[lane]) - 0.22
    assert 0.0 < gap < 0.3


def test_moved_cav_tracks_bicycle_state_exactly(make_cosim):
    sim = make_cosim(n_cavs=2, n_slow=0)
    sim.reset(0)
    for _ in range(50):
        sim.step(np.array([0.6, 0.8]), np.array([0.1, -0.05]))
        np.testing.assert_allclose(sim.sumo_cav_positions(), sim.snapshot.xy, atol=1e-6)


def test_reset_is_fast(make_cosim):
    sim = make_cosim()
    sim.reset(0)
    times = []
    for seed in range(5):
        sim.reset(seed)
        times.append(sim.last_reset_s)
    assert np.median(times) < 1.0  # sanity only; the benchmark reports the real figure


def test_second_live_simulation_in_one_process_is_refused(make_cosim):
    first = make_cosim(n_cavs=1, n_slow=0)
    first.reset(0)
    second = make_cosim(n_cavs=1, n_slow=0)
    with pytest.raises(SimulationError, match="one per process"):
        second.reset(0)
    first.close()
    second.reset(0)  # allowed once the first is closed


def test_too_many_vehicles_is_a_clear_error(make_cosim):
    from comocavs_sumo.base.errors import ConfigError

    sim = make_cosim(n_cavs=40, n_slow=20)
    with pytest.raises(ConfigError, match="do not fit on the ring"):
        sim.reset(0)


def test_respawn_moves_cav_to_a_free_place(make_cosim):
    sim = make_cosim()
    snap = sim.reset(0)
    snap = sim.respawn(np.array([2]))
    d = np.linalg.norm(snap.xy - snap.xy[2], axis=1)
    d[2] = np.inf
    assert d.min() >= 0.5
    assert snap.speed[2] == 0.0
    sim.step(np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(sim.sumo_cav_positions()[2], sim.snapshot.xy[2], atol=1e-6)


def test_cosim_close_is_idempotent():
    sim = CoSimulation(ScenarioConfig(n_cavs=1, n_slow=0))
    sim.reset(0)
    sim.close()
    sim.close()


def test_slow_vehicle_placed_at_a_junction_is_inserted_just_past_it(make_cosim, track):
    from unittest import mock

    from comocavs_sumo.sim import cosim as cosim_module

    real = cosim_module.place_vehicles

    def at_the_junctions(track_, cfg, rng):
        p = real(track_, cfg, rng)
        # Fronts exactly on the top and bottom junctions (the seam and half-way round).
        s = np.array([-0.11, track.lane_lengths[1] / 2 - 0.11]) % track.lane_lengths[np.array([0, 1])]
        return Placement(p.cav_lane, p.cav_lane_s, p.cav_offset, p.cav_heading_error, np.array([0, 1]), s, p.slow_speed)

    sim = make_cosim(n_cavs=1, n_slow=2)
    with mock.patch.object(cosim_module, "place_vehicles", at_the_junctions):
        snap = sim.reset(0)
    for lane, s in ((0, -0.11 % track.lane_lengths[0]), (1, track.lane_lengths[1] / 2 - 0.11)):
        xy, heading = track.lane_pose(lane, s)
        assert sim.sumo.front_on_junction(xy[0], heading[0], 0.22)  # the asked-for places are on junctions
    assert set(sim.sumo.vehicle_ids()) == set(snap.ids)
    assert snap.lane[1:].tolist() == [0, 1]
    for _ in range(20):
        snap = sim.step(np.zeros(1), np.zeros(1)).snapshot
    assert set(sim.sumo.vehicle_ids()) == set(snap.ids)


def _sumo_lanes_and_slow_states(make_cosim, radius: float, steps: int, steering_noise: float) -> list[tuple]:
    """SUMO's lane of every vehicle and the slow vehicles' positions per step, CAVs driven by the rule driver (plus
    steering noise)."""
    from comocavs_sumo.base.config import SumoParams
    from comocavs_sumo.control.rule import RuleController

    sim = make_cosim(sumo=SumoParams(move_match_radius=radius))
    snap = sim.reset(2)
    rule = RuleController(sim.track, sim.cfg)
    rule.reset(snap)
    rng = np.random.default_rng(2)
    states = []
    for _ in range(steps):
        cmd = rule.act(sim.snapshot)
        res = sim.step(cmd.speed, cmd.steering + rng.normal(0.0, steering_noise, sim.cfg.n_cavs))
        hit = res.events.involved_cavs()
        if len(hit):
            rule.on_respawn(hit, sim.respawn(hit))
        states.append((tuple(sim.sumo_lane_ids()), tuple(sim.snapshot.xy[sim.cfg.n_cavs :].ravel())))
    sim.close()
    return states


@pytest.mark.parametrize("steering_noise", [0.0, 0.3])
def test_small_move_match_radius_gives_sumo_the_same_lanes_as_its_default(make_cosim, steering_noise):
    # The default 2 m radius (faster moveToXY) against SUMO's own 100 SUMO m = 10 lab m: same lanes, same slow traffic.
    # (With 0.5 m SUMO puts a CAV on another lane at step 5 of the noise-free run.)
    default = _sumo_lanes_and_slow_states(make_cosim, ScenarioConfig().sumo.move_match_radius, 400, steering_noise)
    assert default == _sumo_lanes_and_slow_states(make_cosim, 10.0, 400, steering_noise)


@pytest.mark.parametrize("lane_change_model", [None, "LC2013"])
def test_sumo_vtypes_take_the_runtime_config_not_the_net_files_defaults(lane_change_model):
    """Every vType value a scenario config sets reaches SUMO, even where the route file holds other numbers (the
    net is built once from the defaults); slow vehicles faster than the default maximum depart and keep their speed."""
    cfg = ScenarioConfig(
        n_cavs=2,
        n_slow=2,
        cav=VehicleParams(length=0.2, width=0.1, v_max=1.4),
        slow=SlowTrafficParams(
            speed_min=0.55,
            speed_max=0.6,
            length=0.25,
            width=0.11,
            accel=0.7,
            decel=1.2,
            emergency_decel=4.0,
            min_gap=0.08,
            tau=0.8,
        ),
        sumo_driver=SumoDriverParams(accel=1.2, decel=1.8, emergency_decel=4.5, tau=0.6, min_gap=0.12),
    )
    sim = CoSimulation(cfg, cav_lane_change_model=lane_change_model)
    try:
        sim.reset(0)
        vt, L = libsumo.vehicletype, to_sumo_length
        s = cfg.slow
        expected = {
            (SLOW_TYPE, "getMaxSpeed"): L(s.speed_max),
            (SLOW_TYPE, "getLength"): L(s.length),
            (SLOW_TYPE, "getWidth"): L(s.width),
            (SLOW_TYPE, "getAccel"): L(s.accel),
            (SLOW_TYPE, "getDecel"): L(s.decel),
            (SLOW_TYPE, "getEmergencyDecel"): L(s.emergency_decel),
            (SLOW_TYPE, "getMinGap"): L(s.min_gap),
            (SLOW_TYPE, "getTau"): s.tau,
            (CAV_TYPE, "getLength"): L(cfg.cav.length),
            (CAV_TYPE, "getWidth"): L(cfg.cav.width),
        }
        if lane_change_model is not None:
            d, driven = cfg.sumo_driver, SUMO_DRIVEN_CAV_TYPES[lane_change_model]
            expected |= {
                (driven, "getMaxSpeed"): L(cfg.cav.v_max),
                (driven, "getLength"): L(cfg.cav.length),
                (driven, "getWidth"): L(cfg.cav.width),
                (driven, "getAccel"): L(d.accel),
                (driven, "getDecel"): L(d.decel),
                (driven, "getEmergencyDecel"): L(d.emergency_decel),
                (driven, "getMinGap"): L(d.min_gap),
                (driven, "getTau"): d.tau,
            }
        for (type_id, getter), value in expected.items():
            assert getattr(vt, getter)(type_id) == pytest.approx(value), (type_id, getter)
        for _ in range(5):
            res = sim.step(np.zeros(2), np.zeros(2)) if lane_change_model is None else sim.step(None, None)
        assert np.all(res.snapshot.speed[2:] >= s.speed_min - 1e-6)
    finally:
        sim.close()


RESPAWN_IN_DENSE_SUMO_TRAFFIC = """
import numpy as np
from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.sim.cosim import CoSimulation
sim = CoSimulation(ScenarioConfig(n_cavs=16, n_slow=8), cav_lane_change_model="LC2013")
sim.reset(4)
respawned = 0
for _ in range(300):
    res = sim.step(None, None)
    hit = res.events.involved_cavs()
    if len(hit):
        respawned += len(hit)
        snap = sim.respawn(hit)
        assert np.all(snap.speed[hit] == 0.0)
sim.close()
print("respawned", respawned)
"""


def test_sumo_driven_cavs_respawn_mid_lane_change_without_crashing_sumo():
    """Re-spawned SUMO-driven CAVs are inserted anew: moved with moveToXY in the middle of a continuous lane change,
    SUMO segfaulted two steps later (this scenario and seed). Run in a child process, so a crash is a failure here."""
    res = subprocess.run(
        [sys.executable, "-c", RESPAWN_IN_DENSE_SUMO_TRAFFIC], capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert int(res.stdout.split()[-1]) >= 2  # the collisions (and re-spawns) that crashed SUMO happen
