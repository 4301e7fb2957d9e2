"""``ppo.mask_vetoed``: a gate's lane choices drawn and learnt among the lanes the shield leaves open (invalid-action
masking). What is open is what the shield carries out; a step with one open lane adds nothing to the policy's
gradient; the rollouts draw no closed lane; ``ppo.target_kl`` stops an update's epochs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.distributions import CategoricalDistribution

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.envs.gate_env import GateEnvConfig
from comocavs_sumo.envs.vec_env import CoSimVecEnv
from comocavs_sumo.learning.kinds import PolicyEnvFactory, load_config, train
from comocavs_sumo.learning.rollouts import CoSimPPO, masked
from comocavs_sumo.learning.training import PPOParams, _ppo


def _categorical(logits: torch.Tensor) -> CategoricalDistribution:
    dist = CategoricalDistribution(logits.shape[1])
    dist.proba_distribution(logits)
    return dist


def test_a_step_with_one_open_choice_adds_nothing_to_the_gradient():
    logits = torch.tensor([[0.3, -1.2], [2.0, 0.5], [-0.4, 0.9]], requires_grad=True)
    choices = torch.tensor([[True, True], [True, False], [False, True]])
    dist = masked(_categorical(logits), choices)
    actions = torch.tensor([1, 0, 1])
    log_prob, entropy = dist.log_prob(actions), dist.entropy()
    plain = _categorical(logits.detach())
    # Where both lanes are open, the distribution is the policy's own, to the last bit.
    assert torch.equal(log_prob[0], plain.log_prob(actions)[0]) and torch.equal(entropy[0], plain.entropy()[0])
    # Where one is, the open lane is certain: log-probability 0, entropy 0, and no gradient on either logit.
    assert torch.equal(log_prob[1:], torch.zeros(2)) and torch.equal(entropy[1:], torch.zeros(2))
    (log_prob.sum() + entropy.sum()).backward()
    assert torch.equal(logits.grad[1:], torch.zeros(2, 2)) and logits.grad[0].abs().sum() > 0
    # KL between two masked distributions with one open lane is 0 (the anchor pulls only where there is a choice).
    anchor = masked(_categorical(torch.tensor([[0.0, 0.0], [-3.0, 3.0], [3.0, -3.0]])), choices)
    kl = torch.distributions.kl_divergence(anchor.distribution, dist.distribution)
    assert torch.equal(kl[1:], torch.zeros(2)) and kl[0] > 0
    assert masked(plain, None) is plain


def test_the_mask_is_refused_for_a_policy_without_lane_choices(tmp_path):
    with pytest.raises(ConfigError, match="mask_vetoed = 1 is not allowed; allowed: true or false"):
        PPOParams(mask_vetoed=1)
    cfg = load_config("expert", None)
    cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, mask_vetoed=True))
    with pytest.raises(ConfigError, match="masks a gate's lane choices; a expert policy has none; allowed: false"):
        train("expert", cfg, tmp_path / "out", total_steps=1, progress=False)
    assert not (tmp_path / "out").exists()


def _dense_gate_cfg() -> GateEnvConfig:
    # Six CAVs and five slow vehicles on the ring: lanes close often (about half the steps in the runs below).
    return GateEnvConfig(scenario=ScenarioConfig(n_cavs=6, n_slow=5), max_steps=200, resample_every=400)


@pytest.mark.sumo
def test_the_open_lanes_are_what_the_shield_carries_out():
    env = PolicyEnvFactory("gate", _dense_gate_cfg())(4)
    try:
        env.reset(4)
        rng = np.random.default_rng(0)
        closed = 0
        for _ in range(150):
            snap, current = env.snapshot, env.target_lane.copy()
            choices = env.action_choices()
            assert choices[np.arange(env.n_agents), current].all()  # its own lane is always open
            for lane in range(choices.shape[1]):
                target, _, _ = env.driver.drive(snap, current, np.full(env.n_agents, lane))
                assert np.array_equal(target == lane, choices[:, lane])
            closed += int((~choices).sum())
            env.step(rng.integers(0, 2, env.n_agents))
        assert closed > 0
    finally:
        env.close()


@pytest.mark.sumo
def test_masked_rollouts_draw_only_open_lanes_and_the_update_leaves_closed_steps_alone():
    venv = CoSimVecEnv(PolicyEnvFactory("gate", _dense_gate_cfg()), n_workers=1, seed=2)
    try:
        model = CoSimPPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
        model.mask_vetoed_choices()
        model._setup_learn(64 * venv.num_envs, callback=None)
        callback = CallbackList([])
        callback.init_callback(model)
        assert model.collect_rollouts(venv, callback, model.rollout_buffer, 64)
        buffer = model.rollout_buffer
        taken = np.take_along_axis(buffer.choices, buffer.actions.astype(int), axis=-1)
        assert taken.all() and not buffer.choices.all()
        # With every step left one choice (the lane each took), the update moves the critic but not the actor's head.
        drawn = buffer.choices.copy()
        buffer.choices[:] = False
        np.put_along_axis(buffer.choices, buffer.actions.astype(int), True, axis=-1)
        actor = [*model.policy.mlp_extractor.policy_net.parameters(), *model.policy.action_net.parameters()]
        before = [p.detach().clone() for p in actor]
        critic_before = [p.detach().clone() for p in model.policy.value_net.parameters()]
        model.train()
        assert all(torch.equal(p, b) for p, b in zip(actor, before, strict=True))
        assert not all(
            torch.equal(p, b) for p, b in zip(model.policy.value_net.parameters(), critic_before, strict=True)
        )
        # ppo.target_kl stops the epochs as SB3 does: the first minibatch is still the rollout's policy (KL about 0)
        # and takes its step, a large one here; after it the KL is past the target, and the update stops before
        # the next minibatch's step.
        buffer.choices[:] = buffer.swap_and_flatten(drawn)  # the rollout's own
        steps = []
        step = model.policy.optimizer.step
        model.policy.optimizer.step = lambda *a, **k: steps.append(1) or step(*a, **k)
        updates = model._n_updates
        model.lr_schedule = lambda _: 0.5
        model.target_kl = 0.01
        model.train()
        assert len(steps) == 1 and model._n_updates == updates + 1
        model.target_kl = None
        model.train()
        assert len(steps) == 1 + model.n_epochs * (64 * venv.num_envs // model.batch_size)
    finally:
        venv.close()


@pytest.mark.sumo
def test_the_entropy_price_makes_an_update_more_decisive_and_nothing_else():
    """``ppo.entropy_price`` is SB3's entropy coefficient turned round: with no advantage to follow, an update lowers
    the gate's entropy on the rollout's steps, where without the price it leaves the actor as it was."""
    cfg = load_config("gate", None)
    cfg = dataclasses.replace(
        cfg,
        ppo=dataclasses.replace(
            cfg.ppo, entropy_epsilon=0.0, entropy_price=0.5, frames_per_batch=384, minibatch_size=64, num_epochs=2
        ),
    )
    venv = CoSimVecEnv(PolicyEnvFactory("gate", _dense_gate_cfg()), n_workers=1, seed=3)
    try:
        model = _ppo(cfg, venv, None, {})
        assert model.ent_coef == -0.5
        model._setup_learn(64 * venv.num_envs, callback=None)
        callback = CallbackList([])
        callback.init_callback(model)
        assert model.collect_rollouts(venv, callback, model.rollout_buffer, 64)
        model.rollout_buffer.advantages[:] = 0.0
        obs = torch.as_tensor(model.rollout_buffer.observations.reshape(-1, *venv.observation_space.shape))

        def entropy() -> float:
            with torch.no_grad():
                return float(model.policy.get_distribution(obs).entropy().mean())

        actor = [*model.policy.mlp_extractor.policy_net.parameters(), *model.policy.action_net.parameters()]
        before = [p.detach().clone() for p in actor]
        entropy_before = entropy()
        model.lr_schedule = lambda _: 1e-3
        model.ent_coef = 0.0
        model.train()
        assert all(torch.equal(p, b) for p, b in zip(actor, before, strict=True))
        model.ent_coef = -0.5
        model.train()
        assert entropy() < entropy_before - 1e-3
    finally:
        venv.close()
    with pytest.raises(ConfigError, match=r"ppo.entropy_price = -0.1 is out of range; allowed: a number >= 0"):
        PPOParams(entropy_price=-0.1)
