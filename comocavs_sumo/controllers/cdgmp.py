"""CDGMP: the trained gate picks every CAV's target lane at every step; that lane's expert drives."""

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

GATE_KIND = "gate"
DEFAULT_BACKBONE = "transformer"
DEFAULT_THRESHOLD = 1.0


def default_gate_path(backbone: str, safety_threshold: float = DEFAULT_THRESHOLD) -> Path:
    """Where `comocavs train-gate` writes a gate by default (and where `cdgmp` looks for it)."""
    from comocavs_sumo.training import CHECKPOINT_DIR, MODEL_FILE

    return CHECKPOINT_DIR / f"gate_{backbone}_t{safety_threshold:g}" / MODEL_FILE


class CdgmpController(Controller):
    """``cdgmp [--backbone B] [--checkpoint PATH]``: gate + experts, decisions revisable at every step.

    The safety shield is on or off as the gate was trained (``env.shield`` in its metadata).
    """

    name = "cdgmp"
    accepts = frozenset({"backbone", "checkpoint"})

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None) -> None:
        from comocavs_sumo.envs.gate_env import ExpertDriver, GateEnvConfig, load_experts
        from comocavs_sumo.envs.observations import GateObservationBuilder

        super().__init__(track, cfg, options)
        path = Path(self.options.checkpoint or default_gate_path(self.options.backbone or DEFAULT_BACKBONE))
        meta = read_metadata(path, GATE_KIND)
        if self.options.backbone is not None and meta.get("backbone") != self.options.backbone:
            raise ComocavsError(f"checkpoint {path} is a {meta.get('backbone')!r} gate; --backbone asked for {self.options.backbone!r}")
        try:
            env_cfg = from_dict(GateEnvConfig, {k: v for k, v in meta["config"]["env"].items() if k != "scenario"})
        except (KeyError, TypeError):
            raise ComocavsError(f"checkpoint metadata of {path} has no gate env settings") from None
        self.gate_backbone = meta.get("backbone")
        self.observer = GateObservationBuilder(track, cfg, env_cfg.observation)
        self.gate = load_policy(path, GATE_KIND, self.observer.size)
        self.driver = ExpertDriver(load_experts(env_cfg, track, cfg), SafetyShield(track, cfg, env_cfg.shield))
        self.target_lane = np.zeros(cfg.n_cavs, dtype=int)

    @property
    def backbone(self) -> str | None:
        return self.gate_backbone

    def reset(self, snapshot: Snapshot) -> None:
        self.target_lane = current_lanes(snapshot)

    def on_respawn(self, cav_indices: np.ndarray, snapshot: Snapshot) -> None:
        self.target_lane[cav_indices] = current_lanes(snapshot)[cav_indices]

    def act(self, snapshot: Snapshot) -> Commands:
        from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND
        from comocavs_sumo.inference import deterministic_actions

        obs = np.clip(self.observer.build(snapshot, self.target_lane), -OBSERVATION_BOUND, OBSERVATION_BOUND)
        decisions = deterministic_actions(self.gate, obs)
        self.target_lane, speed, steering = self.driver.drive(snapshot, self.target_lane, np.asarray(decisions, dtype=int).reshape(-1))
        return Commands(speed=speed, steering=steering, target_lane=self.target_lane.copy())
