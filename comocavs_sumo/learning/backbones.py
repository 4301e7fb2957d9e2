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
from torch.nn import functional as F

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.envs.observations import GATE_NEIGHBOUR_FIELDS, GateObservationParams
from comocavs_sumo.learning.backbone_names import check_backbone_name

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
    """An encoder-only Transformer over [readout, ego, vehicles]; the readout token's output is the feature.

    In training mode the same layers (``self.encoder``'s parameters) run through
    :func:`readout_encoding`, about twice as fast as ``nn.TransformerEncoder``'s training path on
    these short sequences; in eval mode (rollouts, controllers) ``nn.TransformerEncoder``'s fused
    inference kernel runs, called directly where its conditions hold (:func:`fused_encoding`). Both
    compute the same function (to about 1e-6).
    """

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
        if self.training:
            return readout_encoding(self.encoder, seq)
        fused = torch.backends.mha.get_fastpath_enabled() and not torch.is_autocast_enabled()
        if fused and not torch.is_grad_enabled():
            return fused_encoding(self.encoder, seq)[:, 0]
        return self.encoder(seq)[:, 0]


def fused_encoding(encoder: nn.TransformerEncoder, seq: torch.Tensor) -> torch.Tensor:
    """``encoder(seq)`` in eval mode without gradients, by the fused kernel that ``nn.TransformerEncoderLayer`` itself
    calls then (``torch._transformer_encoder_layer_fwd``; the same numbers, bit for bit, tested), without the
    per-call checks around it: they took 0.2 ms of a 0.5 ms forward for one decision of six CAVs. The checks are
    settled by how :class:`TransformerBackbone` builds its layers (batch first, biases, ReLU, equal norm epsilons, an
    even head count, no masks, no norm after the last layer); the caller checks the rest (eval mode, no gradients,
    the fast path enabled, no autocast). Forward hooks on the layers do not run here."""
    x = seq
    for layer in encoder.layers:
        attention = layer.self_attn
        x = torch._transformer_encoder_layer_fwd(
            x,
            attention.embed_dim,
            attention.num_heads,
            attention.in_proj_weight,
            attention.in_proj_bias,
            attention.out_proj.weight,
            attention.out_proj.bias,
            layer.activation_relu_or_gelu == 2,
            layer.norm_first,
            layer.norm1.eps,
            layer.norm1.weight,
            layer.norm1.bias,
            layer.norm2.weight,
            layer.norm2.bias,
            layer.linear1.weight,
            layer.linear1.bias,
            layer.linear2.weight,
            layer.linear2.bias,
            None,
            None,
        )
    return x


def readout_encoding(encoder: nn.TransformerEncoder, seq: torch.Tensor) -> torch.Tensor:
    """``encoder(seq)[:, 0]``, computed only as far as token 0's output needs: the last layer attends from token 0
    alone (a sixth of its work here), and attention is two batched products instead of
    ``nn.MultiheadAttention``'s general path (whose CPU kernel is slow for sequences of 6 tokens).

    Supports what :class:`TransformerBackbone` builds: post-norm layers, ReLU, no dropout, no masks.
    """
    x = seq
    last = len(encoder.layers) - 1
    for i, layer in enumerate(encoder.layers):
        x = _post_norm_layer(layer, x, readout_only=i == last)
    return x[:, 0]


def _post_norm_layer(layer: nn.TransformerEncoderLayer, x: torch.Tensor, readout_only: bool) -> torch.Tensor:
    """One ``nn.TransformerEncoderLayer`` (norm_first=False, ReLU, dropout 0) on ``x`` (batch, tokens, width); with
    ``readout_only``, the output of token 0 alone (batch, 1, width)."""
    attention = layer.self_attn
    batch, tokens, width = x.shape
    heads = attention.num_heads
    head_width = width // heads
    weight, bias = attention.in_proj_weight, attention.in_proj_bias
    if readout_only:
        queries = F.linear(x[:, :1], weight[:width], bias[:width])
        keys, values = F.linear(x, weight[width:], bias[width:]).split(width, dim=-1)
        residual = x[:, :1]
    else:
        queries, keys, values = F.linear(x, weight, bias).split(width, dim=-1)
        residual = x
    n_queries = queries.shape[1]
    queries = queries.reshape(batch, n_queries, heads, head_width).transpose(1, 2)
    keys = keys.reshape(batch, tokens, heads, head_width).transpose(1, 2)
    values = values.reshape(batch, tokens, heads, head_width).transpose(1, 2)
    # Scores as (key, query): torch's softmax over the second-last axis is twice as fast as over a last axis of 6.
    scores = (keys * head_width**-0.5) @ queries.transpose(-2, -1)
    mixed = torch.softmax(scores, dim=-2).transpose(-2, -1) @ values
    attended = attention.out_proj(mixed.transpose(1, 2).reshape(batch, n_queries, width))
    h = layer.norm1(residual + attended)
    return layer.norm2(h + layer.linear2(F.relu(layer.linear1(h))))


BACKBONES: dict[str, type[BaseFeaturesExtractor]] = {
    "mlp": MlpBackbone,
    "lstm": LstmBackbone,
    "transformer": TransformerBackbone,
}


def backbone_class(name: str) -> type[BaseFeaturesExtractor]:
    """The extractor called ``name``; an unknown name is a ComocavsError listing the known ones."""
    return BACKBONES[check_backbone_name(name)]


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
