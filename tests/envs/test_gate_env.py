"""The gate environment on the real simulation with the shipped experts: schema, decisions, rewards."""

from __future__ import annotations

import numpy as np
import pytest

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError, ConfigError
from comocavs_sumo.envs.gate_env import GateEnvConfig, MultiAgentGateEnv
from comocavs_sumo.envs.observations import GateObservationParams
from comocavs_sumo.envs.rewards import GATE_REWARD_TERMS, slower_leader_gap
from comocavs_sumo.envs.vec_env import CoSimVecEnv
from comocavs_sumo.learning.kinds import PolicyEnvFactory

pytestmark = pytest.mark.sumo  # every test here runs SUMO


def gate_env(cfg: GateEnvConfig, seed: int = 0) -> MultiAgentGateEnv:
    """The gate env as training builds it: the config's experts behind its shield."""
    env = PolicyEnvFactory("gate", cfg)(seed)
    assert isinstance(env, MultiAgentGateEnv)
    return env


def test_default_schema_is_the_papers_33():
    schema = GateObservationParams().schema()
    assert schema.size == 33 and schema.slices()["neighbours"] == slice(5, 33)
    assert GateObservationParams(neighbours=2).schema().size == 5 + 14


def test_config_rejects_a_bad_threshold():
    with pytest.raises(ConfigError, match="safety_threshold"):
        GateEnvConfig(safety_threshold=0.0)


@pytest.fixture
def env():
    e = gate_env(GateEnvConfig(), seed=1)
    yield e
    e.close()


def test_decisions_drive_through_the_experts_batched(env, monkeypatch):
    obs = env.reset()
    assert obs.shape == (6, 33) and np.all(np.isfinite(obs)) and env.action_space.n == 2
    calls = []
    for expert in env.driver.experts:
        original = expert.predict
        monkeypatch.setattr(
            expert,
            "predict",
            lambda o, original=original, lane=expert.lane: calls.append((lane, len(o))) or original(o),
        )
    start_lanes = env.target_lane.copy()
    keep = env.step(start_lanes)
    assert not np.any(keep.terms["lane_change"])  # keeping the lane costs nothing
    assert sorted(calls) == sorted(
        (lane, int(np.sum(start_lanes == lane))) for lane in (0, 1) if np.any(start_lanes == lane)
    )
    assert set(keep.terms) == set(GATE_REWARD_TERMS)
    assert np.allclose(keep.rewards, np.sum([keep.terms[k] for k in GATE_REWARD_TERMS], axis=0), atol=1e-6)
    before = env.target_lane.copy()
    flipped = env.step(1 - before)
    # The shield keeps a CAV's lane where the other lane has no room; only real changes are penalised.
    changed = env.target_lane != before
    assert np.all(flipped.terms["lane_change"][changed] == -env.cfg.rewards.lane_change)
    assert np.all(flipped.terms["lane_change"][~changed] == 0)
    assert np.all(env.target_lane[~changed] == before[~changed])


def test_without_the_shield_every_decision_is_carried_out():
    from comocavs_sumo.control.shield import ShieldParams

    env = gate_env(GateEnvConfig(shield=ShieldParams(enabled=False)), seed=1)
    try:
        env.reset()
        for _ in range(5):
            before = env.target_lane.copy()
            out = env.step(1 - before)
            going = ~(out.terminated | out.truncated)  # a re-spawned CAV starts again on the lane it is put on
            assert np.array_equal(env.target_lane[going], 1 - before[going])
            assert np.all(out.terms["lane_change"] == -env.cfg.rewards.lane_change)
    finally:
        env.close()


def _coin_flip_contacts(shield_on: bool) -> int:
    from comocavs_sumo.control.shield import ShieldParams

    env = gate_env(GateEnvConfig(shield=ShieldParams(enabled=shield_on)), seed=3)
    rng = np.random.default_rng(0)
    try:
        env.reset()
        hits = 0
        for _ in range(300):
            out = env.step(rng.integers(0, 2, env.n_agents))  # a gate that flips coins
            hits += len(out.events.cav_cav) + len(out.events.cav_slow)
        return hits
    finally:
        env.close()


def test_with_the_shield_no_cav_runs_into_traffic_whatever_the_gate_says():
    assert _coin_flip_contacts(shield_on=False) > 5  # the same gate without the shield does
    assert _coin_flip_contacts(shield_on=True) == 0


def test_cavs_follow_the_chosen_lane(env):
    env.reset()
    for _ in range(60):  # everyone to the right lane
        out = env.step(np.ones(6, dtype=int))
    lanes = out.snapshot.lane[:6]
    assert np.mean(lanes == 1) >= 5 / 6


def test_risky_lane_needs_a_slower_vehicle_ahead_within_the_threshold(env):
    env.reset()
    snap = env.snapshot
    gap = slower_leader_gap(snap, snap.lane[:6].clip(0, 1), env.track)
    assert gap.shape == (6,) and np.all((gap > 0) | np.isinf(gap))
    out = env.step(env.target_lane.copy())
    risky = out.terms["risky_lane"] < 0
    assert np.all(out.terms["safe_lane"][risky] == 0) and np.all(out.terms["safe_lane"][~risky] > 0)


def test_bad_actions_and_missing_experts_are_clear_errors(env, tmp_path):
    env.reset()
    with pytest.raises(ComocavsError, match="gate actions must be"):
        env.step(np.full(6, 2))
    env.close()
    with pytest.raises(ComocavsError, match="checkpoint not found"):
        gate_env(GateEnvConfig(experts_dir=str(tmp_path)))


def test_gate_vec_env_in_a_worker_process():
    venv = CoSimVecEnv(
        PolicyEnvFactory("gate", GateEnvConfig(scenario=ScenarioConfig(n_cavs=3, n_slow=2))), n_workers=1, seed=0
    )
    try:
        obs = venv.reset()
        assert obs.shape == (3, 33)
        for _ in range(20):
            obs, _, _, infos = venv.step(np.random.default_rng(0).integers(0, 2, 3))
        assert obs.shape == (3, 33) and set(infos[0]["reward_terms"]) == set(GATE_REWARD_TERMS)
    finally:
        venv.close()
