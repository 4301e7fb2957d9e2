"""The safety shield on hand-placed traffic (pure math on snapshots) and in closed loop with real SUMO."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from snapshots import random_snapshot

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.lanes import LEFT_LANE, RIGHT_LANE
from comocavs_sumo.base.paths import MAP_PATH
from comocavs_sumo.control.shield import SafetyShield, ShieldParams
from comocavs_sumo.geometry.track import load_track
from comocavs_sumo.sim.bicycle import BicycleState, KinematicBicycle
from comocavs_sumo.sim.collisions import box_corners
from comocavs_sumo.sim.snapshot import Snapshot

TRACK = load_track(MAP_PATH)
CFG = ScenarioConfig(n_cavs=2, n_slow=1)
STRAIGHT = np.zeros(2)
"""Steering commands of two CAVs (the speed rules other than the edge guard do not read them)."""


def placed(lanes: list[int], s: list[float], speeds: list[float], n_cavs: int = 2) -> Snapshot:
    """A snapshot with vehicles on lane centres at lane arc lengths ``s`` (only what the shield reads is filled in)."""
    lanes_a = np.array(lanes)
    s_own = np.array(s, dtype=float)
    centre_offset = TRACK.lane_centre_offset[lanes_a]
    # Both lanes' arc lengths of the same foot point scale with the lane lengths.
    frac = s_own / TRACK.lane_lengths[lanes_a]
    s_on_lane = frac[:, None] * TRACK.lane_lengths[None, :]
    v = len(lanes)
    zeros = np.zeros(v)
    return Snapshot(
        step=0,
        time=0.0,
        n_cavs=n_cavs,
        ids=tuple(f"v{i}" for i in range(v)),
        xy=np.zeros((v, 2)),
        heading=zeros,
        speed=np.array(speeds, dtype=float),
        lane=lanes_a,
        s=frac * TRACK.length,
        offset=centre_offset,
        lane_s=s_own,
        s_on_lane=s_on_lane,
        road_heading=zeros,
        road_curvature=zeros,
        lateral_speed=zeros,
        length=np.full(v, CFG.cav.length),
        width=np.full(v, CFG.cav.width),
        corners=np.zeros((v, 4, 2)),
        steering=np.zeros(n_cavs),
        lateral_extent=np.stack([centre_offset - 0.5 * CFG.cav.width, centre_offset + 0.5 * CFG.cav.width], axis=1),
    )


def test_speed_cap_brakes_behind_a_slow_leader_and_leaves_free_road_alone():
    shield = SafetyShield(TRACK, CFG)
    # CAV 0 at 1 m/s is 0.15 m (bumpers) behind a slow vehicle at 0.2 m/s; CAV 1 is alone on the other lane.
    snap = placed([LEFT_LANE, RIGHT_LANE, LEFT_LANE], [2.0, 6.0, 2.0 + CFG.cav.length + 0.15], [1.0, 1.0, 0.2])
    gaps = shield.gaps(snap)
    assert gaps.front_gap[0, LEFT_LANE] == pytest.approx(0.15, abs=1e-6)
    capped = shield.speed(snap, gaps, np.array([LEFT_LANE, RIGHT_LANE]), np.array([1.0, 1.0]), STRAIGHT)
    assert capped[0] < 0.45 and capped[1] == 1.0
    # Its target lane is watched too: heading for the left lane, CAV 1 slows for the slow vehicle there.
    snap = placed([LEFT_LANE, RIGHT_LANE, LEFT_LANE], [9.0, 2.0, 2.0 + CFG.cav.length + 0.15], [1.0, 1.0, 0.2])
    capped = shield.speed(snap, shield.gaps(snap), np.array([LEFT_LANE, LEFT_LANE]), np.array([1.0, 1.0]), STRAIGHT)
    assert capped[0] == 1.0 and capped[1] < 0.45
    # Touching: the cap is the leader's speed or less, never negative.
    snap = placed([LEFT_LANE, RIGHT_LANE, LEFT_LANE], [2.0, 6.0, 2.0 + CFG.cav.length], [1.0, 1.0, 0.2])
    capped = shield.speed(snap, shield.gaps(snap), np.array([LEFT_LANE, RIGHT_LANE]), np.array([1.0, 1.0]), STRAIGHT)
    assert 0.0 <= capped[0] <= 0.2


def test_announced_lanes_make_a_follower_brake_for_a_cav_before_it_crosses_over():
    # CAV 0 on the left lane, about 0.1 m (bumpers) ahead of CAV 1 on the right lane, has announced the right lane.
    beside = 2.0 * TRACK.lane_lengths[RIGHT_LANE] / TRACK.lane_lengths[LEFT_LANE]  # CAV 1 level with s = 2.0 m
    snap = placed([LEFT_LANE, RIGHT_LANE, LEFT_LANE], [2.0 + CFG.cav.length + 0.1, beside, 9.0], [0.2, 1.0, 0.2])
    target = np.array([RIGHT_LANE, RIGHT_LANE])
    for announced_lanes, braked in ((False, False), (True, True)):
        shield = SafetyShield(TRACK, CFG, ShieldParams(announced_lanes=announced_lanes))
        capped = shield.speed(snap, shield.gaps(snap, announced=target), target, np.array([0.2, 1.0]), STRAIGHT)
        assert (capped[1] < 0.5) == braked, (announced_lanes, capped)
    # Without the setting, what a CAV announces is not read at all.
    shield = SafetyShield(TRACK, CFG)
    assert np.array_equal(shield.gaps(snap, announced=target).front_gap, shield.gaps(snap).front_gap)


def test_lane_check_refuses_a_change_beside_a_vehicle_and_allows_a_free_lane():
    shield = SafetyShield(TRACK, CFG, ShieldParams(max_change_curvature=None))  # bends: see the next test
    # CAV 0 on the left lane with a vehicle right beside it on the right lane; CAV 1 on the right lane, nobody on
    # its left.
    snap = placed(
        [LEFT_LANE, RIGHT_LANE, RIGHT_LANE],
        [2.0, 7.0, 2.0 * TRACK.lane_lengths[RIGHT_LANE] / TRACK.lane_lengths[LEFT_LANE]],
        [0.8, 0.8, 0.3],
    )
    gaps = shield.gaps(snap)
    current = np.array([LEFT_LANE, RIGHT_LANE])
    chosen = np.array([RIGHT_LANE, LEFT_LANE])
    assert shield.lanes(snap, gaps, current, chosen).tolist() == [LEFT_LANE, LEFT_LANE]
    # Staying is always allowed.
    assert shield.lanes(snap, gaps, current, current).tolist() == current.tolist()
    # A fast vehicle closing from behind in the new lane needs more room than a slow one.
    ego_on_right = 2.0 * TRACK.lane_lengths[RIGHT_LANE] / TRACK.lane_lengths[LEFT_LANE]
    far_enough_slow = placed(
        [LEFT_LANE, RIGHT_LANE, RIGHT_LANE], [2.0, 7.0, ego_on_right - CFG.cav.length - 0.25], [0.5, 0.8, 0.3]
    )
    assert shield.lanes(far_enough_slow, shield.gaps(far_enough_slow), current, chosen)[0] == RIGHT_LANE
    closing_fast = dataclasses.replace(far_enough_slow, speed=np.array([0.5, 0.8, 1.0]))
    assert shield.lanes(closing_fast, shield.gaps(closing_fast), current, chosen)[0] == LEFT_LANE


def test_no_lane_change_starts_before_a_tight_bend():
    shield = SafetyShield(TRACK, CFG)
    s_grid = np.linspace(0.0, TRACK.length, 400, endpoint=False)
    bend = np.abs(TRACK.centre.curvature_at_s(s_grid))
    lane_s = lambda ring_s: ring_s / TRACK.length * TRACK.lane_lengths[LEFT_LANE]  # noqa: E731
    in_bend = float(s_grid[np.argmax(bend)])
    straight = float(
        s_grid[np.argmin([np.abs(TRACK.centre.curvature_at_s(np.array([x, x + 0.3, x + 0.6]))).max() for x in s_grid])]
    )
    for ring_s, allowed in ((in_bend, False), (straight, True)):
        snap = placed(
            [LEFT_LANE, LEFT_LANE, LEFT_LANE],
            [lane_s(ring_s), lane_s(ring_s) + 5.0, lane_s(ring_s) + 8.0],
            [0.8, 0.8, 0.3],
        )
        lanes = shield.lanes(
            snap, shield.gaps(snap), np.array([LEFT_LANE, LEFT_LANE]), np.array([RIGHT_LANE, LEFT_LANE])
        )
        assert (lanes[0] == RIGHT_LANE) == allowed, ring_s


def _change_to_right(ego_s: float, other_s: float, ego_v: float, other_v: float) -> Snapshot:
    """CAV 0 on the left lane at ``ego_s`` wanting the right lane, where one vehicle drives at ``other_s`` (both in
    left-lane arc length, so ahead and behind read as on the left lane); CAV 1 far away."""
    right = TRACK.lane_lengths[RIGHT_LANE] / TRACK.lane_lengths[LEFT_LANE]
    return placed([LEFT_LANE, RIGHT_LANE, RIGHT_LANE], [ego_s, 9.0 * right, other_s * right], [ego_v, 0.8, other_v])


def _right_lane_kept(shield: SafetyShield, snap: Snapshot) -> bool:
    lanes = shield.lanes(snap, shield.gaps(snap), np.array([LEFT_LANE, RIGHT_LANE]), np.array([RIGHT_LANE, RIGHT_LANE]))
    return bool(lanes[0] == RIGHT_LANE)


def test_safe_speed_lane_check_follows_krauss_and_the_gaps_over_a_lane_change():
    shield = SafetyShield(TRACK, CFG, ShieldParams(max_change_curvature=None, lane_change_check="safe_speed"))
    length = CFG.cav.length
    # Beside a vehicle (overlapping boxes along the road): never.
    assert not _right_lane_kept(shield, _change_to_right(2.0, 2.05, 0.8, 0.8))
    # A leader 0.25 m ahead (bumpers) pulling away: room, though the flat gaps ask 0.3 m.
    ahead = _change_to_right(2.0, 2.0 + length + 0.25, 0.6, 0.9)
    assert _right_lane_kept(shield, ahead)
    assert not _right_lane_kept(SafetyShield(TRACK, CFG, ShieldParams(max_change_curvature=None)), ahead)
    # The same gap to a crawling leader: the ego would have to brake far below its speed at once.
    assert not _right_lane_kept(shield, _change_to_right(2.0, 2.0 + length + 0.25, 0.9, 0.1))
    # ... but with a long gap it can follow it.
    assert _right_lane_kept(shield, _change_to_right(2.0, 2.0 + length + 1.2, 0.9, 0.1))
    # A follower 0.3 m behind: fine when it is slower, not when it closes at 0.6 m/s (the gap would shut within
    # the lane change, and it could not follow by braking one step).
    assert _right_lane_kept(shield, _change_to_right(2.0, 2.0 - length - 0.3, 0.8, 0.6))
    assert not _right_lane_kept(shield, _change_to_right(2.0, 2.0 - length - 0.3, 0.3, 0.9))
    # An empty lane.
    assert _right_lane_kept(shield, _change_to_right(2.0, 7.0, 0.8, 0.8))


def test_disabled_shield_passes_everything_through():
    shield = SafetyShield(TRACK, CFG, ShieldParams(enabled=False))
    snap = placed([LEFT_LANE, RIGHT_LANE, RIGHT_LANE], [2.0, 7.0, 2.05], [0.8, 0.8, 0.3])
    gaps = shield.gaps(snap)
    assert shield.lanes(snap, gaps, np.array([0, 1]), np.array([1, 0])).tolist() == [1, 0]
    assert shield.speed(snap, gaps, np.array([1, 0]), np.array([1.0, 0.7]), STRAIGHT).tolist() == [1.0, 0.7]


@pytest.mark.parametrize(
    "field, value", [("headway", 0.0), ("decel", -1.0), ("min_gap", -0.1), ("lane_change_time", -0.5)]
)
def test_bad_shield_settings_are_config_errors(field, value):
    with pytest.raises(ConfigError, match=f"shield.{field} = {value} is out of range"):
        ShieldParams(**{field: value})


def test_an_unknown_lane_change_rule_is_a_config_error():
    message = "shield.lane_change_check = 'wide' is not a rule; allowed: gaps, safe_speed"
    with pytest.raises(ConfigError, match=re.escape(message)):
        ShieldParams(lane_change_check="wide")


def test_capped_speed_says_which_rule_lowered_each_command():
    shield = SafetyShield(TRACK, CFG)
    # CAV 0 close behind a slow vehicle; CAV 1 alone but heading for the other lane (away from its target centre).
    snap = placed([LEFT_LANE, RIGHT_LANE, LEFT_LANE], [2.0, 6.0, 2.0 + CFG.cav.length + 0.15], [1.0, 1.0, 0.2])
    gaps = shield.gaps(snap)
    target = np.array([LEFT_LANE, LEFT_LANE])
    speed, by_safe_speed, by_lane_change, by_edge = shield.capped_speed(
        snap, gaps, target, np.array([1.0, 0.9]), STRAIGHT
    )
    np.testing.assert_array_equal(speed, shield.speed(snap, gaps, target, np.array([1.0, 0.9]), STRAIGHT))
    assert by_safe_speed.tolist() == [True, False] and by_lane_change.tolist() == [False, True]
    assert not by_edge.any()  # the edge guard is off by default
    assert speed[1] == pytest.approx(shield.p.lane_change_speed)
    # A command already below both caps is lowered by neither.
    speed, by_safe_speed, by_lane_change, _ = shield.capped_speed(snap, gaps, target, np.array([0.0, 0.3]), STRAIGHT)
    assert speed.tolist() == [0.0, 0.3] and not by_safe_speed.any() and not by_lane_change.any()


def posed(lane_s: list[float], lanes: list[int], off_centre: list[float], heading_error: list[float]) -> Snapshot:
    """CAVs at lane arc lengths ``lane_s``, ``off_centre`` m left of their lane's centre line and turned
    ``heading_error`` rad left of the road (a consistent pose: position, heading, projection)."""
    lanes_a = np.array(lanes)
    xy, road = TRACK.lane_pose(lanes_a, np.array(lane_s, dtype=float))
    xy = xy + np.array(off_centre)[:, None] * np.stack([-np.sin(road), np.cos(road)], axis=1)
    proj = TRACK.project(xy)
    n = len(lanes)
    return dataclasses.replace(
        placed(lanes, lane_s, [0.6] * n, n_cavs=n),
        xy=xy,
        heading=road + np.array(heading_error),
        offset=proj.offset,
        road_heading=proj.heading,
        road_curvature=proj.curvature,
    )


def leaves_road(snap: Snapshot, speed: np.ndarray, steering: np.ndarray, steps: int) -> np.ndarray:
    """Whether each CAV's box gets a corner beyond a road edge within ``steps`` steps of these commands."""
    bicycle = KinematicBicycle(CFG.cav, CFG.dt)
    n = snap.n_cavs
    state = BicycleState(snap.xy[:n, 0], snap.xy[:n, 1], snap.heading[:n], snap.speed[:n], snap.steering[:n])
    left = np.zeros(n, dtype=bool)
    for _ in range(steps):
        state = bicycle.step(state, speed, steering)
        corners = box_corners(state.xy, state.psi, snap.length[:n], snap.width[:n])
        left |= np.abs(TRACK.project(corners).offset).max(axis=1) > TRACK.half_width
    return left


