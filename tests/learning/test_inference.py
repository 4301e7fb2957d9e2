"""The fast deterministic forward pass gives exactly SB3's ``predict(deterministic=True)`` for the shipped policies."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from comocavs_sumo.learning.checkpoints import CHECKPOINT_DIR, MODEL_FILE, MOVED_MODULES, load_model, moved_objects
from comocavs_sumo.learning.inference import SMALL_BATCH, deterministic_actions, prepare_for_inference


@pytest.mark.parametrize("name", ["expert_lane0", "gate_transformer_t1", "gate_lstm_t1", "monolithic"])
def test_same_actions_as_sb3_predict(name):
    model = load_model(CHECKPOINT_DIR / name / MODEL_FILE)
    prepare_for_inference(model.policy)
    size = model.observation_space.shape[0]
    rng = np.random.default_rng(0)
    for batch in (1, 3, 8):
        obs = (3.0 * rng.normal(size=(batch, size))).astype(np.float32)
        expected, _ = model.policy.predict(obs, deterministic=True)
        got = deterministic_actions(model.policy, obs)
        assert got.shape == expected.shape and got.dtype == expected.dtype
        np.testing.assert_array_equal(got, expected)
    # Eval mode stays on (the Transformer's dropout would otherwise make repeated calls differ).
    assert not model.policy.training
    np.testing.assert_array_equal(deterministic_actions(model.policy, obs), deterministic_actions(model.policy, obs))


def test_checkpoints_written_before_the_layered_package_load_with_their_classes_moved():
    """The shipped gates name ``comocavs_sumo.backbones`` inside their pickled policy_kwargs: plain SB3 cannot load
    them, ours can."""
    path = CHECKPOINT_DIR / "gate_transformer_t1" / MODEL_FILE
    assert "comocavs_sumo.backbones" in MOVED_MODULES
    with pytest.raises(ModuleNotFoundError, match=r"comocavs_sumo\.backbones"):
        PPO.load(path, device="cpu")
    kwargs = moved_objects(path)["policy_kwargs"]
    assert kwargs["features_extractor_class"].__module__ == "comocavs_sumo.learning.backbones"
    assert type(load_model(path).policy.features_extractor).__name__ == "TransformerBackbone"
    assert moved_objects(CHECKPOINT_DIR / "expert_lane0" / MODEL_FILE) == {}  # nothing to map in an expert


@pytest.mark.parametrize(("rows", "threads_inside"), [(6, 1), (SMALL_BATCH, 1), (SMALL_BATCH + 1, 2)])
def test_small_batches_run_on_one_thread_and_the_count_is_restored(rows, threads_inside):
    """One decision for every CAV runs on one torch thread (torch's threads spin against other processes); large
    batches keep the process's count, and the count is the same after the call."""
    model = load_model(CHECKPOINT_DIR / "expert_lane0" / MODEL_FILE)
    prepare_for_inference(model.policy)
    seen = []
    hook = model.policy.action_net.register_forward_hook(lambda *_: seen.append(torch.get_num_threads()))
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        obs = np.zeros((rows, model.observation_space.shape[0]), dtype=np.float32)
        got = deterministic_actions(model.policy, obs)
        assert seen == [threads_inside] and torch.get_num_threads() == 2
        # The same code on the same number of threads gives the same bits; on another count a matrix product may
        # sum in another order (on some CPUs 1.5e-8 apart, 1 vs 2 threads), so only within float32 rounding.
        np.testing.assert_allclose(got, model.policy.predict(obs, deterministic=True)[0], rtol=1e-5, atol=1e-6)
        torch.set_num_threads(threads_inside)
        np.testing.assert_array_equal(got, model.policy.predict(obs, deterministic=True)[0])
    finally:
        hook.remove()
        torch.set_num_threads(before)


@pytest.mark.parametrize(
    "name",
    [
        "expert_lane0",
        "gate_transformer_t1",
        "gate_lstm_t1",
        "monolithic",
        "imitation/seed0/gate_transformer_t1",
        "imitation/seed1/expert_lane1",
    ],
)
def test_load_policy_builds_the_policy_ppo_load_builds_and_touches_no_global_generator(name):
    """The policy alone (no PPO algorithm, no optimizer): PPO.load's weights and actions, and the global torch and
    numpy generators as they were (PPO.load seeds both with the checkpoint's training seed)."""
    from comocavs_sumo.learning.checkpoints import load_policy, read_metadata

    path = CHECKPOINT_DIR / name / MODEL_FILE
    meta = read_metadata(path)
    torch.manual_seed(123)
    np.random.seed(123)
    torch_state, numpy_state = torch.get_rng_state(), np.random.get_state()[1].copy()
    policy = load_policy(path, meta["kind"], meta["observation_size"], meta.get("lane"))
    assert torch.equal(torch.get_rng_state(), torch_state) and np.array_equal(np.random.get_state()[1], numpy_state)
    assert policy.optimizer is None and not policy.training
    model = load_model(path)
    prepare_for_inference(model.policy)
    assert type(policy) is type(model.policy)
    mine, theirs = policy.state_dict(), model.policy.state_dict()
    assert mine.keys() == theirs.keys() and all(torch.equal(mine[k], theirs[k]) for k in mine)
    obs = (3.0 * np.random.default_rng(0).normal(size=(7, meta["observation_size"]))).astype(np.float32)
    np.testing.assert_array_equal(deterministic_actions(policy, obs), deterministic_actions(model.policy, obs))
