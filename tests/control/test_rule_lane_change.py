"""The rule driver's opt-in lane-change settings (issue 28's teacher): the edge preview, the turn-back bound, the
low-speed heading gain and the lane choice by promised speed; hand-built snapshots, and the real simulation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from snapshots import random_snapshot, rule_motions

from comocavs_sumo.base.config import ScenarioConfig, SlowTrafficParams
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.control.gaps import LaneGaps
from comocavs_sumo.control.rule import RuleController, RuleDriverParams, ShieldedRuleController
from comocavs_sumo.control.shield import SafetyShield, ShieldParams
from comocavs_sumo.evaluation.runner import run_episode
from comocavs_sumo.sim.cosim import CoSimulation

FAST_CHANGES = dict(max_approach_angle=0.4, turn_back_curvature=2.0, heading_gain_speed=0.8)
"""Lane changes at up to 0.4 rad: without the edge preview they take boxes over the edge (measured below)."""


def test_the_edge_preview_changes_only_commands_that_would_leave_the_road_and_keeps_the_others(track):
    cfg = ScenarioConfig(n_cavs=12, n_slow=3)
    rng = np.random.default_rng(7)
    plain = RuleDriverParams(**FAST_CHANGES)
    previewed = dataclasses.replace(plain, edge_preview_steps=6)
    changed = 0
    for _ in range(30):
        snap = random_snapshot(track, cfg, rng)
        target = rng.integers(0, 2, cfg.n_cavs)
        (speed, steer_plain), (speed_b, steer_previewed) = rule_motions(track, cfg, snap, target, plain, previewed)
        assert np.array_equal(speed, speed_b)  # the preview steers; it never brakes
        moved = steer_plain != steer_previewed
        changed += int(moved.sum())
        # A box well inside the road, heading along it and not about to turn hard, keeps its command.
        n = cfg.n_cavs
        inside = np.abs(snap.lateral_extent[:n]).max(axis=1) < track.half_width - 0.05
        along = np.abs(wrap_angle(snap.heading[:n] - snap.road_heading[:n])) < 0.05
        calm = (np.abs(steer_plain) < 0.2) & (np.abs(snap.steering[:n]) < 0.2)
        assert not np.any(moved & inside & along & calm)
    assert changed > 0


def test_a_lane_can_promise_speed_where_a_longer_gap_promises_none(track):
    """Behind a leader at 0.3 m/s 0.8 m ahead, the other lane's leader is 1.0 m ahead but crawls at 0.1 m/s: the gap
    rule changes lanes for the longer gap, the speed rule does not (0.45 m/s against 0.25 m/s over 4 s)."""
    cfg = ScenarioConfig(n_cavs=1, n_slow=0)
    snap = random_snapshot(track, cfg, np.random.default_rng(0))
    gaps = LaneGaps(
        front_gap=np.array([[0.8, 1.0]]),
        front_speed=np.array([[0.3, 0.1]]),
        rear_gap=np.array([[5.0, 5.0]]),
        rear_speed=np.array([[0.0, 0.0]]),
    )
    decisions = {}
    for horizon in (None, 4.0):
        driver = RuleController(track, cfg, params=RuleDriverParams(lane_speed_horizon=horizon, min_front_gap=0.4))
        driver.target_lane = np.array([0])
        driver.choose_lanes(snap, gaps)
        decisions[horizon] = int(driver.target_lane[0])
    assert decisions == {None: 1, 4.0: 0}
    # With the other lane's leader as fast as the CAV may drive, the speed rule changes too.
    gaps.front_speed[0, 1] = 1.0
    driver.target_lane = np.array([0])
    driver.hold[:] = 0
    driver.choose_lanes(snap, gaps)
    assert driver.target_lane[0] == 1


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("heading_gain_speed", 0.0, "> 0 m/s, or null"),
        ("turn_back_curvature", -1.0, "> 0 1/m, or null"),
        ("lane_speed_horizon", 0.0, "> 0 s, or null"),
        ("max_heading_gain_factor", 0.5, ">= 1"),
        ("edge_preview_steps", -1, "an integer 0 to 50"),
        ("edge_preview_steps", 2.5, "an integer 0 to 50"),
        ("edge_margin", -0.01, ">= 0 m"),
    ],
)
def test_the_lane_change_settings_are_checked(field, value, allowed):
    with pytest.raises(ConfigError, match=rf"teacher\.{field} = .* is out of range; allowed: {allowed}"):
        RuleDriverParams(**{field: value})


@pytest.mark.sumo
def test_behind_crawling_blockers_the_edge_preview_keeps_fast_lane_changes_on_the_road(track):
    """Lane changes at 0.4 rad behind blockers at 0.1-0.2 m/s (the suite's crawling_blockers, seed 0, 1,000 steps):
    without a preview the boxes leave the road; with the driver's own preview, or with the shield's steering preview
    in front of a driver that has none, no box does, at no cost in speed."""
    cfg = ScenarioConfig(n_cavs=8, n_slow=4, slow=SlowTrafficParams(speed_min=0.1, speed_max=0.2))
    shield = ShieldParams(lane_change_speed=None, max_change_curvature=None)
    results = {}
    for name, driver_steps, shield_steps in (("none", 0, 0), ("driver", 6, 0), ("shield", 0, 6)):
        params = RuleDriverParams(**FAST_CHANGES, edge_preview_steps=driver_steps)
        with CoSimulation(cfg, track=track) as sim:
            driver = ShieldedRuleController(track, cfg, params=params)
            driver.shield = SafetyShield(track, cfg, dataclasses.replace(shield, steering_preview_steps=shield_steps))
            results[name] = run_episode(driver, sim, 0, 1000)
    assert results["none"].road_departures > 0
    for name in ("driver", "shield"):
        assert results[name].road_departures == 0, name
        assert results[name].mean_speed > 0.95 * results["none"].mean_speed, name


def test_the_shield_leaves_steering_alone_without_its_preview(track):
    cfg = ScenarioConfig(n_cavs=12, n_slow=3)
    snap = random_snapshot(track, cfg, np.random.default_rng(3))
    steering = np.linspace(-0.6, 0.6, cfg.n_cavs)
    for params in (ShieldParams(), ShieldParams(enabled=False, steering_preview_steps=6)):
        assert SafetyShield(track, cfg, params).steering(snap, snap.speed[: cfg.n_cavs], steering) is steering
    previewed = SafetyShield(track, cfg, ShieldParams(steering_preview_steps=6))
    assert not np.array_equal(previewed.steering(snap, snap.speed[: cfg.n_cavs], steering), steering)


def test_the_steering_preview_settings_are_checked():
    with pytest.raises(ConfigError, match=r"shield\.steering_preview_steps = 51 is out of range; allowed: an integer"):
        ShieldParams(steering_preview_steps=51)
    with pytest.raises(ConfigError, match=r"shield\.steering_preview_margin = -1 is out of range; allowed: >= 0"):
        ShieldParams(steering_preview_margin=-1)