def test_edge_guard_slows_a_cav_that_ends_a_lane_change_heading_off_the_road():
    # CAV 0 is 2 cm short of the left lane's centre, turned 0.3 rad towards the left edge (how the experts end lane
    # changes); CAV 1 drives straight on the right lane's centre. Both ask for 1 m/s, steering straight.
    snap = posed([3.0, 8.0], [LEFT_LANE, RIGHT_LANE], [-0.02, 0.0], [0.3, 0.0])
    asked, steering = np.array([1.0, 1.0]), np.zeros(2)
    shield = SafetyShield(TRACK, CFG, ShieldParams(edge_horizon=0.2))
    assert leaves_road(snap, asked, steering, 2).tolist() == [True, False]
    speed, *_, by_edge = shield.capped_speed(snap, shield.gaps(snap), np.array([0, 1]), asked, steering)
    assert by_edge.tolist() == [True, False] and speed[0] < 0.6 and speed[1] == 1.0
    assert not leaves_road(snap, speed, steering, 2).any()
    # Steering back towards the lane, it may go faster; off (the default), the guard changes nothing.
    back = np.array([-CFG.cav.steer_max, 0.0])
    assert shield.edge_speed(snap, asked, back)[0] > speed[0]
    default = SafetyShield(TRACK, CFG)
    assert default.capped_speed(snap, default.gaps(snap), np.array([0, 1]), asked, steering).by_edge.tolist() == [
        False,
        False,
    ]


