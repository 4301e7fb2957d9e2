"""The low-level (expert) training environment: every CAV of one SUMO simulation is an agent.

All CAVs share one policy and one fixed target lane (the expert's). Each agent has its own
episode: a CAV that collides or leaves the road ends its episode (terminated) and is re-spawned
at a free place with small offset and heading errors; an episode is truncated after
``max_steps``. Every ``resample_every`` steps the whole scenario is re-drawn (new seed), which
truncates every agent's episode.

With ``other_lane_cavs`` set, that many more CAVs drive the other lane as background traffic
(the ``rule`` driver, kept to that lane): without them every CAV near an agent was heading for
the agent's own lane, so the experts learned to slow for any vehicle beside them, which in CDGMP
is mostly traffic that stays where it is.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from comocavs_sumo.base.config import ScenarioConfig, SpawnParams, from_dict, load_yaml
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.lanes import LEFT_LANE, RIGHT_LANE
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.control.rule import RuleController
from comocavs_sumo.envs.actions import action_to_commands
from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND, MultiAgentCoSimEnv, TrafficRanges
from comocavs_sumo.envs.observations import ExpertObservationBuilder, ExpertObservationParams
from comocavs_sumo.envs.rewards import REWARD_TERMS, ExpertRewards, ExpertRewardWeights
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.snapshot import Snapshot


def _expert_scenario() -> ScenarioConfig:
    # Start errors small enough that a box at a lane centre stays on the road (0.0215 m margin per side).
    return ScenarioConfig(n_cavs=8, n_slow=2, spawn=SpawnParams(max_offset_error=0.012, max_heading_error=0.08))


@dataclass(frozen=True)
class ExpertEnvConfig:
    """Everything that defines the expert environment (YAML key ``env`` of training/configs/expert.yaml)."""

    lane: int = LEFT_LANE
    """The expert's target lane (paper numbering)."""
    max_steps: int = 512
    resample_every: int = 2048
    """Simulation steps between re-drawn scenarios (new seed for all vehicles)."""
    scenario: ScenarioConfig = field(default_factory=_expert_scenario)
    """``scenario.n_cavs`` are the agents (one VecEnv column each)."""
    other_lane_cavs: int = 0
    """More CAVs, not agents, that keep to the other lane (the ``rule`` driver): traffic beside the agents."""
    traffic: TrafficRanges = field(default_factory=TrafficRanges)
    """Traffic drawn with every scenario re-draw (off by default: the scenario's own)."""
    observation: ExpertObservationParams = field(default_factory=ExpertObservationParams)
    rewards: ExpertRewardWeights = field(default_factory=ExpertRewardWeights)

    def __post_init__(self) -> None:
        if self.lane not in (LEFT_LANE, RIGHT_LANE):
            raise ConfigError(
                f"lane = {self.lane!r} is not a lane; allowed: {LEFT_LANE} (left) or {RIGHT_LANE} (right)"
            )
        if self.max_steps < 1:
            raise ConfigError(f"max_steps = {self.max_steps} is out of range; allowed: an integer >= 1")
        if self.resample_every < 1:
            raise ConfigError(f"resample_every = {self.resample_every} is out of range; allowed: an integer >= 1")
        if self.scenario.n_cavs < 1:
            raise ConfigError("scenario.n_cavs = 0: the expert environment needs at least one CAV (agent)")
        if self.other_lane_cavs < 0:
            raise ConfigError(f"other_lane_cavs = {self.other_lane_cavs} is out of range; allowed: an integer >= 0")

    @property
    def simulated_scenario(self) -> ScenarioConfig:
        """The scenario SUMO runs: the agents, then the other-lane CAVs."""
        return self.scenario.replace(n_cavs=self.scenario.n_cavs + self.other_lane_cavs)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> ExpertEnvConfig:
        return dataclasses.replace(self, **changes)


def load_expert_env_config(path: Path | None, **overrides: Any) -> ExpertEnvConfig:
    """The ``env`` section of a YAML file (or the defaults), then overrides such as ``lane``."""
    data: dict[str, Any] = {}
    if path is not None:
        section = load_yaml(path).get("env") or {}
        if not isinstance(section, dict):
            raise ConfigError(f"env in {path} must be a mapping of keys to values, got {type(section).__name__}")
        data = dict(section)
    data.update({k: v for k, v in overrides.items() if v is not None})
    return from_dict(ExpertEnvConfig, data, prefix="env.")


class MultiAgentExpertEnv(MultiAgentCoSimEnv):
    """All CAVs of one simulation as agents of one shared expert policy (see module docstring)."""

    reward_term_names = REWARD_TERMS

    def __init__(
        self, cfg: ExpertEnvConfig, seed: int = 0, net_dir: Path = SUMO_NET_DIR, map_path: Path = MAP_PATH
    ) -> None:
        scenario = cfg.simulated_scenario
        super().__init__(
            scenario, cfg.max_steps, cfg.resample_every, seed, net_dir, map_path, cfg.traffic, cfg.other_lane_cavs
        )
        self.cfg = cfg
        other_lane = RIGHT_LANE if cfg.lane == LEFT_LANE else LEFT_LANE
        if cfg.other_lane_cavs:
            self.background = RuleController(self.track, scenario, ControllerOptions(lane=other_lane))
        self.observer = ExpertObservationBuilder(self.track, scenario, cfg.observation)
        self.rewards = ExpertRewards(self.track, scenario, cfg.rewards)
        self.observation_space = gym.spaces.Box(
            -OBSERVATION_BOUND, OBSERVATION_BOUND, (self.observer.size,), np.float32
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.target_lane = np.full(scenario.n_cavs, cfg.lane, dtype=int)
        """Every CAV's target lane: the expert's for the agents, the other lane for the background CAVs."""
        self.target_lane[self.n_agents :] = other_lane
        self._prev_target_s = np.zeros(scenario.n_cavs)
        self._prev_steering = np.zeros(scenario.n_cavs)

    def heading_lanes(self) -> np.ndarray:
        return self.target_lane.copy()

    def observe(self, snap: Snapshot) -> np.ndarray:
        obs = self.observer.build(snap, self.target_lane)[: self.n_agents]
        return np.clip(obs, -OBSERVATION_BOUND, OBSERVATION_BOUND)

    def commands(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return action_to_commands(actions, self.cfg.scenario.cav)

    def reward_terms(self, snap: Snapshot, events: CollisionEvents) -> dict[str, np.ndarray]:
        terms = self.rewards.terms(snap, events, self.target_lane, self._prev_target_s, self._prev_steering)
        return {name: values[: self.n_agents] for name, values in terms.items()}  # the agents' rows

    def remember(self, snap: Snapshot) -> None:
        rows = np.arange(len(self.target_lane))
        self._prev_target_s[:] = snap.s_on_lane[rows, self.target_lane]
        self._prev_steering[:] = snap.steering
