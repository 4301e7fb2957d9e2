"""What a continuous policy's action means: (speed, steering) commands, for the experts and the monolithic policy."""

from __future__ import annotations

import numpy as np

from comocavs_sumo.base.config import VehicleParams


def action_to_commands(actions: np.ndarray, cav: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Actions in [-1, 1]^2 -> (speed in [v_min, v_max], steering in [-steer_max, steer_max])."""
    a = np.clip(np.asarray(actions, dtype=float).reshape(-1, 2), -1.0, 1.0)
    speed = cav.v_min + 0.5 * (a[:, 0] + 1.0) * (cav.v_max - cav.v_min)
    return speed, a[:, 1] * cav.steer_max


def commands_to_action(speed: np.ndarray, steering: np.ndarray, cav: VehicleParams) -> np.ndarray:
    """The inverse of :func:`action_to_commands` (clipped to the action box)."""
    a0 = 2.0 * (np.asarray(speed) - cav.v_min) / (cav.v_max - cav.v_min) - 1.0
    return np.clip(np.stack([a0, np.asarray(steering) / cav.steer_max], axis=1), -1.0, 1.0)