def test_edge_guard_slows_only_cavs_that_would_leave_the_road_and_keeps_them_on_it():
    """On random poses (CAVs in bends, off their lanes' centres, turned up to 0.3 rad) and random commands: the
    guard lowers a speed only where the command would take the box over an edge within the look-ahead; its speed
    keeps the box on the road, unless even the hardest braking the vehicle allows would not (then it brakes so)."""
    cfg = ScenarioConfig(n_cavs=16, n_slow=0)
    shield = SafetyShield(TRACK, cfg, ShieldParams(edge_horizon=0.2))
    lowered_on_road = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        snap = random_snapshot(TRACK, cfg, rng, spread=TRACK.length)
        n = snap.n_cavs
        asked = rng.uniform(0.0, cfg.cav.v_max, n)
        steering = rng.uniform(-cfg.cav.steer_max, cfg.cav.steer_max, n)
        speed = shield.edge_speed(snap, asked, steering)
        corners = box_corners(snap.xy[:n], snap.heading[:n], snap.length[:n], snap.width[:n])
        on_road = np.abs(TRACK.project(corners).offset).max(axis=1) <= TRACK.half_width
        lowered = speed < asked
        assert np.all(speed <= asked)
        np.testing.assert_array_equal(lowered[on_road], leaves_road(snap, asked, steering, 2)[on_road])
        hopeless = leaves_road(snap, np.zeros(n), steering, 2)
        assert np.all(~leaves_road(snap, speed, steering, 2)[on_road & ~hopeless])
        assert np.all(speed[on_road & hopeless] == 0.0)
        lowered_on_road += int(lowered[on_road].sum())
    assert lowered_on_road >= 20  # the draws do put CAVs at the edge


