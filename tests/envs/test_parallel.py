"""The PettingZoo env of every kind: PettingZoo's own test suite, unmodified, and what the adapter promises."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils.conversions import parallel_to_aec

import comocavs_sumo
from comocavs_sumo.base.errors import ComocavsError, ConfigError, SimulationError
from comocavs_sumo.envs.expert_env import MultiAgentExpertEnv
from comocavs_sumo.envs.gate_env import MultiAgentGateEnv
from comocavs_sumo.envs.monolithic_env import MultiAgentMonolithicEnv
from comocavs_sumo.envs.parallel import INFO_KEYS, STATE_FIELDS
from comocavs_sumo.envs.rewards import REWARD_TERMS
from comocavs_sumo.envs.vec_env import CoSimVecEnv
from comocavs_sumo.learning.kinds import PolicyEnvFactory, env_config

pytestmark = pytest.mark.sumo

KINDS = ("expert", "gate", "monolithic")
ENV_CLASSES = {"expert": MultiAgentExpertEnv, "gate": MultiAgentGateEnv, "monolithic": MultiAgentMonolithicEnv}
SMALL = {"max_steps": 40, "scenario": {"n_cavs": 3, "n_slow": 1}}
"""A short episode on a small scenario (PettingZoo's tests step until every agent is done)."""


def small_env(kind: str, **kwargs):
    return comocavs_sumo.parallel_env(kind, **SMALL, **kwargs)


@pytest.mark.parametrize("kind", KINDS)
def test_pettingzoo_parallel_api_test(kind):
    env = small_env(kind)
    try:
        parallel_api_test(env, num_cycles=100)
    finally:
        env.close()


@pytest.mark.parametrize("kind", KINDS)
def test_pettingzoo_parallel_seed_test_with_two_envs_in_one_process(kind):
    made = []

    def make():
        made.append(small_env(kind))
        return made[-1]

    try:
        parallel_seed_test(make, num_cycles=50)
        assert [e.in_process for e in made] == [True, False]  # the second simulation runs in a worker process
    finally:
        for e in made:
            e.close()


@pytest.mark.parametrize("kind", KINDS)
def test_pettingzoo_api_test_of_the_aec_conversion(kind):
    env = parallel_to_aec(small_env(kind))
    try:
        api_test(env, num_cycles=50)
    finally:
        env.close()


@pytest.mark.parametrize("kind", ("expert", "gate"))
def test_same_seed_and_actions_give_what_the_sb3_vec_env_gives(kind):
    """One implementation of the multi-agent step: the PettingZoo env and the VecEnv (its simulation in a worker)
    see the same observations and rewards, through collisions and re-spawns."""
    cfg = env_config(kind, **SMALL)
    venv = CoSimVecEnv(PolicyEnvFactory(kind, cfg), n_workers=1, seed=11)
    env = comocavs_sumo.parallel_env(kind, cfg, seed=11)
    rng = np.random.default_rng(3)
    try:
        vec_obs = venv.reset()
        obs, _ = env.reset(seed=11)
        assert np.array_equal(np.stack(list(obs.values())), vec_obs)
        respawns = 0
        for _ in range(39):  # the episode's last step truncates everyone: compared below
            if kind == "gate":
                actions = rng.integers(0, 2, 3)
            else:
                actions = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
            vec_obs, vec_rewards, dones, infos = venv.step(actions)
            obs, rewards, terminations, truncations, pz_infos = env.step(dict(zip(env.agents, actions, strict=True)))
            assert np.array_equal(np.stack(list(obs.values())), vec_obs)
            assert np.array_equal(np.array(list(rewards.values()), dtype=np.float32), vec_rewards)
            respawned = np.array([pz_infos[a]["respawned"] for a in env.possible_agents])
            assert np.array_equal(respawned, dones)
            assert not any(terminations.values()) and not any(truncations.values())
            for i in np.flatnonzero(dones):
                assert np.array_equal(pz_infos[f"cav_{i}"]["terminal_observation"], infos[i]["terminal_observation"])
            respawns += int(respawned.sum())
        if kind == "expert":
            assert respawns > 0  # random actions crash: the re-spawn path was compared too
        _, _, terminations, truncations, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert all(truncations.values()) and not any(terminations.values()) and env.agents == []
        with pytest.raises(ComocavsError, match="episode is over"):
            env.step({})
    finally:
        env.close()
        venv.close()


def test_a_collided_cav_is_kept_alive_with_its_penalty():
    env = small_env("expert", seed=2)
    try:
        env.reset()
        for _ in range(39):
            _, rewards, _, _, infos = env.step({a: np.array([1.0, 1.0], np.float32) for a in env.agents})
            hit = [a for a in env.agents if infos[a]["respawned"]]
            if hit:
                break
        assert hit, "full speed and full steering must leave the road within 39 steps"
        terms = {k.removeprefix("reward_terms/"): v for k, v in infos[hit[0]].items() if k.startswith("reward_terms/")}
        assert set(terms) == set(REWARD_TERMS)
        assert min(terms["agent_collision"], terms["road_boundary_collision"]) < 0
        assert rewards[hit[0]] == pytest.approx(sum(terms.values()), abs=1e-4)
        assert env.agents == env.possible_agents  # nobody left the episode
    finally:
        env.close()


def test_state_render_and_spaces():
    env = small_env("gate", render_mode="rgb_array", traffic={"n_slow": [0, 2]})
    try:
        env.reset(seed=0)
        state = env.state()
        assert state.shape == ((3 + 2) * len(STATE_FIELDS),) and env.state_space.contains(state)
        picture = env.render()
        assert picture.ndim == 3 and picture.shape[2] == 3 and picture.dtype == np.uint8
        assert picture.std() > 0  # something was drawn
        assert env.possible_agents == ["cav_0", "cav_1", "cav_2"]
        assert env.action_space("cav_0") is not env.action_space("cav_1")  # seeded one by one
        with pytest.raises(ComocavsError, match=r"unknown agent 'cav9'; allowed: cav_0 \.\. cav_2"):
            env.observation_space("cav9")
        with pytest.raises(ComocavsError, match="missing cav_2"):
            env.step({"cav_0": 0, "cav_1": 1})
    finally:
        env.close()


def test_bad_input_is_one_clear_error():
    with pytest.raises(ComocavsError, match="unknown policy kind 'lane'; allowed: expert, gate, monolithic"):
        comocavs_sumo.parallel_env("lane")
    with pytest.raises(ConfigError, match=r"unknown config key env\.scenario\.n_cav;"):
        comocavs_sumo.parallel_env("expert", scenario={"n_cav": 3})
    with pytest.raises(ComocavsError, match="render_mode = 'human' is not supported; allowed: rgb_array"):
        comocavs_sumo.parallel_env("expert", render_mode="human")


def test_a_forced_second_simulation_in_this_process_gets_libsumo_guard_error():
    first = small_env("expert")
    second = small_env("expert", in_process=True)
    try:
        first.reset(seed=0)
        with pytest.raises(SimulationError, match="supports one per process"):
            second.reset(seed=0)
    finally:
        second.close()
        first.close()


@pytest.mark.parametrize("kind", KINDS)
def test_reset_infos_have_the_keys_of_the_step_infos(kind):
    """Libraries that build their info specs from reset (TorchRL) see the re-spawn flag and every reward term."""
    env = small_env(kind)
    try:
        _, reset_infos = env.reset(seed=0)
        _, _, _, _, step_infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        terms = [k.removeprefix("reward_terms/") for k in step_infos["cav_0"] if k.startswith("reward_terms/")]
        assert tuple(terms) == ENV_CLASSES[kind].reward_term_names
        keys = [*INFO_KEYS, *(f"reward_terms/{t}" for t in terms)]
        for agent in env.possible_agents:
            assert list(reset_infos[agent]) == list(step_infos[agent]) == keys
            assert reset_infos[agent]["respawned"] is False
            assert all(reset_infos[agent][f"reward_terms/{t}"] == 0.0 for t in terms)
    finally:
        env.close()


@pytest.mark.long
def test_a_copy_is_a_fresh_env_with_a_scenario_stream_of_its_own():
    """SuperSuit copies an env by pickling it: each copy runs where the libsumo slot is free (else in a worker), draws
    scenarios of its own when unseeded, the same scenario for the same seed, and copies are reproducible."""
    env = small_env("expert", seed=4)
    copies = []
    try:
        first, _ = env.reset()
        copies = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
        assert [c.in_process for c in copies] == [False, False]  # the original holds this process's slot
        unseeded = [np.stack(list(c.reset()[0].values())) for c in copies]
        assert not np.array_equal(unseeded[0], np.stack(list(first.values())))
        assert not np.array_equal(unseeded[0], unseeded[1])
        seeded = [np.stack(list(e.reset(seed=9)[0].values())) for e in (env, *copies)]
        assert all(np.array_equal(seeded[0], s) for s in seeded[1:])
        env.close()
        again = small_env("expert", seed=4)  # a new original with the same seed: its first copy is the same copy
        try:
            twin = pickle.loads(pickle.dumps(again))
            assert twin.in_process is False  # `again` took the slot the closed env freed
            assert np.array_equal(np.stack(list(twin.reset()[0].values())), unseeded[0])
            twin.close()
        finally:
            again.close()
        freed = copy.deepcopy(env)  # a copy of a closed env, with the slot free: it runs here
        copies.append(freed)
        assert freed.in_process is True and freed.reset(seed=9)[0].keys() == set(env.possible_agents)
    finally:
        for c in (env, *copies):
            c.close()
