"""Frozen trained experts, and what a lane decision sets in motion (for the gate env and the ``cdgmp`` controller)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig, from_dict
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.lanes import N_LANES
from comocavs_sumo.control.base import ShieldReport
from comocavs_sumo.control.gaps import LaneGaps
from comocavs_sumo.control.shield import SafetyShield
from comocavs_sumo.envs.actions import action_to_commands
from comocavs_sumo.envs.gate_env import GateEnvConfig
from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND
from comocavs_sumo.envs.observations import ExpertObservationBuilder, ExpertObservationParams
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.learning.checkpoints import (
    EXPERT_KIND,
    check_contract,
    expert_checkpoint,
    load_policy,
    read_metadata,
)
from comocavs_sumo.learning.inference import deterministic_actions
from comocavs_sumo.learning.seeds import expert_seeds
from comocavs_sumo.sim.snapshot import Snapshot


class ExpertPolicy:
    """A frozen expert: observations of a batch of CAVs -> (speed, steering), no gradients."""

    def __init__(
        self, path: Path, lane: int, track: RingTrack, cfg: ScenarioConfig, allow_mismatch: bool = False
    ) -> None:
        meta = read_metadata(path, EXPERT_KIND)
        self.contract_mismatches = check_contract(path, meta, cfg, allow_mismatch)
        try:
            obs_params = from_dict(ExpertObservationParams, meta["config"]["env"]["observation"])
        except (KeyError, TypeError):
            raise ComocavsError(f"checkpoint metadata of {path} has no env.observation settings") from None
        self.lane = lane
        self.cfg = cfg
        self.builder = ExpertObservationBuilder(track, cfg, obs_params)
        self.policy = load_policy(path, EXPERT_KIND, self.builder.size, lane, obs_params.schema().to_dict())

    def observations(self, snap: Snapshot, target_lane: np.ndarray) -> np.ndarray:
        """Low-level observations of every CAV, whose reference paths follow ``target_lane``."""
        return np.clip(self.builder.build(snap, target_lane), -OBSERVATION_BOUND, OBSERVATION_BOUND)

    def predict(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Speed and steering for a batch of low-level observations (one network call, no gradients)."""
        return action_to_commands(deterministic_actions(self.policy, observations), self.cfg.cav)

    def commands(
        self, snap: Snapshot, target_lane: np.ndarray, rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Speed and steering for the CAVs ``rows`` (all by default), whose reference paths follow ``target_lane``."""
        obs = self.observations(snap, target_lane)
        return self.predict(obs if rows is None else obs[rows])


def load_experts(
    cfg: GateEnvConfig, track: RingTrack, scenario: ScenarioConfig, allow_mismatch: bool = False
) -> list[ExpertPolicy]:
    """The frozen lane experts of ``cfg.experts_dir`` (of training seed ``cfg.experts_seed``), in lane order; their
    observation settings must agree."""
    root = cfg.experts_path()
    paths = [expert_checkpoint(lane, root, cfg.experts_seed) for lane in range(N_LANES)]
    if not all(path.is_file() for path in paths):
        seeds = expert_seeds(root)
        if cfg.experts_seed is None and seeds:
            raise ComocavsError(
                f"the experts in {root} were trained with seeds {' '.join(map(str, seeds))}; choose one (experts_seed "
                "in the gate config), or evaluate them all as one variant with --experts"
            )
        if cfg.experts_seed is not None:
            raise ComocavsError(
                f"no experts of training seed {cfg.experts_seed} in {root}; allowed: "
                f"{' '.join(map(str, seeds)) or 'none (its lane folders hold one expert each: experts_seed null)'}"
            )
    experts = [ExpertPolicy(path, lane, track, scenario, allow_mismatch) for lane, path in enumerate(paths)]
    if experts[0].builder.p != experts[1].builder.p:
        raise ComocavsError(f"the experts in {root} were trained with different observation settings; retrain one")
    return experts


class ExpertDriver:
    """What a gate decision sets in motion: the shield's lane check, the chosen lanes' experts, the speed cap."""

    def __init__(self, experts: list[ExpertPolicy], shield: SafetyShield) -> None:
        self.experts = experts
        self.shield = shield
        self.last_report: ShieldReport | None = None
        """What the shield changed in the last :meth:`drive` (None with the shield off)."""
        self._last_gaps: tuple[Snapshot, np.ndarray, LaneGaps] | None = None

    @classmethod
    def for_gate(
        cls, cfg: GateEnvConfig, track: RingTrack, scenario: ScenarioConfig, allow_mismatch: bool = False
    ) -> ExpertDriver:
        """The experts and shield a gate env config names."""
        return cls(load_experts(cfg, track, scenario, allow_mismatch), SafetyShield(track, scenario, cfg.shield))

    def open_lanes(self, snap: Snapshot, current: np.ndarray) -> np.ndarray:
        """(n_cavs, N_LANES): the lanes :meth:`drive` would let each CAV target (every lane with the shield off)."""
        if not self.shield.enabled:
            return np.ones((snap.n_cavs, N_LANES), dtype=bool)
        return self.shield.open_lanes(snap, self._gaps(snap, current), current)

    def _gaps(self, snap: Snapshot, current: np.ndarray) -> LaneGaps:
        """The shield's gaps of ``snap`` with these target lanes, computed once: a masked training step asks for them
        in :meth:`open_lanes` and again in :meth:`drive`."""
        last = self._last_gaps
        if last is not None and last[0] is snap and np.array_equal(last[1], current):
            return last[2]
        gaps = self.shield.gaps(snap, current)
        self._last_gaps = (snap, np.array(current, copy=True), gaps)
        return gaps

    def drive(
        self, snap: Snapshot, current: np.ndarray, chosen: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(target lane, speed, steering) of every CAV, given its current target lane and the gate's choice."""
        gaps = self._gaps(snap, current) if self.shield.enabled else None
        target = self.shield.lanes(snap, gaps, current, chosen) if gaps is not None else np.asarray(chosen, dtype=int)
        self.last_report = None
        obs = self.experts[0].observations(snap, target)
        n = snap.n_cavs
        speed, steering = np.zeros(n), np.zeros(n)
        for lane, expert in enumerate(self.experts):
            rows = np.flatnonzero(target == lane)
            if len(rows):
                speed[rows], steering[rows] = expert.predict(obs[rows])
        if gaps is not None:
            caps = self.shield.capped_speed(snap, gaps, target, speed, steering)
            speed = caps.speed
            previewed = self.shield.steering(snap, speed, steering)
            self.last_report = ShieldReport(
                caps.by_safe_speed,
                caps.by_lane_change,
                caps.by_edge,
                vetoed=target != np.asarray(chosen),
                steering_replaced=previewed != steering,
            )
            steering = previewed
        return target, speed, steering