def numpy_steering_preview(snap, speed, steering, bicycle, steps, margin, accel, top_speed):
    """The steering preview as it was written in numpy before its compiled kernel (the reference): every CAV and
    candidate moved ahead at once, step by step."""
    from comocavs_sumo.base.units import wrap_angle
    from comocavs_sumo.control.shield import curve_steering

    cav, n = bicycle.p, snap.n_cavs
    step = np.inf if cav.steer_rate_limit is None else cav.steer_rate_limit * bicycle.dt
    low = np.maximum(snap.steering[:n] - step, -cav.steer_max)
    high = np.minimum(snap.steering[:n] + step, cav.steer_max)
    nominal = np.clip(steering, low, high)
    spread = np.linspace(0.0, 1.0, 9)
    candidates = np.concatenate([nominal[:, None], low[:, None] + (high - low)[:, None] * spread], axis=1)
    k = candidates.shape[1]
    state = BicycleState(
        *(np.repeat(a[:n], k) for a in (snap.xy[:, 0], snap.xy[:, 1], snap.heading, snap.speed)),
        np.repeat(snap.steering[:n], k),
    )
    v_cmd, command = np.repeat(np.asarray(speed, dtype=float), k), candidates.ravel()
    length, width = np.repeat(snap.length[:n], k), np.repeat(snap.width[:n], k)
    reach = np.zeros(n * k)
    for _ in range(steps):
        state = bicycle.step(state, v_cmd, command)
        corners = TRACK.project(box_corners(state.xy, state.psi, length, width))
        reach = np.maximum(reach, np.abs(corners.offset).max(axis=1))
        centre = TRACK.project(state.xy)
        beta, ahead = curve_steering(centre.curvature, centre.offset, cav)
        command = ahead + wrap_angle(centre.heading - beta - state.psi)
        v_cmd = np.minimum(v_cmd + accel * bicycle.dt, top_speed)
    excess = (reach - (TRACK.half_width - margin)).reshape(n, k)
    safe = excess <= 0.0
    distance = np.where(safe, np.abs(candidates - nominal[:, None]), np.inf)
    best = np.where(safe.any(axis=1), np.argmin(distance, axis=1), np.argmin(excess, axis=1))
    return np.where(safe[:, 0], steering, candidates[np.arange(n), best])


