"""The monolithic baseline's training environment: one policy, continuous (speed, steering), no gate.

It tests the paper's claim that splitting lane decisions (gate) from motion control (experts)
helps. The single policy sees both levels' observations: the low-level one towards each lane
(reference paths of lane 0 and of lane 1) and the high-level one (the traffic around it). It is
rewarded with the low-level terms, taking the lane the CAV is in as its target, plus the gate's
lane-change, risky-lane and safe-lane terms, so it is asked for the same behaviour as CDGMP.
Episodes work as in :mod:`comocavs_sumo.envs.multi_agent`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from comocavs_sumo.base.config import ScenarioConfig, SpawnParams
from comocavs_sumo.base.lanes import current_lanes
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.shield import SafetyShield, ShieldParams
from comocavs_sumo.envs.actions import action_to_commands
from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND, MultiAgentCoSimEnv, TrafficRanges, check_episode_settings
from comocavs_sumo.envs.observations import (
    ExpertObservationParams,
    GateObservationParams,
    MonolithicObservationBuilder,
    ObservationSchema,
    monolithic_schema,
)
from comocavs_sumo.envs.rewards import (
    REWARD_TERMS,
    ExpertRewards,
    ExpertRewardWeights,
    GateRewardWeights,
    gate_reward_terms,
)
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.snapshot import Snapshot

LANE_CHOICE_TERMS = ("lane_change", "risky_lane", "safe_lane")
"""The gate's reward terms the monolithic policy also earns (collisions are in the low-level terms)."""


def _monolithic_scenario() -> ScenarioConfig:
    return ScenarioConfig(n_cavs=8, n_slow=3, spawn=SpawnParams(max_offset_error=0.012, max_heading_error=0.08))


@dataclass(frozen=True)
class MonolithicEnvConfig:
    """Everything that defines the monolithic environment (key ``env`` of training/configs/monolithic.yaml)."""

    max_steps: int = 512
    resample_every: int = 2048
    safety_threshold: float = 1.0
    """As for the gate: a slower vehicle ahead in the CAV's lane closer than this (m) makes the lane risky."""
    scenario: ScenarioConfig = field(default_factory=_monolithic_scenario)
    traffic: TrafficRanges = field(default_factory=TrafficRanges)
    """Traffic drawn with every scenario re-draw (off by default: the scenario's own)."""
    expert_observation: ExpertObservationParams = field(default_factory=ExpertObservationParams)
    gate_observation: GateObservationParams = field(default_factory=GateObservationParams)
    rewards: ExpertRewardWeights = field(default_factory=ExpertRewardWeights)
    lane_rewards: GateRewardWeights = field(default_factory=GateRewardWeights)
    """Only its lane_change, risky_lane and safe_lane weights are used."""
    shield: ShieldParams = field(default_factory=ShieldParams)
    """The same safety shield as CDGMP's; with no lane decisions to check, only its speed cap applies."""

    def __post_init__(self) -> None:
        check_episode_settings(
            "monolithic", self.max_steps, self.resample_every, self.scenario.n_cavs, self.safety_threshold
        )

    def schema(self) -> ObservationSchema:
        return monolithic_schema(self.expert_observation, self.gate_observation)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def shielded_speed(shield: SafetyShield, snap: Snapshot, speed: np.ndarray, steering: np.ndarray) -> np.ndarray:
    """The monolithic policy's speeds under the shield's cap (its target lane is the lane it is in)."""
    return shield.speed(snap, shield.gaps(snap), current_lanes(snap), speed, steering) if shield.enabled else speed


class MultiAgentMonolithicEnv(MultiAgentCoSimEnv):
    """All CAVs of one simulation as agents of one monolithic policy: Box(2) = (speed, steering) in [-1, 1]."""

    reward_term_names = REWARD_TERMS + LANE_CHOICE_TERMS

    def __init__(
        self, cfg: MonolithicEnvConfig, seed: int = 0, net_dir: Path = SUMO_NET_DIR, map_path: Path = MAP_PATH
    ) -> None:
        super().__init__(cfg.scenario, cfg.max_steps, cfg.resample_every, seed, net_dir, map_path, cfg.traffic)
        self.cfg = cfg
        self.observer = MonolithicObservationBuilder(
            self.track, cfg.scenario, cfg.expert_observation, cfg.gate_observation
        )
        self.shield = SafetyShield(self.track, cfg.scenario, cfg.shield)
        self.rewards = ExpertRewards(self.track, cfg.scenario, cfg.rewards)
        self.observation_space = gym.spaces.Box(
            -OBSERVATION_BOUND, OBSERVATION_BOUND, (self.observer.size,), np.float32
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._prev_lane = np.zeros(self.n_agents, dtype=int)
        self._prev_s_on_lane = np.zeros((self.n_agents, 2))
        self._prev_steering = np.zeros(self.n_agents)

    def observe(self, snap: Snapshot) -> np.ndarray:
        return np.clip(self.observer.build(snap), -OBSERVATION_BOUND, OBSERVATION_BOUND)

    def commands(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        speed, steering = action_to_commands(actions, self.cfg.scenario.cav)
        return shielded_speed(self.shield, self.snapshot, speed, steering), steering

    def reward_terms(self, snap: Snapshot, events: CollisionEvents) -> dict[str, np.ndarray]:
        lane = current_lanes(snap)
        rows = np.arange(self.n_agents)
        terms = self.rewards.terms(snap, events, lane, self._prev_s_on_lane[rows, lane], self._prev_steering)
        lane_terms = gate_reward_terms(
            snap,
            events,
            lane,
            lane != self._prev_lane,
            self.cfg.safety_threshold,
            self.track,
            self.cfg.lane_rewards,
            self.cfg.scenario.cav.v_max,
        )
        terms.update({k: lane_terms[k] for k in LANE_CHOICE_TERMS})
        return terms

    def remember(self, snap: Snapshot) -> None:
        self._prev_lane[:] = current_lanes(snap)
        self._prev_s_on_lane[:] = snap.s_on_lane[: self.n_agents]
        self._prev_steering[:] = snap.steering
