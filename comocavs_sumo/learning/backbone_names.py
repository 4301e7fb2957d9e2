"""The gate's backbone names, without torch: the command line offers and checks them, and a command must not import
torch (1-2 s) to refuse a bad name. :data:`~comocavs_sumo.learning.backbones.BACKBONES` maps each to its class (a test
checks the two agree)."""

from __future__ import annotations

from comocavs_sumo.base.errors import ComocavsError

BACKBONE_NAMES = ("mlp", "lstm", "transformer")


def check_backbone_name(name: str) -> str:
    """``name``, or a ComocavsError listing the known backbones."""
    if name not in BACKBONE_NAMES:
        raise ComocavsError(f"unknown backbone {name!r}; allowed: {', '.join(BACKBONE_NAMES)}")
    return name