@pytest.mark.parametrize("steer_rate_limit", [None, 4.0])
def test_the_compiled_steering_preview_chooses_what_the_numpy_one_chose(steer_rate_limit):
    """On random poses (bends, off the lane centres, turned, some at the edge) and random commands: the compiled
    kernel returns the numpy reference's steering (within 1e-9: the same choices), replacements of both kinds included
    (a safe candidate found, or none and the least bad)."""
    cfg = ScenarioConfig(n_cavs=16, n_slow=0)
    cfg = dataclasses.replace(cfg, cav=dataclasses.replace(cfg.cav, steer_rate_limit=steer_rate_limit))
    shield = SafetyShield(TRACK, cfg, ShieldParams(steering_preview_steps=6))
    replaced = 0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        snap = random_snapshot(TRACK, cfg, rng, spread=TRACK.length)
        speed = rng.uniform(0.0, cfg.cav.v_max, snap.n_cavs)
        steering = rng.uniform(-cfg.cav.steer_max, cfg.cav.steer_max, snap.n_cavs)
        got = shield.steering(snap, speed, steering)
        p = shield.p
        expected = numpy_steering_preview(
            snap, speed, steering, shield.bicycle, 6, p.steering_preview_margin, p.steering_preview_accel, cfg.cav.v_max
        )
        # 1e-9: the kernel's trigonometry is libm's, numpy's may be its own SIMD code on another CPU; a different
        # choice of steering would differ by far more
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-9)
        replaced += int(np.sum(got != steering))
    assert replaced >= 30  # the draws do put commands over the edge


