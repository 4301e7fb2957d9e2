"""A trained low-level expert driving every CAV towards (and along) one lane."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comocavs_sumo.checkpoints import load_policy, read_metadata
from comocavs_sumo.config import ScenarioConfig, from_dict
from comocavs_sumo.controllers.base import Commands, Controller, ControllerOptions
from comocavs_sumo.cosim import Snapshot
from comocavs_sumo.errors import ComocavsError
from comocavs_sumo.track import RingTrack

EXPERT_KIND = "expert"


def default_expert_path(lane: int) -> Path:
    from comocavs_sumo.training import CHECKPOINT_DIR, MODEL_FILE

    return CHECKPOINT_DIR / f"expert_lane{lane}" / MODEL_FILE


class ExpertPolicy:
    """A frozen expert: observations of a batch of CAVs -> (speed, steering), no gradients."""

    def __init__(self, path: Path, lane: int, track: RingTrack, cfg: ScenarioConfig) -> None:
        from comocavs_sumo.envs.observations import ExpertObservationBuilder, ExpertObservationParams

        meta = read_metadata(path, EXPERT_KIND)
        try:
            obs_params = from_dict(ExpertObservationParams, meta["config"]["env"]["observation"])
        except (KeyError, TypeError):
            raise ComocavsError(f"checkpoint metadata of {path} has no env.observation settings") from None
        self.lane = lane
        self.cfg = cfg
        self.builder = ExpertObservationBuilder(track, cfg, obs_params)
        self.model = load_policy(path, EXPERT_KIND, self.builder.size, lane)

    def observations(self, snap: Snapshot, target_lane: np.ndarray) -> np.ndarray:
        """Low-level observations of every CAV, whose reference paths follow ``target_lane``."""
        from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND

        return np.clip(self.builder.build(snap, target_lane), -OBSERVATION_BOUND, OBSERVATION_BOUND)

    def predict(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Speed and steering for a batch of low-level observations (one network call, no gradients)."""
        from comocavs_sumo.envs.expert_env import action_to_commands
        from comocavs_sumo.inference import deterministic_actions

        return action_to_commands(deterministic_actions(self.model, observations), self.cfg.cav)

    def commands(self, snap: Snapshot, target_lane: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Speed and steering for the CAVs ``rows`` (all by default), whose reference paths follow ``target_lane``."""
        obs = self.observations(snap, target_lane)
        return self.predict(obs if rows is None else obs[rows])


class ExpertController(Controller):
    """``expert --lane L [--checkpoint PATH]``: every CAV follows the lane-L expert."""

    name = "expert"
    accepts = frozenset({"lane", "checkpoint"})
    scenario_defaults = {"n_slow": 0}

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None) -> None:
        super().__init__(track, cfg, options)
        if self.options.lane is None:
            raise ComocavsError("controller 'expert' needs --lane 0 or --lane 1 (the expert's target lane)")
        lane = int(self.options.lane)
        path = self.options.checkpoint or default_expert_path(lane)
        self.policy = ExpertPolicy(Path(path), lane, track, cfg)
        self.target = np.full(cfg.n_cavs, lane, dtype=int)

    def reset(self, snapshot: Snapshot) -> None:
        pass

    def act(self, snapshot: Snapshot) -> Commands:
        speed, steering = self.policy.commands(snapshot, self.target)
        return Commands(speed=speed, steering=steering, target_lane=self.target.copy())
