"""The expert environment on the real simulation: spaces, schema, rewards, the SB3 VecEnv, gymnasium checks."""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.envs.actions import action_to_commands, commands_to_action
from comocavs_sumo.envs.expert_env import ExpertEnvConfig, MultiAgentExpertEnv, load_expert_env_config
from comocavs_sumo.envs.multi_agent import TrafficRanges
from comocavs_sumo.envs.observations import ExpertObservationParams
from comocavs_sumo.envs.rewards import REWARD_TERMS, ExpertRewardWeights
from comocavs_sumo.envs.vec_env import CoSimVecEnv
from comocavs_sumo.learning.kinds import PolicyEnvFactory

pytestmark = pytest.mark.sumo  # every test here runs SUMO


def test_default_schema_is_the_papers_57():
    schema = ExpertObservationParams().schema()
    assert schema.size == 57
    slices = schema.slices()
    assert slices["ego_reference_path"] == slice(5, 17) and slices["neighbours"] == slice(21, 57)
    assert ExpertObservationParams(neighbours=2, reference_points=4).schema().size == 21 - 4 + 24


def test_reward_weights_cover_the_papers_table():
    names = {f for f in ExpertRewardWeights.__dataclass_fields__}
    assert set(REWARD_TERMS) <= names and len(REWARD_TERMS) == 8


def test_actions_map_to_the_command_ranges():
    cav = ScenarioConfig().cav
    speed, steer = action_to_commands(np.array([[-1, -1], [1, 1], [0, 0], [5, -5]]), cav)
    assert np.allclose(speed, [cav.v_min, cav.v_max, 0.5 * (cav.v_min + cav.v_max), cav.v_max])
    assert np.allclose(steer, [-cav.steer_max, cav.steer_max, 0.0, -cav.steer_max])
    assert np.allclose(commands_to_action(speed[:3], steer[:3], cav), [[-1, -1], [1, 1], [0, 0]])


def test_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="lane = 2"):
        ExpertEnvConfig(lane=2)
    with pytest.raises(ConfigError, match="max_steps"):
        ExpertEnvConfig(max_steps=0)


@pytest.fixture
def env():
    e = MultiAgentExpertEnv(ExpertEnvConfig(lane=1), seed=3)
    yield e
    e.close()


def test_observations_rewards_and_respawns(env):
    obs = env.reset()
    assert obs.shape == (8, 57) and obs.dtype == np.float32 and np.all(np.isfinite(obs))
    assert np.abs(obs).max() < 3.0  # normalised
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(100):
        out = env.step(rng.uniform(-1, 1, (8, 2)))
        assert out.observations.shape == (8, 57) and out.rewards.shape == (8,)
        assert np.allclose(out.rewards, np.sum([out.terms[k] for k in REWARD_TERMS], axis=0), atol=1e-5)
        assert not np.any(out.terminated & out.truncated)
        # a collision or departure ends exactly that agent's episode, with the fixed penalty
        assert np.array_equal(
            out.terminated, (out.terms["road_boundary_collision"] < 0) | (out.terms["agent_collision"] < 0)
        )
        ended += int(out.terminated.sum())
    assert ended > 0  # random steering leaves the road
    assert len(env.sim.sumo.vehicle_ids()) == 8 + 2  # re-spawned, never lost or duplicated


def test_progress_pays_only_along_the_lane(env):
    env.reset()
    parked = env.step(np.tile([-1.0, 0.0], (8, 1)))  # v = 0
    for _ in range(3):
        parked = env.step(np.tile([-1.0, 0.0], (8, 1)))
    assert np.allclose(parked.terms["forward_progress"], 0.0, atol=1e-6)
    assert np.allclose(parked.terms["velocity"], 0.0, atol=1e-6)
    # Circling on the spot at full lock: much less progress than driving along.
    circling = [env.step(np.tile([0.0, 1.0], (8, 1))).terms["forward_progress"].mean() for _ in range(30)]
    assert np.mean(circling) < 0.5 * env.cfg.rewards.forward_progress


def test_truncation_after_max_steps():
    e = MultiAgentExpertEnv(ExpertEnvConfig(lane=0, max_steps=5, scenario=ScenarioConfig(n_cavs=2, n_slow=0)), seed=1)
    try:
        e.reset()
        length = np.zeros(2, dtype=int)
        truncations = 0
        for _ in range(20):
            out = e.step(np.tile([-0.6, 0.0], (2, 1)))  # slow and straight: some agents last the full 5 steps
            length += 1
            assert np.all(length <= 5)
            assert np.all(out.truncated == ((length == 5) & ~out.terminated))
            truncations += int(out.truncated.sum())
            length[out.terminated | out.truncated] = 0
        assert truncations > 0
    finally:
        e.close()


def test_vec_env_one_simulation_per_worker_process():
    cfg = ExpertEnvConfig(scenario=ScenarioConfig(n_cavs=3, n_slow=1))
    venv = CoSimVecEnv(PolicyEnvFactory("expert", cfg), n_workers=2, seed=0)
    try:
        assert venv.num_envs == 6
        obs = venv.reset()
        assert obs.shape == (6, 57)
        assert not np.array_equal(obs[:3], obs[3:])  # two different simulations
        seen_done = False
        for _ in range(60):
            obs, rewards, dones, infos = venv.step(np.random.default_rng(1).uniform(-1, 1, (6, 2)))
            assert all(
                abs(sum(info["reward_terms"].values()) - r) < 1e-4 for info, r in zip(infos, rewards, strict=True)
            )
            for i in np.flatnonzero(dones):
                seen_done = True
                assert infos[i]["terminal_observation"].shape == (57,) and "episode" in infos[i]
        assert seen_done
        stats = venv.pop_statistics()
        assert "reward_terms/forward_progress" in stats and stats["rates/departures_per_1k_steps"] >= 0
    finally:
        venv.close()


