"""Gate backbones: token split, output shapes, gradients, permutation behaviour, and one real PPO update on the gate
env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.learning.backbones import (
    BACKBONES,
    EGO_SIZE,
    TOKEN_SIZE,
    backbone_class,
    parameter_count,
    split_tokens,
)

SPACE = gym.spaces.Box(-10, 10, (33,), np.float32)


def test_tokens_are_ego_plus_vehicles():
    obs = torch.arange(2 * 33, dtype=torch.float32).reshape(2, 33)
    ego, tokens = split_tokens(obs)
    assert EGO_SIZE == 5 and TOKEN_SIZE == 7
    assert ego.shape == (2, 5) and tokens.shape == (2, 4, 7)
    assert torch.equal(tokens[0, 1], obs[0, 12:19])
    with pytest.raises(ComocavsError, match="is not ego 5"):
        split_tokens(torch.zeros(1, 30))


@pytest.mark.parametrize("name", list(BACKBONES))
def test_backbones_map_observations_to_features(name):
    torch.manual_seed(0)
    net = backbone_class(name)(SPACE, features_dim=64)
    obs = torch.randn(8, 33)
    out = net(obs)
    assert out.shape == (8, 64) and torch.isfinite(out).all()
    out.sum().backward()
    assert all(p.grad is not None for p in net.parameters() if p.requires_grad)
    assert 1_000 < parameter_count(net) < 200_000


def test_transformer_ignores_the_order_of_vehicles():
    torch.manual_seed(0)
    net = backbone_class("transformer")(SPACE).eval()
    obs = torch.randn(3, 33)
    ego, tokens = split_tokens(obs)
    swapped = torch.cat([ego, tokens[:, [2, 0, 3, 1]].reshape(3, -1)], dim=1)
    assert torch.allclose(net(obs), net(swapped), atol=1e-5)


def test_transformer_training_path_computes_what_the_encoder_computes():
    torch.manual_seed(0)
    net = backbone_class("transformer")(SPACE)
    with torch.no_grad():  # a readout token that is not zero, so that every path matters
        net.readout.normal_()
    obs = torch.randn(64, 33)
    fast = net.train()(obs)
    ego, tokens = split_tokens(obs)
    seq = torch.cat([net.readout.expand(64, -1, -1), net.ego_embed(ego).unsqueeze(1), net.token_embed(tokens)], dim=1)
    reference = net.encoder(seq)[:, 0]  # nn.TransformerEncoder's own training path
    assert torch.allclose(fast, reference, atol=1e-5)
    with torch.no_grad():
        assert torch.allclose(net.eval()(obs), reference, atol=1e-5)
    params = [p for p in net.parameters() if p.requires_grad]
    fast_grads = torch.autograd.grad(fast.square().sum(), params)
    reference_grads = torch.autograd.grad(reference.square().sum(), params)
    for a, b in zip(fast_grads, reference_grads, strict=True):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-4)


def test_the_transformers_inference_path_is_the_encoders_eval_path_bit_for_bit():
    """Eval mode without gradients calls the fused kernel directly: the same bits as ``nn.TransformerEncoder`` in
    eval mode, on the shipped gates and on random weights, for the batch sizes an evaluation uses."""
    from comocavs_sumo.learning.checkpoints import load_policy
    from comocavs_sumo.learning.stacks import named_stack, stack_gates

    torch.manual_seed(0)
    random_net = backbone_class("transformer")(SPACE).eval()
    shipped = [load_policy(p, "gate", 33).pi_features_extractor for p in stack_gates(named_stack(None), "transformer")]
    for net in [random_net, *shipped]:
        for rows in (1, 6, 16, 64):
            obs = 3.0 * torch.randn(rows, 33)
            ego, tokens = split_tokens(obs)
            seq = torch.cat(
                [net.readout.expand(rows, -1, -1), net.ego_embed(ego).unsqueeze(1), net.token_embed(tokens)], dim=1
            )
            with torch.no_grad():
                assert torch.equal(net(obs), net.encoder(seq)[:, 0])


def test_the_command_lines_backbone_names_are_the_backbones():
    from comocavs_sumo.learning.backbone_names import BACKBONE_NAMES

    assert list(BACKBONES) == list(BACKBONE_NAMES)


def test_unknown_backbone_is_a_clear_error():
    with pytest.raises(ComocavsError, match="unknown backbone 'cnn'; allowed: mlp, lstm, transformer"):
        backbone_class("cnn")


@pytest.mark.sumo
@pytest.mark.parametrize("name", list(BACKBONES))
def test_one_ppo_update_on_the_gate_env(name):
    from stable_baselines3 import PPO

    from comocavs_sumo.base.config import ScenarioConfig
    from comocavs_sumo.envs.gate_env import GateEnvConfig
    from comocavs_sumo.envs.vec_env import CoSimVecEnv
    from comocavs_sumo.learning.kinds import PolicyEnvFactory

    venv = CoSimVecEnv(
        PolicyEnvFactory("gate", GateEnvConfig(scenario=ScenarioConfig(n_cavs=2, n_slow=1))), n_workers=0, seed=0
    )
    try:
        model = PPO(
            "MlpPolicy",
            venv,
            n_steps=16,
            batch_size=16,
            n_epochs=1,
            seed=0,
            device="cpu",
            policy_kwargs={
                "features_extractor_class": backbone_class(name),
                "features_extractor_kwargs": {"features_dim": 32},
            },
        )
        model.learn(32)
        assert model.num_timesteps == 32
        actions, _ = model.predict(venv.reset(), deterministic=True)
        assert set(actions.tolist()) <= {0, 1}
    finally:
        venv.close()
