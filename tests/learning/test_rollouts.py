"""Rollouts sampled in the simulation workers: what PPO learns from matches the policy and the env, the same seed gives
the same rollout in a worker or in this process, and a dead worker is replaced."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.envs.expert_env import ExpertEnvConfig
from comocavs_sumo.envs.gate_env import GateEnvConfig
from comocavs_sumo.envs.vec_env import CoSimVecEnv
from comocavs_sumo.learning.kinds import PolicyEnvFactory
from comocavs_sumo.learning.rollouts import CoSimPPO, RolloutRequest, pickled_policy, rollout_seed, sample_rollout

pytestmark = pytest.mark.sumo

N_STEPS = 24
GAMMA = 0.99


def _expert_venv(n_workers: int) -> CoSimVecEnv:
    cfg = ExpertEnvConfig(scenario=ScenarioConfig(n_cavs=3, n_slow=1), max_steps=10, resample_every=40)
    return CoSimVecEnv(PolicyEnvFactory("expert", cfg), n_workers=n_workers, seed=3)


def _model(venv: CoSimVecEnv) -> CoSimPPO:
    return CoSimPPO("MlpPolicy", venv, n_steps=N_STEPS, batch_size=24, n_epochs=1, gamma=GAMMA, seed=0, device="cpu")


class _Record(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.steps = 0

    def _on_step(self) -> bool:
        self.steps += 1
        return True


def _collect(model: CoSimPPO) -> None:
    model._setup_learn(N_STEPS * model.env.num_envs, callback=None)
    callback = _Record()
    callback.init_callback(model)
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, N_STEPS)
    assert callback.steps == N_STEPS
    assert model.num_timesteps == N_STEPS * model.env.num_envs


def test_the_buffer_holds_what_the_policy_and_the_env_say():
    venv = _expert_venv(1)
    try:
        model = _model(venv)
        _collect(model)
        buffer = model.rollout_buffer
        assert buffer.full and buffer.observations.shape == (N_STEPS, 3, venv.observation_space.shape[0])
        obs = torch.as_tensor(buffer.observations.reshape(N_STEPS * 3, -1))
        actions = torch.as_tensor(buffer.actions.reshape(N_STEPS * 3, -1))
        model.policy.set_training_mode(False)
        with torch.no_grad():
            values, log_probs, _ = model.policy.evaluate_actions(obs, actions)
        # The values and log-probabilities the update compares against are the policy's own.
        assert np.allclose(buffer.values.ravel(), values.numpy().ravel(), atol=1e-5)
        assert np.allclose(buffer.log_probs.ravel(), log_probs.numpy().ravel(), atol=1e-4)
        # Actions are stored as drawn, beyond the box where the Gaussian put them.
        assert (np.abs(buffer.actions) > 1).any()
        # Episodes last at most 10 steps (fewer after a collision or a departure), from the first step on.
        assert buffer.episode_starts[0].all()
        for agent in range(3):
            starts = np.flatnonzero(buffer.episode_starts[:, agent])
            assert (np.diff(np.append(starts, N_STEPS)) <= 10).all()
        ended = model.ep_info_buffer
        assert len(ended) >= 6 and all(info["l"] <= 10 for info in ended)
        stats = venv.pop_statistics()
        assert stats["reward_terms/forward_progress"] != 0.0
    finally:
        venv.close()


def test_the_rollout_is_sampled_in_the_worker_from_the_runs_stream():
    """PPO's buffer is what :func:`sample_rollout` draws with the iteration's seed, not SB3's own rollout."""
    venv, twin = _expert_venv(1), _expert_venv(0)
    try:
        model = _model(venv)
        policy = pickled_policy(model.policy)
        _collect(model)
        twin.seed(0)  # as SB3 seeds the model's env with the model's seed
        twin.reset()
        expected = sample_rollout(twin._remotes[0].env, RolloutRequest(policy, N_STEPS, GAMMA, rollout_seed(0, 0, 0)))
        assert np.array_equal(model.rollout_buffer.actions, expected.actions)
        assert np.array_equal(model.rollout_buffer.observations, expected.observations)
    finally:
        venv.close()
        twin.close()


