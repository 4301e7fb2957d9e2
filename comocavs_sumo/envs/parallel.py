"""A PettingZoo ``ParallelEnv`` over one co-simulation: every CAV is an agent (``"cav_0"``, ``"cav_1"``, ...).

It is the second thin adapter of :class:`~comocavs_sumo.envs.multi_agent.MultiAgentCoSimEnv` (the
first is the SB3 :class:`~comocavs_sumo.envs.vec_env.CoSimVecEnv`): the multi-agent step is the same
code, so the same seed and actions give the same observations and rewards through both.

The agent life cycle in PettingZoo's terms:

- An episode starts with :meth:`CoSimParallelEnv.reset` (a new scenario) and ends after the env's
  ``max_steps`` simulation steps, or earlier at its ``resample_every`` re-draw. Then every agent is
  *truncated* and ``agents`` is empty until the next reset.
- A CAV that collides or leaves the road is **kept alive with a penalty**: its reward carries the
  collision or departure term, it is re-spawned at a free place as in training and evaluation,
  and its info says ``"respawned": True``; its ``"terminal_observation"`` is the observation before
  the re-spawn. It is never *terminated*, because PettingZoo forbids reviving an agent under its
  name and the CAV keeps driving. A learner that wants the SB3 semantics (a terminal
  transition) reads ``respawned``.

Every info, at reset and at every step, has the same flat keys (:data:`INFO_KEYS`, then one
``"reward_terms/<term>"`` float per reward term), because TorchRL and others build their info
specs from the reset infos and cannot hold a nested dict. An agent is named ``cav_<n>`` (the
``name_<n>`` form by which TorchRL puts agents into one group); the simulation's own vehicle ids
(traces, FCD) stay ``cav<n>``.

An env can be copied (pickle, ``copy.deepcopy``; SuperSuit's vector envs do it): a copy is a
fresh env of the same factory and config, in whatever process it lands, whose unseeded resets
follow a scenario stream of its own (:func:`copy_seed`); ``reset(seed=s)`` gives scenario ``s`` in
every copy.

The first env of a process runs its simulation here, any further live one in a worker process
(:mod:`comocavs_sumo.envs.hosting`; the documentation's Environments page has the measured cost).
"""

from __future__ import annotations

import copy
import multiprocessing as mp
import zlib
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.envs.hosting import SimulationHost
from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND, MultiAgentCoSimEnv
from comocavs_sumo.envs.rendering import RENDER_MODES, RingRenderer, check_render_mode, colliding_vehicles
from comocavs_sumo.envs.vec_env import EnvFactory
from comocavs_sumo.sim.snapshot import Snapshot

STATE_FIELDS = ("present", "x", "y", "cos_heading", "sin_heading", "speed_over_v_max", "lane")
"""Per vehicle in :meth:`CoSimParallelEnv.state`: CAVs first, then slow vehicles (padded to the most the traffic
can draw, ``present`` 0 for a missing one)."""


INFO_KEYS = ("respawned", "terminal_observation")
"""The keys of every agent's info besides its ``"reward_terms/<term>"`` floats."""

REWARD_TERM_KEY = "reward_terms/{}"
"""An info key of one weighted reward term (the same name as the training curves' columns)."""

COPY_SEED_SPACE = 2**29
"""Copies' scenario seeds are drawn below this (room for SUMO's 32-bit seeds after 1,000 episodes' strides)."""


def agent_names(n_agents: int) -> list[str]:
    return [f"cav_{i}" for i in range(n_agents)]


def copy_seed(seed: int, lineage: tuple[int, ...]) -> int:
    """The scenario seed of a copy of an env seeded ``seed``: one of numpy's independent seed streams, keyed by the
    copy's lineage (which copy of which copy), so that copies draw distinct scenarios, reproducibly."""
    if not lineage:
        return seed
    state = np.random.SeedSequence(seed, spawn_key=lineage).generate_state(1, np.uint32)
    return int(state[0]) % COPY_SEED_SPACE


def _process_key() -> int:
    """This process's place in its program's process tree (multiprocessing names children in creation order), so
    that copies made in forked children of one parent differ."""
    return zlib.crc32(mp.current_process().name.encode())


