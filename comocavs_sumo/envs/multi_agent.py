"""The episode logic shared by the multi-agent training environments (experts and gate).

Every CAV of one SUMO simulation is an agent. A CAV that collides or leaves the road ends its
episode (terminated) and is re-spawned at a free place; an episode is truncated after
``max_steps``; every ``resample_every`` steps the whole scenario is re-drawn (new seed), which
truncates every agent's episode; with :class:`TrafficRanges` set, each re-draw also draws its
traffic (how many slow vehicles, how fast). The last ``n_background`` CAVs may be background
traffic instead of agents: a controller drives them, and they are re-spawned like agents but
have no episodes. Subclasses say how actions become commands, what an agent observes and how it
is rewarded.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError, ConfigError
from comocavs_sumo.base.lanes import current_lanes
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.base import Controller
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.cosim import CoSimulation
from comocavs_sumo.sim.placement import check_capacity
from comocavs_sumo.sim.snapshot import Snapshot

OBSERVATION_BOUND = 10.0
"""Observations are clipped to +-this (they are normalised to about +-1)."""


@dataclass(frozen=True)
class TrafficRanges:
    """Traffic drawn anew with every scenario re-draw (YAML ``env.traffic``), so that a policy meets many
    densities and speeds instead of one; null keeps the scenario's own value.

    The number of CAVs stays fixed (they are the agents, one column each of the VecEnv).
    """

    n_slow: tuple[int, int] | None = None
    """Slow vehicles per scenario: an integer drawn from [low, high]."""
    slow_speed: tuple[float, float] | None = None
    """Two speeds drawn from [low, high] (m/s) become the scenario's slow.speed_min and speed_max, so a re-draw
    has slow vehicles of one speed or of a spread of speeds."""

    @property
    def enabled(self) -> bool:
        return self.n_slow is not None or self.slow_speed is not None

    def check(self, scenario: ScenarioConfig) -> None:
        """Raise ConfigError unless every draw gives a valid scenario."""
        if self.n_slow is not None:
            low, high = self.n_slow
            if not 0 <= low <= high:
                raise ConfigError(
                    f"traffic.n_slow = {list(self.n_slow)} is out of range; allowed: [low, high], 0 <= low <= high"
                )
        if self.slow_speed is not None:
            low, high = self.slow_speed
            if not 0.0 < low <= high < scenario.cav.v_max:
                raise ConfigError(
                    f"traffic.slow_speed = {list(self.slow_speed)} is out of range; allowed: [low, high] m/s, "
                    f"0 < low <= high < cav.v_max ({scenario.cav.v_max})"
                )

    def draw(self, scenario: ScenarioConfig, rng: np.random.Generator) -> ScenarioConfig:
        """``scenario`` with this re-draw's traffic."""
        changes: dict = {}
        if self.n_slow is not None:
            changes["n_slow"] = int(rng.integers(self.n_slow[0], self.n_slow[1] + 1))
        if self.slow_speed is not None:
            a, b = sorted(float(v) for v in rng.uniform(self.slow_speed[0], self.slow_speed[1], 2))
            changes["slow"] = dataclasses.replace(scenario.slow, speed_min=a, speed_max=b)
        return scenario.replace(**changes)


def check_episode_settings(
    env_name: str, max_steps: int, resample_every: int, n_cavs: int, safety_threshold: float | None = None
) -> None:
    """The checks every multi-agent env config shares (raise ConfigError naming the bad value)."""
    if safety_threshold is not None and safety_threshold <= 0:
        raise ConfigError(f"safety_threshold = {safety_threshold} is out of range; allowed: > 0 m")
    if max_steps < 1 or resample_every < 1:
        raise ConfigError("max_steps and resample_every must be integers >= 1")
    if n_cavs < 1:
        raise ConfigError(f"scenario.n_cavs = 0: the {env_name} environment needs at least one CAV (agent)")


@dataclass
class MultiAgentStep:
    """One step of all agents (arrays of shape (n_agents, ...))."""

    observations: np.ndarray
    """Next observations; for agents whose episode ended, the first observation of their new episode."""
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    terminal_observations: np.ndarray
    """Last observation of each agent's episode (meaningful where terminated | truncated)."""
    terms: dict[str, np.ndarray]
    """Weighted reward terms per agent."""
    snapshot: Snapshot
    events: CollisionEvents