def test_truncated_episodes_learn_the_value_of_their_last_observation():
    venv = _expert_venv(0)
    try:
        model = _model(venv)
        model._setup_learn(1, callback=None)
        env = venv._remotes[0].env
        request = RolloutRequest(pickled_policy(model.policy), N_STEPS, GAMMA, seed=5)
        rollout = sample_rollout(env, request)
        # Only ended episodes get a bootstrap, and truncations (every 10 steps) do.
        assert (rollout.bootstrap[~rollout.dones] == 0).all()
        assert (rollout.bootstrap[rollout.dones] != 0).any()
        assert rollout.terms.shape[1:] == (N_STEPS, 3)
        assert np.allclose(rollout.terms.sum(axis=0), rollout.rewards, atol=1e-5)
    finally:
        venv.close()


def test_same_seed_same_rollout_in_a_worker_or_in_this_process():
    rollouts = []
    for n_workers in (0, 1):
        venv = _expert_venv(n_workers)
        try:
            model = _model(venv)
            _collect(model)
            rollouts.append((model.rollout_buffer.observations.copy(), model.rollout_buffer.actions.copy()))
        finally:
            venv.close()
    assert np.array_equal(rollouts[0][0], rollouts[1][0]) and np.array_equal(rollouts[0][1], rollouts[1][1])
    assert rollout_seed(0, 0, 1) != rollout_seed(0, 0, 2) != rollout_seed(0, 1, 1)


def test_discrete_gate_actions_and_a_killed_worker_is_replaced():
    cfg = GateEnvConfig(scenario=ScenarioConfig(n_cavs=2, n_slow=1))
    venv = CoSimVecEnv(PolicyEnvFactory("gate", cfg), n_workers=1, seed=0)
    try:
        model = _model(venv)
        _collect(model)
        assert set(np.unique(model.rollout_buffer.actions)) <= {0.0, 1.0}
        os.kill(venv._processes[0].pid, signal.SIGKILL)
        venv._processes[0].join(timeout=10)
        callback = _Record()
        callback.init_callback(model)
        assert model.collect_rollouts(venv, callback, model.rollout_buffer, N_STEPS)
        assert venv.restarts == 1 and model.rollout_buffer.full
    finally:
        venv.close()


@pytest.mark.parametrize("backbone", ("transformer", "lstm", "mlp"))
def test_a_frozen_actor_lets_an_update_move_only_the_critic(backbone):
    """:func:`frozen_actor` on a shipped gate, whose feature extractor the actor and the critic share: an Adam step on
    a loss of both heads moves the value head alone, and every parameter takes gradients again after the block."""
    import torch

    from comocavs_sumo.learning.checkpoints import load_policy
    from comocavs_sumo.learning.rollouts import frozen_actor, value_parameters
    from comocavs_sumo.learning.stacks import named_stack, stack_gates

    policy = load_policy(stack_gates(named_stack(None), backbone)[0], "gate", 33)
    policy.set_training_mode(True)
    assert policy.share_features_extractor
    before = {name: p.detach().clone() for name, p in policy.named_parameters()}
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    obs = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (8, 33)), dtype=torch.float32)
    with frozen_actor(policy):
        values, log_prob, entropy = policy.evaluate_actions(obs, torch.zeros(8, dtype=torch.long))
        optimizer.zero_grad()
        (values.square().mean() - log_prob.mean() - entropy.mean()).backward()
        optimizer.step()
    moved = {name for name, p in policy.named_parameters() if not torch.equal(p, before[name])}
    critic = {name for name, p in policy.named_parameters() if id(p) in value_parameters(policy)}
    assert moved == critic and critic
    assert all(name.startswith(("value_net", "mlp_extractor.value_net")) for name in critic)
    assert all(p.requires_grad for p in policy.parameters())
