"""The high-level (gate) training environment: every CAV chooses its target lane at every step.

The chosen lane sets the CAV's reference path to that lane's centre line; the frozen expert of
that lane turns the low-level observation into the step's speed and steering. Each expert runs
once per step over the batch of CAVs that chose its lane, without gradients. The safety shield
(:mod:`comocavs_sumo.control.shield`, on unless ``shield.enabled: false``) checks lane changes and caps
speeds, in training as in evaluation. Episodes work as in :mod:`comocavs_sumo.envs.multi_agent`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError, ConfigError
from comocavs_sumo.base.lanes import LEFT_LANE, N_LANES, current_lanes
from comocavs_sumo.base.paths import DATA_ROOT, MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.shield import ShieldParams
from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND, MultiAgentCoSimEnv, TrafficRanges, check_episode_settings
from comocavs_sumo.envs.observations import GateObservationBuilder, GateObservationParams
from comocavs_sumo.envs.rewards import GATE_REWARD_TERMS, GateRewardWeights, gate_reward_terms
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.snapshot import Snapshot


@dataclass(frozen=True)
class GateEnvConfig:
    """Everything that defines the gate environment."""

    max_steps: int = 512
    resample_every: int = 2048
    safety_threshold: float = 1.0
    """A slower vehicle ahead in the target lane closer than this (m) makes the lane risky."""
    experts_dir: str = "training/checkpoints"
    """Folder with ``expert_lane0/model.zip`` and ``expert_lane1/model.zip`` (relative paths are from the repository
    root), or with ``expert_lane<L>/seed<S>/model.zip`` (experts trained with several seeds; see ``experts_seed``)."""
    experts_seed: int | None = None
    """Which training seed's experts of ``experts_dir`` drive (None: its lane folders hold one expert each)."""
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    traffic: TrafficRanges = field(default_factory=TrafficRanges)
    """Traffic drawn with every scenario re-draw (off by default: the scenario's own)."""
    observation: GateObservationParams = field(default_factory=GateObservationParams)
    rewards: GateRewardWeights = field(default_factory=GateRewardWeights)
    shield: ShieldParams = field(default_factory=ShieldParams)

    def __post_init__(self) -> None:
        check_episode_settings("gate", self.max_steps, self.resample_every, self.scenario.n_cavs, self.safety_threshold)
        if self.experts_seed is not None and (isinstance(self.experts_seed, bool) or self.experts_seed < 0):
            raise ConfigError(f"env.experts_seed = {self.experts_seed!r} is out of range; allowed: >= 0, or null")

    def experts_path(self) -> Path:
        path = Path(self.experts_dir)
        return path if path.is_absolute() else DATA_ROOT / path

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class LaneDriver(Protocol):
    """Turns the gate's lane choices into commands (:class:`comocavs_sumo.learning.policies.ExpertDriver`: shield
    and experts)."""

    def drive(
        self, snap: Snapshot, current: np.ndarray, chosen: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(target lane, speed, steering) of every CAV, given its current target lane and the gate's choice."""
        ...

    def open_lanes(self, snap: Snapshot, current: np.ndarray) -> np.ndarray:
        """(n_cavs, N_LANES): which choices :meth:`drive` would carry out (the others it vetoes)."""
        ...


class MultiAgentGateEnv(MultiAgentCoSimEnv):
    """Every CAV of one simulation is an agent of the shared gate policy: Discrete(2) = target lane.

    ``make_driver`` builds, for the env's track, what carries the decisions out (the trained
    experts behind the shield); the policy kinds of :mod:`comocavs_sumo.learning.kinds` pass it.
    """

    reward_term_names = GATE_REWARD_TERMS

    def __init__(
        self,
        cfg: GateEnvConfig,
        make_driver: Callable[[RingTrack], LaneDriver],
        seed: int = 0,
        net_dir: Path = SUMO_NET_DIR,
        map_path: Path = MAP_PATH,
    ) -> None:
        super().__init__(cfg.scenario, cfg.max_steps, cfg.resample_every, seed, net_dir, map_path, cfg.traffic)
        self.cfg = cfg
        self.driver = make_driver(self.track)
        self.observer = GateObservationBuilder(self.track, cfg.scenario, cfg.observation)
        self.observation_space = gym.spaces.Box(
            -OBSERVATION_BOUND, OBSERVATION_BOUND, (self.observer.size,), np.float32
        )
        self.action_space = gym.spaces.Discrete(N_LANES)
        self.target_lane = np.full(self.n_agents, LEFT_LANE, dtype=int)
        self.changed = np.zeros(self.n_agents, dtype=bool)

    def heading_lanes(self) -> np.ndarray:
        return self.target_lane.copy()

    def observe(self, snap: Snapshot) -> np.ndarray:
        return np.clip(self.observer.build(snap, self.target_lane), -OBSERVATION_BOUND, OBSERVATION_BOUND)

    def on_new_episodes(self, agents: np.ndarray, snap: Snapshot) -> None:
        self.target_lane[agents] = current_lanes(snap)[agents]

    def action_choices(self) -> np.ndarray:
        """(n_agents, N_LANES): the lanes the next step would carry out, the current target lane always; a choice the
        shield would veto leaves the CAV where it heads, as choosing that lane does."""
        return self.driver.open_lanes(self.snapshot, self.target_lane)[: self.n_agents]

    def commands(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        chosen = np.asarray(actions).reshape(-1).astype(int)
        if chosen.shape != (self.n_agents,) or np.any((chosen < 0) | (chosen >= N_LANES)):
            raise ComocavsError(f"gate actions must be {self.n_agents} lanes in 0..{N_LANES - 1}, got {actions!r}")
        target, speed, steering = self.driver.drive(self.snapshot, self.target_lane, chosen)
        self.changed = target != self.target_lane
        self.target_lane = target
        return speed, steering

    def reward_terms(self, snap: Snapshot, events: CollisionEvents) -> dict[str, np.ndarray]:
        return gate_reward_terms(
            snap,
            events,
            self.target_lane,
            self.changed,
            self.cfg.safety_threshold,
            self.track,
            self.cfg.rewards,
            self.cfg.scenario.cav.v_max,
        )
