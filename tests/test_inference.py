"""The fast deterministic forward pass gives exactly SB3's ``predict(deterministic=True)`` for the shipped policies."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3 import PPO

from comocavs_sumo.inference import deterministic_actions, prepare_for_inference
from comocavs_sumo.training import CHECKPOINT_DIR, MODEL_FILE


@pytest.mark.parametrize("name", ["expert_lane0", "gate_transformer_t1", "gate_lstm_t1", "monolithic"])
def test_same_actions_as_sb3_predict(name):
    model = PPO.load(CHECKPOINT_DIR / name / MODEL_FILE, device="cpu")
    prepare_for_inference(model)
    size = model.observation_space.shape[0]
    rng = np.random.default_rng(0)
    for batch in (1, 3, 8):
        obs = (3.0 * rng.normal(size=(batch, size))).astype(np.float32)
        expected, _ = model.policy.predict(obs, deterministic=True)
        got = deterministic_actions(model, obs)
        assert got.shape == expected.shape and got.dtype == expected.dtype
        np.testing.assert_array_equal(got, expected)
    # Eval mode stays on (the Transformer's dropout would otherwise make repeated calls differ).
    assert not model.policy.training
    np.testing.assert_array_equal(deterministic_actions(model, obs), deterministic_actions(model, obs))
