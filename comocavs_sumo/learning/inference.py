"""Deterministic actions of a trained SB3 PPO policy, without SB3's per-call overhead.

``policy.predict`` switches every module to eval mode, builds a torch distribution and checks
the observation on every call: about half a millisecond, several times per simulation step for
CDGMP and the gate environment. :func:`deterministic_actions` runs the same layers once the
policy is in eval mode and returns the same values: the Gaussian's mean clipped to the action
box (continuous experts, monolithic policy), or the most probable action (the gate).

Small batches (one decision for every CAV of a simulation) run on one torch thread, whatever
else runs on the machine: see :data:`SMALL_BATCH`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import preprocess_obs

SMALL_BATCH = 32
"""Batches of up to this many observations run on one torch thread. Measured on 2 cores: idle, one
thread is as fast or faster up to 16 (Transformer gate) to 64 rows (expert), for instance 0.053
against 0.059 ms for an expert and 0.52 against 0.58 ms for the Transformer gate at 6 rows; with
one other CPU-bound process running, torch's second thread spins against it and a CDGMP decision
took 6.97 ms instead of 1.43 ms. Larger batches keep torch's thread count (two threads halve a
4,096-row batch)."""


def prepare_for_inference(policy: BasePolicy) -> None:
    """Put a loaded policy in eval mode once (dropout off), as ``predict`` does on every call."""
    policy.set_training_mode(False)


def deterministic_actions(policy: BasePolicy, observations: np.ndarray) -> np.ndarray:
    """Actions of ``policy`` (an SB3 actor-critic policy prepared by :func:`prepare_for_inference`, or a PPO model's
    ``.policy`` in eval mode) for a batch of observations."""
    batch = np.asarray(observations, dtype=np.float32).reshape(-1, *policy.observation_space.shape)
    threads = torch.get_num_threads()
    single = threads > 1 and len(batch) <= SMALL_BATCH  # (setting the count costs 0.1 us)
    if single:
        torch.set_num_threads(1)
    try:
        return _actions(policy, batch)
    finally:
        if single:
            torch.set_num_threads(threads)


def _actions(policy, batch: np.ndarray) -> np.ndarray:
    """The deterministic actions of ``policy`` for ``batch`` (rows of observations)."""
    with torch.no_grad():
        obs = torch.as_tensor(batch)
        # What ActorCriticPolicy.get_distribution computes before it builds the distribution.
        features = policy.pi_features_extractor(
            preprocess_obs(obs, policy.observation_space, normalize_images=policy.normalize_images)
        )
        out = policy.action_net(policy.mlp_extractor.forward_actor(features))
        if isinstance(policy.action_space, gym.spaces.Discrete):
            # The mode of SB3's categorical distribution: the argmax of torch's normalised probabilities.
            probs = torch.softmax(out - out.logsumexp(dim=-1, keepdim=True), dim=-1)
            return probs.argmax(dim=1).numpy()
    space = policy.action_space
    return np.clip(out.numpy().reshape(-1, *space.shape), space.low, space.high)