@dataclass(frozen=True)
class ParallelReply:
    """What the simulation host sends back for one step (few arrays, cheap to pickle)."""

    observations: np.ndarray
    rewards: np.ndarray
    respawned: np.ndarray
    """(n_agents,) bool: collided or left the road this step, and re-spawned."""
    terminal_observations: np.ndarray
    """(n_agents, obs size): the observations before any re-spawn or re-draw of this step."""
    terms: np.ndarray
    """(len(reward_term_names), n_agents): the weighted reward terms, in the env class's ``reward_term_names`` order."""
    episode_over: bool
    colliding: np.ndarray
    """Vehicles in a collision onset or road departure this step (drawn red by ``render``)."""


def _max_vehicles(env: MultiAgentCoSimEnv) -> int:
    n_slow = env.traffic.n_slow[1] if env.traffic.n_slow is not None else env.scenario.n_slow
    return env.scenario.n_cavs + n_slow  # the agents and any background CAVs


def _host_reset(env: MultiAgentCoSimEnv, seed: int | None) -> np.ndarray:
    return env.reset(seed)


def _host_step(env: MultiAgentCoSimEnv, actions: np.ndarray) -> ParallelReply:
    out = env.step(actions)
    names = env.reward_term_names
    terms = np.stack([out.terms[name] for name in names]) if names else np.zeros((0, env.n_agents))
    over = env.sim_steps == 0 or env.sim_steps >= env.max_steps  # sim_steps 0: the step ended in a re-draw
    return ParallelReply(
        out.observations,
        out.rewards,
        out.terminated.copy(),
        out.terminal_observations,
        terms,
        over,
        colliding_vehicles(out.events),
    )


def _host_state(env: MultiAgentCoSimEnv, size: int) -> np.ndarray:
    if env.snapshot is None:
        raise ComocavsError("state() before reset(): there is no state yet")
    return global_state(env.snapshot, env.scenario.cav.v_max, size)


def _host_frame(env: MultiAgentCoSimEnv, _: Any) -> tuple[Snapshot | None, np.ndarray | None]:
    return (None, None) if env.snapshot is None else (env.snapshot, env.heading_lanes())


def global_state(snap: Snapshot, v_max: float, n_vehicles: int) -> np.ndarray:
    """The state of every vehicle (:data:`STATE_FIELDS`), flat, padded to ``n_vehicles``, for centralised critics."""
    n = snap.n_vehicles
    rows = np.zeros((n_vehicles, len(STATE_FIELDS)), dtype=np.float32)
    rows[:n, 0] = 1.0
    rows[:n, 1:3] = snap.xy
    rows[:n, 3] = np.cos(snap.heading)
    rows[:n, 4] = np.sin(snap.heading)
    rows[:n, 5] = snap.speed / v_max
    rows[:n, 6] = snap.lane
    return np.clip(rows.reshape(-1), -OBSERVATION_BOUND, OBSERVATION_BOUND)


