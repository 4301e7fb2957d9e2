"""The compiled observation and reward kernels against plain numpy references, on hand-built snapshots (no SUMO)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from snapshots import random_snapshot

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.lanes import NO_LANE
from comocavs_sumo.envs.observations import (
    ExpertObservationBuilder,
    ExpertObservationParams,
    GateObservationBuilder,
    GateObservationParams,
)
from comocavs_sumo.envs.rewards import (
    REWARD_TERMS,
    ExpertRewards,
    ExpertRewardWeights,
    ExpertRewardWeightValues,
    slower_leader_gap,
)
from comocavs_sumo.sim.collisions import CollisionEvents

CFG = ScenarioConfig(n_cavs=4, n_slow=3)
SEEDS = range(12)


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def ego_frame(points, ego_xy, ego_heading, scale):
    """Points (K, 2) in the frame of an ego (x forward, y left), divided by ``scale``."""
    d = np.asarray(points) - ego_xy
    c, s = np.cos(ego_heading), np.sin(ego_heading)
    return np.stack([c * d[:, 0] + s * d[:, 1], c * d[:, 1] - s * d[:, 0]], axis=1) / scale


def nearest(snap, i, k):
    """The k nearest other vehicles (stable order on ties) and their centre distances."""
    d = np.hypot(*(snap.xy - snap.xy[i]).T)
    others = [j for j in np.argsort(d, kind="stable") if j != i][:k]
    return others, d[others]


def lane_code(lane):
    return 0.0 if lane == NO_LANE else 1.0 - 2.0 * lane


def expert_reference(snap, target, track, cfg, p: ExpertObservationParams):
    rows = []
    lw, hw = track.lane_width, track.half_width
    for i in range(snap.n_cavs):
        tl = target[i]
        phase = 2 * np.pi * snap.s[i] / track.length
        ref = track.lane_lines[tl].at(snap.s_on_lane[i, tl] + p.reference_distances())
        off = snap.offset[i]
        row = [np.cos(phase), np.sin(phase), wrap(snap.heading[i] - snap.road_heading[i]) / np.pi]
        row += [snap.speed[i] / cfg.cav.v_max, snap.steering[i] / cfg.cav.steer_max]
        row += list(ego_frame(ref, snap.xy[i], snap.heading[i], p.reference_scale).ravel())
        row += [(off - track.lane_centre_offset[tl]) / lw, (hw - off) / lw, (hw + off) / lw, off / hw]
        per = 6 + 2 * p.neighbour_reference_points
        neighbours = np.zeros((p.neighbours, per))
        neighbours[:, 5] = 1.0
        for q, (j, d) in enumerate(zip(*nearest(snap, i, p.neighbours), strict=True)):
            if d > p.sensing_range:
                continue
            rel = ego_frame(snap.xy[j][None], snap.xy[i], snap.heading[i], p.sensing_range)[0]
            own = target[j] if j < snap.n_cavs else (0 if snap.lane[j] == NO_LANE else snap.lane[j])
            own_ref = track.lane_lines[own].at(
                snap.s_on_lane[j, own] + p.reference_distances(p.neighbour_reference_points)
            )
            neighbours[q] = [
                *rel,
                wrap(snap.heading[j] - snap.heading[i]) / np.pi,
                snap.speed[j] / cfg.cav.v_max,
                lane_code(snap.lane[j]),
                d / p.sensing_range,
                *ego_frame(own_ref, snap.xy[i], snap.heading[i], p.sensing_range).ravel(),
            ]
        rows.append(row + list(neighbours.ravel()))
    return np.array(rows, dtype=np.float32)


def gate_reference(snap, target, track, cfg, p: GateObservationParams):
    rows = []
    for i in range(snap.n_cavs):
        phase = 2 * np.pi * snap.s[i] / track.length
        row = [np.cos(phase), np.sin(phase), wrap(snap.heading[i] - snap.road_heading[i]) / np.pi]
        row += [snap.speed[i] / cfg.cav.v_max, lane_code(target[i])]
        neighbours = np.zeros((p.neighbours, 7))
        neighbours[:, 5] = 1.0
        for q, (j, d) in enumerate(zip(*nearest(snap, i, p.neighbours), strict=True)):
            if d > p.sensing_range:
                continue
            rel = ego_frame(snap.xy[j][None], snap.xy[i], snap.heading[i], p.sensing_range)[0]
            ahead = (snap.s[j] - snap.s[i]) % track.length < 0.5 * track.length
            neighbours[q] = [
                *rel,
                wrap(snap.heading[j] - snap.heading[i]) / np.pi,
                snap.speed[j] / cfg.cav.v_max,
                lane_code(snap.lane[j]),
                d / p.sensing_range,
                float(ahead),
            ]
        rows.append(row + list(neighbours.ravel()))
    return np.array(rows, dtype=np.float32)


@pytest.mark.parametrize("seed", SEEDS)
def test_expert_observation_kernel_matches_the_numpy_reference(track, seed):
    rng = np.random.default_rng(seed)
    snap = random_snapshot(track, CFG, rng)
    target = rng.integers(0, 2, CFG.n_cavs)
    params = ExpertObservationParams(sensing_range=1.0)  # some neighbours out of range
    got = ExpertObservationBuilder(track, CFG, params).build(snap, target)
    assert got.shape == (CFG.n_cavs, params.schema().size)
    np.testing.assert_allclose(got, expert_reference(snap, target, track, CFG, params), rtol=0, atol=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_gate_observation_kernel_matches_the_numpy_reference(track, seed):
    rng = np.random.default_rng(seed)
    snap = random_snapshot(track, CFG, rng, spread=4.0)
    target = rng.integers(0, 2, CFG.n_cavs)
    params = GateObservationParams(sensing_range=1.5)
    got = GateObservationBuilder(track, CFG, params).build(snap, target)
    np.testing.assert_allclose(got, gate_reference(snap, target, track, CFG, params), rtol=0, atol=1e-6)


def test_reward_weights_reach_the_kernel_by_name():
    assert ExpertRewardWeightValues._fields == tuple(f.name for f in dataclasses.fields(ExpertRewardWeights))


@pytest.mark.parametrize("seed", SEEDS)
def test_expert_reward_kernel_matches_the_numpy_reference(track, seed):
    rng = np.random.default_rng(seed)
    snap = random_snapshot(track, CFG, rng)
    n = CFG.n_cavs
    target = rng.integers(0, 2, n)
    prev_s = snap.s_on_lane[np.arange(n), target] - rng.uniform(-0.05, 0.1, n)
    prev_steering = rng.uniform(-0.5, 0.5, n)
    events = CollisionEvents(cav_cav=[(0, 1)], cav_slow=[(2, 5)], road_departures=[3])
    w = ExpertRewardWeights(too_close=1.5, velocity=0.3)
    got = ExpertRewards(track, CFG, w).terms(snap, events, target, prev_s, prev_steering)
    assert tuple(got) == REWARD_TERMS

    closeness = np.zeros(n)
    for i in range(n):
        rel = ego_frame(np.delete(snap.xy, i, axis=0), snap.xy[i], snap.heading[i], 1.0)
        closeness[i] = np.maximum(0, 1 - np.hypot(rel[:, 0] / w.close_longitudinal, rel[:, 1] / w.close_lateral)).sum()
    rows = np.arange(n)
    lane_len = track.lane_lengths[target]
    gained = (snap.s_on_lane[rows, target] - prev_s + 0.5 * lane_len) % lane_len - 0.5 * lane_len
    dev = np.abs(snap.offset[:n, None] - track.lane_centre_offset[None, :])
    along = snap.speed[:n] * np.cos(wrap(snap.heading[:n] - snap.road_heading[:n]))
    max_steer_step = CFG.cav.steer_rate_limit * CFG.dt
    expected = {
        "road_boundary_collision": -w.road_boundary_collision * np.array([0, 0, 0, 1]),
        "agent_collision": -w.agent_collision * np.array([1, 1, 1, 0]),
        "too_close": -w.too_close * closeness,
        "lane_centre_deviation": -w.lane_centre_deviation * dev.min(axis=1) / (0.5 * track.lane_width),
        "reference_deviation": -w.reference_deviation * dev[rows, target] / track.lane_width,
        "steering_rate": -w.steering_rate * np.abs(snap.steering - prev_steering) / max_steer_step,
        "forward_progress": w.forward_progress * gained / (CFG.cav.v_max * CFG.dt),
        "velocity": w.velocity * np.maximum(along, 0) / CFG.cav.v_max,
    }
    for name in REWARD_TERMS:
        np.testing.assert_allclose(got[name], expected[name], rtol=1e-12, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("seed", SEEDS)
def test_slower_leader_gap_kernel_matches_the_numpy_reference(track, seed):
    rng = np.random.default_rng(seed)
    snap = random_snapshot(track, CFG, rng, spread=3.0)
    lanes = rng.integers(0, 2, CFG.n_cavs)
    got = slower_leader_gap(snap, lanes, track)
    for i, own in enumerate(lanes):
        loop = track.lane_lengths[own]
        best = np.inf
        for j in range(snap.n_vehicles):
            if j != i and snap.lane[j] == own and snap.speed[j] < snap.speed[i]:
                ahead = (snap.s_on_lane[j, own] - snap.s_on_lane[i, own]) % loop - 0.5 * (
                    snap.length[i] + snap.length[j]
                )
                if ahead < 0.5 * loop:
                    best = min(best, ahead)
        assert got[i] == pytest.approx(best, abs=1e-12)