def numpy_edge_speed(shield, snap, speed, steering):
    """The edge guard as it was written in numpy before its compiled kernel (the reference)."""
    fractions = np.array([1.0, 0.85, 0.7, 0.55, 0.4, 0.3, 0.2, 0.1, 0.05])
    asked, steering = np.asarray(speed, dtype=float), np.asarray(steering, dtype=float)
    out, rows = np.zeros_like(asked), np.arange(snap.n_cavs)
    for fraction in fractions:
        state = BicycleState(
            snap.xy[rows, 0], snap.xy[rows, 1], snap.heading[rows], snap.speed[rows], snap.steering[rows]
        )
        stays = np.ones(len(rows), dtype=bool)
        for _ in range(shield._edge_steps):
            state = shield.bicycle.step(state, asked[rows] * fraction, steering[rows])
            corners = box_corners(state.xy, state.psi, snap.length[rows], snap.width[rows])
            stays &= np.abs(TRACK.project(corners).offset).max(axis=1) <= TRACK.half_width
        out[rows[stays]] = asked[rows[stays]] * fraction
        rows = rows[~stays]
        if not len(rows):
            break
    return out


def test_the_compiled_edge_guard_gives_the_numpy_guards_speeds():
    """On random poses and commands (some at the edge, some hopeless): the compiled kernel's speeds are the numpy
    reference's (within 1e-9: the same fractions)."""
    cfg = ScenarioConfig(n_cavs=16, n_slow=0)
    shield = SafetyShield(TRACK, cfg, ShieldParams(edge_horizon=0.2))
    lowered = 0
    for seed in range(30):
        rng = np.random.default_rng(100 + seed)
        snap = random_snapshot(TRACK, cfg, rng, spread=TRACK.length)
        asked = rng.uniform(0.0, cfg.cav.v_max, snap.n_cavs)
        steering = rng.uniform(-cfg.cav.steer_max, cfg.cav.steer_max, snap.n_cavs)
        got = shield.edge_speed(snap, asked, steering)
        np.testing.assert_allclose(got, numpy_edge_speed(shield, snap, asked, steering), rtol=0.0, atol=1e-9)
        lowered += int(np.sum(got < asked))
    assert lowered >= 30