class CoSimParallelEnv(ParallelEnv):
    """Every CAV of one co-simulation as a PettingZoo agent (see the module docstring).

    ``factory`` builds the multi-agent env from its seed (picklable: it may run in a worker
    process); ``comocavs_sumo.parallel_env(kind=...)`` passes the one of each policy kind.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": list(RENDER_MODES),
        "name": "comocavs_v0",
        "is_parallelizable": True,
    }

    def __init__(
        self,
        factory: EnvFactory,
        seed: int = 0,
        render_mode: str | None = None,
        in_process: bool | None = None,
        name: str = "comocavs",
        lineage: tuple[int, ...] = (),
    ) -> None:
        check_render_mode(render_mode)
        self.closed = True  # until the host is up
        self.render_mode = render_mode
        self.name = name
        self._recipe = {"factory": factory, "seed": seed, "render_mode": render_mode, "name": name}
        self._in_process_request = in_process
        self._lineage = lineage
        self._copies = 0
        self._host = SimulationHost(factory, copy_seed(seed, lineage), in_process)
        self.in_process = self._host.in_process
        self.closed = False
        self.n_agents = self._host.n_agents
        self.possible_agents = agent_names(self.n_agents)
        self.agents: list[str] = []
        obs_space, act_space = self._host.observation_space, self._host.action_space
        self._observation_spaces = {a: copy.deepcopy(obs_space) for a in self.possible_agents}
        self._action_spaces = {a: copy.deepcopy(act_space) for a in self.possible_agents}
        track, v_max, self._state_vehicles, term_names = self._host.call(_describe)
        self.state_space = gym.spaces.Box(
            -OBSERVATION_BOUND, OBSERVATION_BOUND, (self._state_vehicles * len(STATE_FIELDS),), np.float32
        )
        self._v_max = v_max
        self._term_keys = tuple(REWARD_TERM_KEY.format(t) for t in term_names)
        self._renderer = RingRenderer(track, name)
        self._colliding = np.zeros(0, dtype=int)
        self._collisions = 0

    # -- PettingZoo API ------------------------------------------------------------------------
    def observation_space(self, agent: str) -> gym.Space:
        return self._observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> gym.Space:
        return self._action_spaces[self._check_agent(agent)]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """A new scenario (seeded by ``seed``; without one, the next of this env's sequence); ``options`` are
        accepted and unused."""
        self._check_open()
        obs = self._host.call(_host_reset, None if seed is None else int(seed))
        self.agents = list(self.possible_agents)
        self._colliding = np.zeros(0, dtype=int)
        self._collisions = 0
        zeros = dict.fromkeys(self._term_keys, 0.0)
        infos = {a: {"respawned": False, "terminal_observation": obs[i], **zeros} for i, a in enumerate(self.agents)}
        return self._per_agent(obs), infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One simulation step with every live agent's action; see the module docstring for re-spawns."""
        self._check_open()
        if not self.agents:
            raise ComocavsError("the episode is over (every agent was truncated); call reset() first")
        reply: ParallelReply = self._host.call(_host_step, self._actions_array(actions))
        self._colliding = reply.colliding
        self._collisions += int(reply.respawned.sum())
        over = reply.episode_over
        obs = reply.terminal_observations if over else reply.observations
        rewards = {a: float(r) for a, r in zip(self.possible_agents, reply.rewards.tolist(), strict=True)}
        terminations = dict.fromkeys(self.possible_agents, False)
        truncations = dict.fromkeys(self.possible_agents, over)
        rows = reply.terms.T.tolist() if self._term_keys else [[] for _ in self.possible_agents]
        infos: dict[str, dict[str, Any]] = {}
        for i, agent in enumerate(self.possible_agents):
            info: dict[str, Any] = {
                "respawned": bool(reply.respawned[i]),
                "terminal_observation": reply.terminal_observations[i],
            }
            info.update(zip(self._term_keys, rows[i], strict=True))
            infos[agent] = info
        if over:
            self.agents = []
        return self._per_agent(obs), rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Every vehicle's state (:data:`STATE_FIELDS`), for centralised critics; in :attr:`state_space`."""
        self._check_open()
        return self._host.call(_host_state, self._state_vehicles)

    def render(self) -> np.ndarray | None:
        """The ring from above (``render_mode="rgb_array"``): an (height, width, 3) uint8 array."""
        self._check_open()
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; make the env with render_mode='rgb_array'")
            return None
        snap, target = self._host.call(_host_frame)
        if snap is None:
            raise ComocavsError("render() before reset(): there is nothing to draw yet")
        return self._renderer.rgb(snap, target, self._colliding, self._collisions)

    def close(self) -> None:
        if self.closed:
            return
        self._host.close()
        self._renderer.close()
        self.closed = True
        self.agents = []

    # -- copies ------------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        """What a copy is made from (see the module docstring); each copy taken gets the next place in the lineage."""
        self._copies += 1
        in_process = False if self._in_process_request is False else None  # a copy takes the slot only if free
        lineage = (*self._lineage, _process_key(), self._copies)
        return {**self._recipe, "in_process": in_process, "lineage": lineage}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state)  # type: ignore[misc]

    # -- helpers -------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self.closed:
            raise ComocavsError("this env is closed")

    def _check_agent(self, agent: str) -> str:
        if agent not in self._observation_spaces:
            raise ComocavsError(f"unknown agent {agent!r}; allowed: cav_0 .. cav_{self.n_agents - 1}")
        return agent

    def _per_agent(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        return {a: rows[i] for i, a in enumerate(self.possible_agents)}

    def _actions_array(self, actions: dict[str, Any]) -> np.ndarray:
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self._action_spaces]
        if missing or unknown:
            raise ComocavsError(
                f"step() needs one action per live agent: missing {', '.join(missing) or 'none'}, "
                f"unknown {', '.join(map(str, unknown)) or 'none'}"
            )
        return np.stack([np.asarray(actions[a]) for a in self.possible_agents])


def _describe(env: MultiAgentCoSimEnv, _: Any) -> tuple[Any, float, int, tuple[str, ...]]:
    """(track, CAV top speed, most vehicles a scenario of this env can have, reward term names)."""
    return env.track, env.scenario.cav.v_max, _max_vehicles(env), env.reward_term_names
