"""The controller interface: one snapshot in, commands for all CAVs at once out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.cosim import Snapshot
from comocavs_sumo.track import RingTrack


@dataclass(frozen=True)
class Commands:
    """Per-CAV commands of one step (arrays of shape (n_cavs,))."""

    speed: np.ndarray
    """Speed command (m/s)."""
    steering: np.ndarray
    """Steering command (rad, + = left)."""
    target_lane: np.ndarray
    """Paper lane the CAV is heading for (0 left, 1 right)."""


class Controller(ABC):
    """Drives every CAV of a co-simulation; subclasses hold per-episode state (e.g. lane decisions)."""

    name: str = "controller"

    def __init__(self, track: RingTrack, cfg: ScenarioConfig) -> None:
        self.track = track
        self.cfg = cfg

    @abstractmethod
    def reset(self, snapshot: Snapshot) -> None:
        """Start a new episode from ``snapshot``."""

    @abstractmethod
    def act(self, snapshot: Snapshot) -> Commands:
        """Commands for all CAVs in ``snapshot`` at once."""

    def on_respawn(self, cav_indices: np.ndarray, snapshot: Snapshot) -> None:  # noqa: B027 (optional hook)
        """Forget per-CAV state of re-spawned CAVs (default: nothing to forget)."""
