"""The PettingZoo env handed to the training libraries people use: SuperSuit + SB3, TorchRL, Tianshou (all real)."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
import supersuit as ss
import torch
from pettingzoo.utils.conversions import parallel_to_aec
from processes import descendants
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

import comocavs_sumo
from comocavs_sumo.envs.rewards import REWARD_TERMS

pytestmark = pytest.mark.sumo

SMALL = {"max_steps": 40, "scenario": {"n_cavs": 3, "n_slow": 1}}
"""Three agents, episodes of 40 steps."""


def _left_behind(before: dict[int, tuple[int, str]]) -> list[str]:
    """Processes started since ``before`` that are still running, but multiprocessing's own servers of this process
    (a forkserver or resource tracker started on first use stays for the process's life)."""
    deadline = time.monotonic() + 15.0
    while True:
        new = {
            pid: cmd
            for pid, (parent, cmd) in descendants().items()
            if pid not in before and not (parent == os.getpid() and ("forkserver" in cmd or "resource_tracker" in cmd))
        }
        if not new or time.monotonic() > deadline:
            return sorted(new.values())
        time.sleep(0.2)


def _train_on_two_copies(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PettingZoo's SB3 tutorial on an env reset before wrapping: 2 copies in this process (``num_cpus=0``), seeded
    by the documented workaround; (first observations, trained actions on fixed observations, untrained actions)."""
    env = comocavs_sumo.parallel_env("expert", **SMALL, seed=0)
    env.reset(seed=0)  # holds this process's libsumo slot: the copies run in workers
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 2, num_cpus=0, base_class="stable_baselines3")
    try:
        set_random_seed(seed)
        first, _ = vec.venv.reset(seed=seed)  # SuperSuit's SB3 wrapper has no seed(): seed the vector env inside
        model = PPO("MlpPolicy", vec, n_steps=128, batch_size=128, n_epochs=2, device="cpu")  # no seed= (same bug)
        fixed = np.random.default_rng(0).uniform(-1, 1, (5, 57)).astype(np.float32)
        untrained, _ = model.predict(fixed, deterministic=True)
        model.learn(3072)
        trained, _ = model.predict(fixed, deterministic=True)
        obs = vec.reset()
        for _ in range(SMALL["max_steps"]):
            obs, rewards, dones, _ = vec.step(model.predict(obs, deterministic=True)[0])
            assert obs.shape == (6, 57) and np.isfinite(rewards).all()
        assert dones.all()  # the 40th step truncated every agent of both copies
        return first, trained, untrained
    finally:
        vec.close()
        env.close()


@pytest.mark.long
def test_supersuit_sb3_two_copies_in_one_process_train_reproducibly():
    before = descendants()
    first, trained, untrained = _train_on_two_copies(seed=5)
    assert first.shape == (6, 57)
    assert not np.array_equal(first[:3], first[3:])  # SuperSuit seeds the copies 5 and 6: distinct scenarios
    single = comocavs_sumo.parallel_env("expert", **SMALL)
    try:
        for copy_index in (0, 1):
            obs, _ = single.reset(seed=5 + copy_index)
            assert np.array_equal(np.stack(list(obs.values())), first[3 * copy_index : 3 * copy_index + 3])
    finally:
        single.close()
    assert trained.shape == (5, 2) and np.abs(trained).max() <= 1.0
    assert not np.array_equal(trained, untrained)  # it learned something
    again = _train_on_two_copies(seed=5)
    assert np.array_equal(again[1], trained)  # the same seed, the same policy
    assert _left_behind(before) == []


@pytest.mark.long
def test_supersuit_sb3_four_copies_on_two_cpus():
    """Two copies per SuperSuit worker process (each forked from this one): the copies still run (each where a libsumo
    slot is free) and draw distinct scenarios when the wrapper does not seed them."""
    before = descendants()
    env = comocavs_sumo.parallel_env("expert", **SMALL, seed=0)
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 4, num_cpus=2, base_class="stable_baselines3")
    try:
        obs = vec.reset()
        assert obs.shape == (12, 57)
        copies = [obs[3 * i : 3 * i + 3] for i in range(4)]
        assert all(not np.array_equal(copies[i], copies[j]) for i in range(4) for j in range(i))
        model = PPO("MlpPolicy", vec, n_steps=64, batch_size=128, n_epochs=1, device="cpu")
        model.learn(1536)
        assert model.num_timesteps == 1536
        actions, _ = model.predict(obs, deterministic=True)
        assert actions.shape == (12, 2)
    finally:
        vec.close()
        env.close()
    assert _left_behind(before) == []


def test_torchrl_puts_every_cav_in_one_group_and_reads_the_infos():
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    env = PettingZooWrapper(comocavs_sumo.parallel_env("expert", **SMALL, seed=1), use_mask=False)
    try:
        assert env.group_map == {"cav": ["cav_0", "cav_1", "cav_2"]}  # no group map given
        check_env_specs(env)
        torch.manual_seed(0)
        td = env.rollout(45, break_when_any_done=False)  # across the truncation at step 40 and the reset after it
        step = td["next", "cav"]
        assert step["observation"].shape == (45, 3, 57)
        truncated = step["truncated"].squeeze(-1)
        assert truncated.any(-1).nonzero().flatten().tolist() == [39] and truncated[39].all()
        info = step["info"]
        assert set(info.keys()) == {"respawned", "terminal_observation", *(f"reward_terms/{t}" for t in REWARD_TERMS)}
        terms = torch.stack([info[f"reward_terms/{t}"] for t in REWARD_TERMS], -1).sum(-1)
        assert torch.allclose(terms, step["reward"].squeeze(-1), atol=1e-4)  # the terms are this step's, per agent
        assert info["respawned"].shape == (45, 3)
    finally:
        env.close()


@pytest.mark.long
def test_tianshou_collects_an_episode():
    from tianshou.algorithm.multiagent.marl import MultiAgentPolicy
    from tianshou.algorithm.random import MARLRandomDiscreteMaskedOffPolicyAlgorithm
    from tianshou.data import Collector
    from tianshou.env import DummyVectorEnv, PettingZooEnv

    def make() -> PettingZooEnv:
        return PettingZooEnv(parallel_to_aec(comocavs_sumo.parallel_env("gate", **SMALL, seed=2)))

    envs = DummyVectorEnv([make])
    try:
        agents = envs.get_env_attr("agents")[0]
        action_space = envs.get_env_attr("action_space")[0]
        assert agents == ["cav_0", "cav_1", "cav_2"] and action_space.n == 2
        random = MARLRandomDiscreteMaskedOffPolicyAlgorithm.Policy(action_space)
        collector = Collector(MultiAgentPolicy(dict.fromkeys(agents, random)), envs)
        collector.reset()
        stats = collector.collect(n_episode=1, reset_before_collect=True)
        assert stats.n_collected_episodes == 1 and stats.n_collected_steps == SMALL["max_steps"] * 3  # 3 agents a step
        returns = np.asarray(stats.returns)
        assert returns.shape == (1, 3) and np.isfinite(returns).all()  # one return per agent
    finally:
        envs.close()
