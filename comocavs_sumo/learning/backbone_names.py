"""The gate's backbone names, without torch: the command line offers them as choices, and building the parser must
not import torch (1-2 s) for a command that never uses it. :data:`~comocavs_sumo.learning.backbones.BACKBONES` maps
each to its class (a test checks the two agree)."""

from __future__ import annotations

BACKBONE_NAMES = ("lstm", "mlp", "transformer")
