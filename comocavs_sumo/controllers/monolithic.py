"""The monolithic baseline: one trained policy turns both observations into speed and steering."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comocavs_sumo.checkpoints import load_policy, read_metadata
from comocavs_sumo.config import ScenarioConfig, from_dict
from comocavs_sumo.controllers.base import Commands, Controller, ControllerOptions
from comocavs_sumo.cosim import Snapshot
from comocavs_sumo.errors import ComocavsError
from comocavs_sumo.lanes import current_lanes
from comocavs_sumo.shield import SafetyShield
from comocavs_sumo.track import RingTrack

MONOLITHIC_KIND = "monolithic"


def default_monolithic_path() -> Path:
    """Where `comocavs train-monolithic` writes its policy by default (and where `monolithic` looks for it)."""
    from comocavs_sumo.training import CHECKPOINT_DIR, MODEL_FILE

    return CHECKPOINT_DIR / "monolithic" / MODEL_FILE


class MonolithicController(Controller):
    """``monolithic [--checkpoint PATH]``: no gate, no experts; the reported target lane is the lane a CAV is in.

    The shield's speed cap is on or off as the policy was trained (``env.shield`` in its metadata).
    """

    name = "monolithic"
    accepts = frozenset({"checkpoint"})

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None) -> None:
        from comocavs_sumo.envs.monolithic_env import MonolithicEnvConfig
        from comocavs_sumo.envs.observations import MonolithicObservationBuilder

        super().__init__(track, cfg, options)
        path = Path(self.options.checkpoint or default_monolithic_path())
        meta = read_metadata(path, MONOLITHIC_KIND)
        try:
            env_cfg = from_dict(MonolithicEnvConfig, {k: v for k, v in meta["config"]["env"].items() if k != "scenario"})
        except (KeyError, TypeError):
            raise ComocavsError(f"checkpoint metadata of {path} has no monolithic env settings") from None
        self.observer = MonolithicObservationBuilder(track, cfg, env_cfg.expert_observation, env_cfg.gate_observation)
        self.policy = load_policy(path, MONOLITHIC_KIND, self.observer.size)
        self.shield = SafetyShield(track, cfg, env_cfg.shield)

    def reset(self, snapshot: Snapshot) -> None:
        pass

    def act(self, snapshot: Snapshot) -> Commands:
        from comocavs_sumo.envs.expert_env import action_to_commands
        from comocavs_sumo.envs.monolithic_env import shielded_speed
        from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND
        from comocavs_sumo.inference import deterministic_actions

        obs = np.clip(self.observer.build(snapshot), -OBSERVATION_BOUND, OBSERVATION_BOUND)
        speed, steering = action_to_commands(deterministic_actions(self.policy, obs), self.cfg.cav)
        return Commands(speed=shielded_speed(self.shield, snapshot, speed), steering=steering, target_lane=current_lanes(snapshot))
