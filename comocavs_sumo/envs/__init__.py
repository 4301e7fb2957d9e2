"""Environments (layer 5): observations, actions, rewards, and the SB3, PettingZoo and gymnasium adapters around the
co-simulation. The gymnasium ids are registered by the package's ``__init__``."""