class MultiAgentCoSimEnv(ABC):
    """All CAVs of one simulation as agents of one shared policy (see module docstring)."""

    render_mode = None
    reward_term_names: ClassVar[tuple[str, ...]] = ()
    """The keys of :meth:`reward_terms`, in its order (a subclass names its own)."""

    def __init__(
        self,
        scenario: ScenarioConfig,
        max_steps: int,
        resample_every: int,
        seed: int = 0,
        net_dir: Path = SUMO_NET_DIR,
        map_path: Path = MAP_PATH,
        traffic: TrafficRanges | None = None,
        n_background: int = 0,
    ) -> None:
        if not 0 <= n_background < scenario.n_cavs:
            raise ConfigError(f"n_background = {n_background} is out of range; allowed: 0 <= n_background < n_cavs")
        self.scenario = scenario
        self.max_steps = max_steps
        self.resample_every = resample_every
        self.traffic = traffic or TrafficRanges()
        self.traffic.check(scenario)
        self._net_dir = net_dir
        self.sim = CoSimulation(scenario, net_dir=net_dir, map_path=map_path)
        self.track = self.sim.track
        if self.traffic.n_slow is not None:  # the densest draw must fit on the ring
            check_capacity(self.track, scenario.replace(n_slow=self.traffic.n_slow[1]))
        self.n_agents = scenario.n_cavs - n_background
        """Agents are CAVs ``0..n_agents-1``; the CAVs after them are background traffic."""
        self.n_background = n_background
        self.background: Controller | None = None
        """Drives the background CAVs (set by a subclass that has them); its commands for the agents are unused."""
        self._seed = int(seed)
        self._episode = 0
        self.agent_steps = np.zeros(self.n_agents, dtype=int)
        self.sim_steps = 0
        self.snapshot: Snapshot | None = None
        self.observations = np.zeros((self.n_agents, 0), dtype=np.float32)
        """The agents' current observations (what the next action answers): set by every reset and step."""
        self.episode_starts = np.ones(self.n_agents, dtype=bool)
        """Agents whose current observation is the first of an episode (PPO's ``episode_starts``)."""

    # -- what subclasses define ------------------------------------------------------------------
    @abstractmethod
    def observe(self, snap: Snapshot) -> np.ndarray:
        """Observations (n_agents, size) of ``snap``."""

    @abstractmethod
    def commands(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(speed, steering) of every CAV for this step's actions."""

    @abstractmethod
    def reward_terms(self, snap: Snapshot, events: CollisionEvents) -> dict[str, np.ndarray]:
        """Weighted reward terms per agent after a step (their sum is the reward)."""

    def remember(self, snap: Snapshot) -> None:  # noqa: B027 (optional hook)
        """Keep what the next step's rewards compare against (called after every reset, step and re-spawn)."""

    def on_new_episodes(self, agents: np.ndarray, snap: Snapshot) -> None:  # noqa: B027 (optional hook)
        """Agents ``agents`` start new episodes in ``snap`` (after a reset or a re-spawn)."""

    def action_choices(self) -> np.ndarray:
        """(n_agents, n_actions): which discrete actions of the next step are open to each agent (training with
        ``ppo.mask_vetoed``); only an env with discrete actions and a shield has them."""
        raise ComocavsError(f"{type(self).__name__} has no action choices to mask: its actions are not lanes")

    def heading_lanes(self) -> np.ndarray:
        """The lane each CAV heads for (what ``render`` draws): the lane it is in, unless the env keeps target lanes."""
        return current_lanes(self.snapshot)

    # -- API -------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start a new scenario (seeded); every agent starts a new episode."""
        if seed is not None:
            self._seed, self._episode = int(seed), 0
        scenario_seed = self._seed + 1_000_003 * self._episode
        if self.traffic.enabled:
            drawn = self.traffic.draw(self.scenario, np.random.default_rng([scenario_seed, 14]))
            if drawn != self.sim.cfg:  # a new simulation for the new traffic (one SUMO at a time: close first)
                self.sim.close()
                self.sim = CoSimulation(drawn, net_dir=self._net_dir, track=self.track)
        snap = self.sim.reset(scenario_seed)
        self._episode += 1
        self.agent_steps[:] = 0
        self.sim_steps = 0
        self.snapshot = snap
        if self.background is not None:
            self.background.reset(snap)
        self.on_new_episodes(np.arange(self.n_agents), snap)
        self.remember(snap)
        self.observations = self.observe(snap)
        self.episode_starts = np.ones(self.n_agents, dtype=bool)
        return self.observations

    def step(self, actions: np.ndarray) -> MultiAgentStep:
        """Apply one action per agent; ended episodes restart at once (re-spawn or a new scenario)."""
        speed, steering = self.commands(actions)
        if self.background is not None:
            cmd = self.background.act(self.snapshot)
            speed = np.concatenate([speed, cmd.speed[self.n_agents :]])
            steering = np.concatenate([steering, cmd.steering[self.n_agents :]])
        return self.step_commands(speed, steering)

    def step_commands(self, speed: np.ndarray, steering: np.ndarray) -> MultiAgentStep:
        """Move every CAV (agents and background) with these commands, shape (n_cavs,)."""
        result = self.sim.step(speed, steering)
        snap, events = result.snapshot, result.events
        self.sim_steps += 1
        self.agent_steps += 1
        terms = self.reward_terms(snap, events)
        rewards = np.sum(list(terms.values()), axis=0)
        involved = events.involved_cavs()
        terminated = np.zeros(self.n_agents, dtype=bool)
        terminated[involved[involved < self.n_agents]] = True
        obs = self.observe(snap)
        terminal = obs.copy()
        if self.sim_steps >= self.resample_every:
            truncated = ~terminated
            obs = self.reset()
        else:
            truncated = (self.agent_steps >= self.max_steps) & ~terminated
            done = np.flatnonzero(terminated | truncated)
            background_hit = involved[involved >= self.n_agents]
            if len(done) or len(background_hit):
                snap = self.sim.respawn(np.concatenate([done, background_hit]))
                self.agent_steps[done] = 0
                if self.background is not None and len(background_hit):
                    self.background.on_respawn(background_hit, snap)
                self.on_new_episodes(done, snap)
                obs = self.observe(snap)
            self.snapshot = snap
            self.remember(snap)
        self.observations = obs
        self.episode_starts = terminated | truncated
        return MultiAgentStep(obs, rewards.astype(np.float32), terminated, truncated, terminal, terms, snap, events)

    def close(self) -> None:
        self.sim.close()
