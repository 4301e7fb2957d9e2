"""Environments (layer 5): observations, actions, rewards and the gymnasium / SB3 envs around the co-simulation."""

from __future__ import annotations

import gymnasium as gym

EXPERT_ENV_ID = "comocavs/Expert-v0"

if EXPERT_ENV_ID not in gym.registry:
    gym.register(id=EXPERT_ENV_ID, entry_point="comocavs_sumo.envs.expert_env:SingleAgentExpertEnv")

__all__ = ["EXPERT_ENV_ID"]
