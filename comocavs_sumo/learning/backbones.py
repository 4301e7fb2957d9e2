"""Gate feature extractors (SB3 ``features_extractor_class``): MLP, LSTM and Transformer.

The gate observation is read as entity tokens: the ego token (its first ``ego_size`` values)
and one token per surrounding vehicle (``token_size`` values each). The MLP sees the flat
vector; the LSTM runs over the token sequence (ego first) and reads out its last hidden state;
the Transformer is an encoder over the tokens plus a learned readout token, whose output is the
feature vector.
"""

from __future__ import annotations

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.envs.observations import GATE_NEIGHBOUR_FIELDS, GateObservationParams

EGO_SIZE = GateObservationParams().schema().to_dict()["ego_ring_phase"] + 3
"""Ego fields of the gate observation: ring phase 2, heading error 1, speed 1, lane 1."""
TOKEN_SIZE = len(GATE_NEIGHBOUR_FIELDS)


def split_tokens(
    obs: torch.Tensor, ego_size: int = EGO_SIZE, token_size: int = TOKEN_SIZE
) -> tuple[torch.Tensor, torch.Tensor]:
    """(batch, obs) -> ego (batch, ego_size) and vehicle tokens (batch, k, token_size)."""
    rest = obs.shape[1] - ego_size
    if rest < 0 or rest % token_size:
        raise ComocavsError(f"gate observation of size {obs.shape[1]} is not ego {ego_size} + k x {token_size}")
    return obs[:, :ego_size], obs[:, ego_size:].reshape(obs.shape[0], rest // token_size, token_size)


class MlpBackbone(BaseFeaturesExtractor):
    """Two hidden layers on the flat observation."""

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 64, hidden: int = 128) -> None:
        super().__init__(observation_space, features_dim)
        self.net = nn.Sequential(
            nn.Linear(observation_space.shape[0], hidden), nn.ReLU(), nn.Linear(hidden, features_dim), nn.ReLU()
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class LstmBackbone(BaseFeaturesExtractor):
    """An LSTM over [ego, vehicle 1, ..., vehicle k], each token embedded to the same width first."""

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 64, embed: int = 32) -> None:
        super().__init__(observation_space, features_dim)
        self.ego_embed = nn.Linear(EGO_SIZE, embed)
        self.token_embed = nn.Linear(TOKEN_SIZE, embed)
        self.lstm = nn.LSTM(embed, features_dim, batch_first=True)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        ego, tokens = split_tokens(obs)
        seq = torch.cat([self.ego_embed(ego).unsqueeze(1), self.token_embed(tokens)], dim=1)
        _, (h, _) = self.lstm(torch.relu(seq))
        return h[-1]


class TransformerBackbone(BaseFeaturesExtractor):
    """An encoder-only Transformer over [readout, ego, vehicles]; the readout token's output is the feature."""

    def __init__(
        self, observation_space: gym.spaces.Box, features_dim: int = 64, heads: int = 4, layers: int = 2
    ) -> None:
        super().__init__(observation_space, features_dim)
        self.ego_embed = nn.Linear(EGO_SIZE, features_dim)
        self.token_embed = nn.Linear(TOKEN_SIZE, features_dim)
        self.readout = nn.Parameter(torch.zeros(1, 1, features_dim))
        layer = nn.TransformerEncoderLayer(
            features_dim, heads, dim_feedforward=2 * features_dim, dropout=0.0, batch_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        ego, tokens = split_tokens(obs)
        seq = torch.cat(
            [self.readout.expand(obs.shape[0], -1, -1), self.ego_embed(ego).unsqueeze(1), self.token_embed(tokens)],
            dim=1,
        )
        return self.encoder(seq)[:, 0]


BACKBONES: dict[str, type[BaseFeaturesExtractor]] = {
    "mlp": MlpBackbone,
    "lstm": LstmBackbone,
    "transformer": TransformerBackbone,
}


def backbone_class(name: str) -> type[BaseFeaturesExtractor]:
    """The extractor called ``name``; an unknown name is a ComocavsError listing the known ones."""
    try:
        return BACKBONES[name]
    except KeyError:
        raise ComocavsError(f"unknown backbone {name!r}; allowed: {', '.join(BACKBONES)}") from None


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