def test_vec_env_restarts_a_killed_worker():
    import os
    import signal

    cfg = ExpertEnvConfig(scenario=ScenarioConfig(n_cavs=2, n_slow=0))
    venv = CoSimVecEnv(PolicyEnvFactory("expert", cfg), n_workers=2, seed=0)
    try:
        venv.reset()
        actions = np.zeros((4, 2))
        venv.step(actions)
        os.kill(venv._processes[1].pid, signal.SIGKILL)
        venv._processes[1].join(timeout=10)
        obs, _, dones, infos = venv.step(actions)  # the dead worker is replaced, its agents' episodes end
        assert venv.restarts == 1
        assert obs.shape == (4, 57) and np.all(dones[2:]) and all("terminal_observation" in infos[i] for i in (2, 3))
        for _ in range(5):
            obs, _, dones, infos = venv.step(actions)  # and training goes on
        assert venv.restarts == 1 and venv._processes[1].is_alive()
        assert venv.pop_statistics()["workers/restarts"] == 1.0
    finally:
        venv.close()


def test_traffic_ranges_draw_new_traffic_with_every_scenario_redraw():
    traffic = TrafficRanges(n_slow=(0, 4), slow_speed=(0.1, 0.6))
    cfg = ExpertEnvConfig(max_steps=5, resample_every=5, scenario=ScenarioConfig(n_cavs=2, n_slow=1), traffic=traffic)
    drawn = []
    for _ in range(2):  # the same seed draws the same traffic
        env = MultiAgentExpertEnv(cfg, seed=3)
        try:
            env.reset()
            seen = []
            for _ in range(8):  # 8 re-draws
                for _ in range(cfg.resample_every):
                    step = env.step(np.zeros((2, 2), dtype=np.float32))
                sc, snap = env.sim.cfg, env.snapshot  # the new scenario's first snapshot
                assert snap.n_vehicles == 2 + sc.n_slow and step.observations.shape[0] == 2
                slow = snap.speed[2:]
                assert np.all((slow >= sc.slow.speed_min - 1e-6) & (slow <= sc.slow.speed_max + 1e-6))
                seen.append((sc.n_slow, sc.slow.speed_min, sc.slow.speed_max))
        finally:
            env.close()
        drawn.append(seen)
    assert drawn[0] == drawn[1]
    assert len({n for n, _, _ in drawn[0]}) >= 3 and all(0 <= n <= 4 for n, _, _ in drawn[0])
    assert all(0.1 <= lo <= hi <= 0.6 for _, lo, hi in drawn[0])


@pytest.mark.parametrize(
    "traffic, message",
    [
        ({"n_slow": [3, 1]}, "traffic.n_slow = [3, 1] is out of range"),
        ({"slow_speed": [0.2, 1.2]}, "traffic.slow_speed = [0.2, 1.2] is out of range"),
        ({"n_slow": [0]}, "env.traffic.n_slow = [0] is not a list of 2 values"),
        ({"n_slow": [0, 60]}, "do not fit on the ring"),
    ],
)
def test_bad_traffic_ranges_are_one_line_config_errors(tmp_path, traffic, message):
    path = tmp_path / "e.yaml"
    path.write_text(yaml.safe_dump({"env": {"scenario": {"n_cavs": 2, "n_slow": 1}, "traffic": traffic}}))
    with pytest.raises(ConfigError, match=re.escape(message)):
        MultiAgentExpertEnv(load_expert_env_config(path)).close()


def test_other_lane_cavs_drive_beside_the_agents_and_are_no_agents():
    cfg = ExpertEnvConfig(lane=0, other_lane_cavs=3, scenario=ScenarioConfig(n_cavs=3, n_slow=1))
    env = MultiAgentExpertEnv(cfg, seed=2)
    try:
        obs = env.reset()
        assert env.n_agents == 3 and env.sim.cfg.n_cavs == 6 and obs.shape == (3, 57)
        assert list(env.heading_lanes()) == [0, 0, 0, 1, 1, 1]
        lanes = []
        for _ in range(300):
            out = env.step(np.tile([1.0, 0.0], (3, 1)))  # full speed, straight on: the agents leave the road
            assert out.observations.shape == (3, 57) and out.terminated.shape == (3,)
            assert all(values.shape == (3,) for values in out.terms.values())
            lanes.append(out.snapshot.lane[3:6].copy())
        assert len(env.sim.sumo.vehicle_ids()) == 6 + 1  # background CAVs re-spawned too, never lost
        # The rule driver keeps the background CAVs on the other lane (they start on either lane).
        assert np.mean(np.array(lanes)[50:] == 1) > 0.95
    finally:
        env.close()


def test_other_lane_cavs_must_not_be_negative():
    with pytest.raises(ConfigError, match=re.escape("other_lane_cavs = -1 is out of range")):
        ExpertEnvConfig(other_lane_cavs=-1)
