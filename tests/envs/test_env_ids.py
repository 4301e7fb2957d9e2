"""Every registered ``comocavs/*`` id passes gymnasium's and SB3's env checkers (as highway-env checks all its ids),
and RL Baselines3 Zoo trains on one with the project's hyper-parameter file."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check
from stable_baselines3.common.env_checker import check_env as sb3_check

import comocavs_sumo
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.paths import SOURCE_ROOT

pytestmark = pytest.mark.sumo

SMALL = {"scenario": {"n_cavs": 3, "n_slow": 1}}
IDS = sorted(env_id for env_id in gym.registry if env_id.startswith("comocavs/"))


def test_import_registers_every_kind():
    assert IDS == sorted(comocavs_sumo.ENV_IDS) and set(comocavs_sumo.ENV_IDS.values()) == {
        "expert",
        "gate",
        "monolithic",
    }


@pytest.mark.parametrize("env_id", IDS)
def test_every_id_passes_gymnasium_and_sb3_checks(env_id):
    env = gym.make(env_id, render_mode="rgb_array", **SMALL)
    try:
        gym_check(env.unwrapped)
        sb3_check(env.unwrapped, warn=True)
        obs, _ = env.reset(seed=5)
        again, _ = env.reset(seed=5)
        assert np.array_equal(obs, again)  # seeded resets repeat
        assert env.render().shape[2] == 3
    finally:
        env.close()


def test_the_gate_view_with_cdgmp_driving_the_others():
    env = gym.make("comocavs/Gate-v0", others="cdgmp", **SMALL)
    try:
        env.reset(seed=1)
        for _ in range(30):
            obs, reward, terminated, truncated, info = env.step(0)
            assert env.observation_space.contains(obs) and np.isfinite(reward)
            assert reward == pytest.approx(sum(info["reward_terms"].values()), abs=1e-4)
            if terminated or truncated:
                env.reset()
    finally:
        env.close()


def test_two_views_in_one_process_give_the_same_steps():
    first, second = gym.make("comocavs/Expert-v0", **SMALL), gym.make("comocavs/Expert-v0", **SMALL)
    try:
        assert (first.unwrapped._host.in_process, second.unwrapped._host.in_process) == (True, False)
        assert np.array_equal(first.reset(seed=3)[0], second.reset(seed=3)[0])
        for action in np.random.default_rng(0).uniform(-1, 1, (20, 2)).astype(np.float32):
            a, b = first.step(action), second.step(action)
            assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
            if a[2] or a[3]:
                break
    finally:
        first.close()
        second.close()


def test_bad_keyword_arguments_are_one_clear_error():
    with pytest.raises(ConfigError, match="others = 'sumo' is not a driver; allowed: rule, cdgmp"):
        gym.make("comocavs/Gate-v0", others="sumo")
    with pytest.raises(ConfigError, match=r"unknown config key env\.lanes"):
        gym.make("comocavs/Expert-v0", lanes=1)


@pytest.mark.long
def test_rl_zoo3_trains_an_expert_view(tmp_path):
    cmd = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "comocavs/Expert-v0",
        "--gym-packages", "comocavs_sumo", "--conf-file", str(SOURCE_ROOT / "training/configs/zoo/ppo.yml"),
        "-n", "300", "--seed", "0", "--log-folder", str(tmp_path), "--eval-freq", "-1",
    ]  # fmt: skip
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    saved = list(tmp_path.glob("ppo/comocavs-Expert-v0_1/comocavs-Expert-v0.zip"))
    assert saved, done.stdout[-2000:]
    from stable_baselines3 import PPO

    model = PPO.load(saved[0], device="cpu")
    assert model.observation_space.shape == (57,) and model.num_timesteps >= 300
