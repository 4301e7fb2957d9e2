"""SB3 VecEnv over multi-agent co-simulations: each sub-environment is one CAV of one simulation.

libsumo holds one simulation per process, so each simulation lives in its own worker process
(``n_workers`` of them); ``n_workers=0`` runs a single simulation in this process (tests,
debugging). Agents' episodes end and restart independently inside their simulation, so the
VecEnv never resets a worker after the first reset.

``step`` is SB3's VecEnv API (one pipe round trip per step and worker). Training does not use
it: :meth:`CoSimVecEnv.call` runs a function on every worker's env at once, and
:mod:`comocavs_sumo.learning.rollouts` samples a whole rollout that way.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.envs.multi_agent import MultiAgentCoSimEnv

logger = logging.getLogger(__name__)

WORKER_SEED_STRIDE = 7919
"""Worker k's scenarios are seeded with seed + k * this (distinct, reproducible)."""


_FORKED = False
"""Whether this process was forked from a parent that imported this module (SuperSuit's and gymnasium's vector envs
fork their workers): the forkserver it inherited is its parent's, which it cannot use (``os.waitpid`` fails)."""


def _note_fork() -> None:
    global _FORKED
    _FORKED = True


os.register_at_fork(after_in_child=_note_fork)


def worker_context(start_method: str) -> Any:
    """The multiprocessing context of new worker processes: ``start_method``, but "spawn" in place of a forkserver
    that a forked process cannot reach (spawn re-imports the main module, as a forkserver does once)."""
    return mp.get_context("spawn" if start_method == "forkserver" and _FORKED else start_method)


EnvFactory = Callable[[int], MultiAgentCoSimEnv]
"""Builds one simulation's multi-agent env from its seed; picklable, since it is called inside the worker process
(:class:`comocavs_sumo.learning.kinds.PolicyEnvFactory` is the project's)."""

EnvFunction = Callable[[MultiAgentCoSimEnv, Any], Any]
"""A picklable function that :meth:`CoSimVecEnv.call` runs on each worker's env (with that worker's argument)."""

EVENT_TERMS = {"collisions": "agent_collision", "departures": "road_boundary_collision"}
"""The reward terms whose negative values count the events of the training statistics."""


@dataclass(frozen=True)
class StepReply:
    """What a worker sends back for one step of its simulation: few arrays, so that the pipe and pickling stay cheap.

    Terminal observations travel only for the agents whose episode ended (``ended``).
    """

    observations: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    ended: np.ndarray
    """Indices of the agents whose episode ended this step."""
    terminal_observations: np.ndarray
    """(len(ended), obs size): their last observations."""
    term_names: tuple[str, ...]
    terms: np.ndarray
    """(len(term_names), n_agents): the weighted reward terms."""

    @classmethod
    def of(cls, out: Any) -> StepReply:
        ended = np.flatnonzero(out.terminated | out.truncated)
        names = tuple(out.terms)
        terms = np.stack([out.terms[name] for name in names]) if names else np.zeros((0, len(out.rewards)))
        return cls(
            out.observations,
            out.rewards,
            out.terminated,
            out.truncated,
            ended,
            out.terminal_observations[ended],
            names,
            terms,
        )

    @classmethod
    def restarted(cls, observations: np.ndarray) -> StepReply:
        """The reply standing in for a worker that died: every agent's episode ends (truncated) where its fresh
        simulation starts."""
        n = len(observations)
        return cls(
            observations,
            np.zeros(n, np.float32),
            np.zeros(n, bool),
            np.ones(n, bool),
            np.arange(n),
            observations,
            (),
            np.zeros((0, n)),
        )


def _handle(env: Any, cmd: str, data: Any) -> Any:
    """Answer one request of the worker protocol (the same in a worker process and in-process)."""
    if cmd == "step":
        return StepReply.of(env.step(data))
    if cmd == "reset":
        return env.reset(data)
    if cmd == "spaces":
        return env.observation_space, env.action_space, env.n_agents
    if cmd == "get_attr":
        return getattr(env, data)
    if cmd == "call":
        function, argument = data
        return function(env, argument)
    if cmd == "close":
        env.close()
        return None
    raise ComocavsError(f"unknown worker command {cmd!r}")


def _worker(remote, parent_remote, factory: EnvFactory, seed: int) -> None:
    parent_remote.close()
    torch.set_num_threads(1)  # one simulation per core: torch's own threads would spin against the other workers
    env = None
    try:
        env = factory(seed)
        while True:
            cmd, data = remote.recv()
            reply = _handle(env, cmd, data)
            remote.send(("ok", reply))
            if cmd == "close":
                env = None
                break
    except (EOFError, KeyboardInterrupt):
        pass
    except Exception as exc:  # report to the parent instead of dying silently
        try:
            remote.send(("error", f"{type(exc).__name__}: {exc}"))
        except (BrokenPipeError, OSError):
            pass
    finally:
        if env is not None:
            env.close()
        remote.close()


class _InProcess:
    """The worker protocol answered in this process (n_workers = 0)."""

    def __init__(self, factory: EnvFactory, seed: int) -> None:
        self.env = factory(seed)
        self._reply: tuple[str, Any] | None = None

    def send(self, msg: tuple[str, Any]) -> None:
        cmd, data = msg
        self._reply = ("ok", _handle(self.env, cmd, data))

    def recv(self) -> tuple[str, Any]:
        reply, self._reply = self._reply, None
        return reply

    def close(self) -> None:
        pass


class CoSimVecEnv(VecEnv):
    """``n_workers`` simulations x ``n_agents`` CAVs each = ``num_envs`` sub-environments (see module docstring)."""

    def __init__(
        self, factory: EnvFactory, n_workers: int = 1, seed: int = 0, start_method: str = "forkserver"
    ) -> None:
        if n_workers < 0:
            raise ComocavsError(
                f"n_workers = {n_workers} is out of range; allowed: 0 (in this process) or more worker processes"
            )
        self.factory = factory
        self.closed = False
        self.n_workers = n_workers
        self._seed = int(seed)
        self._remotes: list[Any] = []
        self._processes: list[mp.Process] = []
        if n_workers == 0:
            self._remotes = [_InProcess(factory, self._seed)]
        else:
            self._ctx = worker_context(start_method)
            for k in range(n_workers):
                remote, proc = self._spawn(self._worker_seed(k))
                self._remotes.append(remote)
                self._processes.append(proc)
        obs_space, act_space, n_agents = self._call_all("spaces")[0]
        self.n_agents = n_agents
        super().__init__(len(self._remotes) * n_agents, obs_space, act_space)
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=int)
        self._t0 = time.time()
        self.term_sums: dict[str, float] = {}
        self.term_steps = 0
        self.event_counts = {"collisions": 0, "departures": 0, "episodes": 0}
        self.restarts = 0
        """Worker processes replaced after they died or raised."""

    @property
    def n_simulations(self) -> int:
        """Simulations behind this VecEnv: one per worker, or the one in this process."""
        return len(self._remotes)

    def _worker_seed(self, k: int) -> int:
        return self._seed + k * WORKER_SEED_STRIDE

    def _spawn(self, seed: int) -> tuple[Any, mp.Process]:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_worker, args=(child, parent, self.factory, seed), daemon=True)
        proc.start()
        child.close()
        return parent, proc

    def _restart(self, k: int, reason: str) -> np.ndarray:
        """Replace worker ``k`` by a fresh simulation (new seed) and return its first observations."""
        self.restarts += 1
        logger.warning(
            "simulation worker %d failed (%s); restarting it with a fresh simulation (restart %d)",
            k,
            reason,
            self.restarts,
        )
        old = self._processes[k]
        if old.is_alive():
            old.terminate()
        old.join(timeout=10)
        self._remotes[k].close()
        seed = self._worker_seed(k) + 1_000_003 * self.restarts
        self._remotes[k], self._processes[k] = self._spawn(seed)
        self._remotes[k].send(("reset", seed))
        return self._receive(k)

    def _call_all(self, cmd: str, data: Sequence[Any] | None = None) -> list[Any]:
        for k, remote in enumerate(self._remotes):
            remote.send((cmd, None if data is None else data[k]))
        return [self._receive(k) for k in range(len(self._remotes))]

    def _receive(self, k: int) -> Any:
        try:
            status, payload = self._remotes[k].recv()
        except (EOFError, OSError):
            code = self._processes[k].exitcode if self._processes else None
            raise ComocavsError(f"simulation worker {k} died (exit code {code})") from None
        if status == "error":
            raise ComocavsError(f"simulation worker {k} failed: {payload}")
        return payload

    # -- VecEnv API -------------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        obs = self._call_all("reset", [self._worker_seed(k) for k in range(len(self._remotes))])
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return np.concatenate(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(len(self._remotes), self.n_agents, -1)
        for k, remote in enumerate(self._remotes):
            try:
                remote.send(("step", self._actions[k]))
            except (BrokenPipeError, OSError):
                pass  # a dead worker: step_wait notices and restarts it

    def step_wait(self) -> VecEnvStepReturn:
        parts: list[StepReply] = []
        for k in range(len(self._remotes)):
            try:
                parts.append(self._receive(k))
            except ComocavsError as exc:
                if not self._processes:  # in-process: nothing to restart
                    raise
                # The worker's agents end their episodes here (truncated) and restart in a fresh simulation.
                parts.append(StepReply.restarted(self._restart(k, str(exc))))
        obs = np.concatenate([p.observations for p in parts])
        rewards = np.concatenate([p.rewards for p in parts])
        terminated = np.concatenate([p.terminated for p in parts])
        truncated = np.concatenate([p.truncated for p in parts])
        dones = terminated | truncated
        # Per-agent reward breakdown (the weighted terms; their sum is the reward).
        infos: list[dict[str, Any]] = []
        for part in parts:
            rows = part.terms.T.tolist() if part.term_names else [[] for _ in range(self.n_agents)]
            infos += [
                {"reward_terms": dict(zip(part.term_names, row, strict=True))} if part.term_names else {}
                for row in rows
            ]
        episodes = dict(self.account(rewards[None], dones[None], [(p.term_names, p.terms[:, None]) for p in parts]))
        for k, part in enumerate(parts):
            for agent, terminal in zip(part.ended.tolist(), part.terminal_observations, strict=True):
                i = k * self.n_agents + agent
                infos[i] |= {
                    "terminal_observation": terminal,
                    "TimeLimit.truncated": bool(truncated[i]),
                    "episode": episodes[i],
                }
        return obs, rewards, dones, infos

    def account(
        self,
        rewards: np.ndarray,
        dones: np.ndarray,
        terms: Sequence[tuple[Sequence[str], np.ndarray]],
    ) -> list[tuple[int, dict[str, float]]]:
        """Book ``T`` steps of every sub-environment: episode returns and lengths, reward-term sums and event counts.

        ``rewards`` and ``dones`` are (T, num_envs); ``terms`` has one (names, (len(names), T, n_agents) weighted
        terms) per worker. Returns (sub-environment, SB3 ``episode`` info {"r", "l", "t"}) for every episode that
        ended in these steps, in order.
        """
        episodes: list[tuple[int, dict[str, float]]] = []
        for t in range(len(rewards)):
            self._returns += rewards[t]
            self._lengths += 1
            for i in np.flatnonzero(dones[t]).tolist():
                info = {"r": float(self._returns[i]), "l": int(self._lengths[i]), "t": round(time.time() - self._t0, 6)}
                episodes.append((i, info))
                self._returns[i], self._lengths[i] = 0.0, 0
        self.term_steps += rewards.size
        for names, values in terms:
            if not names:  # a restarted worker's stand-in reply
                continue
            for name, total in zip(names, values.reshape(len(names), -1).sum(axis=1).tolist(), strict=True):
                self.term_sums[name] = self.term_sums.get(name, 0.0) + total
            for event, term in EVENT_TERMS.items():
                if term in names:
                    self.event_counts[event] += int((values[list(names).index(term)] < 0).sum())
        self.event_counts["episodes"] += int(dones.sum())
        return episodes

    def call(self, function: EnvFunction, arguments: Sequence[Any]) -> list[Any]:
        """``function(env, arguments[k])`` in every worker k, at once; a worker that dies or raises is replaced by a
        fresh simulation (as in :meth:`step_wait`) and asked again."""
        for k, remote in enumerate(self._remotes):
            try:
                remote.send(("call", (function, arguments[k])))
            except (BrokenPipeError, OSError):
                pass  # a dead worker: noticed below
        results = []
        for k in range(len(self._remotes)):
            try:
                results.append(self._receive(k))
            except ComocavsError as exc:
                if not self._processes:
                    raise
                self._restart(k, str(exc))
                self._remotes[k].send(("call", (function, arguments[k])))
                results.append(self._receive(k))
        return results

    def pop_statistics(self) -> dict[str, float]:
        """Mean reward terms per transition and event rates since the last call (for TensorBoard)."""
        steps = max(self.term_steps, 1)
        out = {f"reward_terms/{k}": v / steps for k, v in self.term_sums.items()}
        out["rates/collisions_per_1k_steps"] = 1e3 * self.event_counts["collisions"] / steps
        out["rates/departures_per_1k_steps"] = 1e3 * self.event_counts["departures"] / steps
        out["workers/restarts"] = float(self.restarts)
        self.term_sums = {}
        self.term_steps = 0
        self.event_counts = {k: 0 for k in self.event_counts}
        return out

    def close(self) -> None:
        if self.closed:
            return
        for k, remote in enumerate(self._remotes):
            try:
                remote.send(("close", None))
                remote.recv()
            except (BrokenPipeError, EOFError, OSError):
                pass
            remote.close()
            if self._processes:
                self._processes[k].join(timeout=10)
                if self._processes[k].is_alive():
                    self._processes[k].terminate()
        self.closed = True

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        values = self._call_all("get_attr", [attr_name] * len(self._remotes))
        per_env = [values[i // self.n_agents] for i in range(self.num_envs)]
        return [per_env[i] for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise ComocavsError("CoSimVecEnv sub-environments share one simulation per worker; set_attr is not supported")

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        raise ComocavsError("CoSimVecEnv does not forward env_method calls")

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is not None:
            self._seed = int(seed)
        return [self._worker_seed(k) for k in range(len(self._remotes)) for _ in range(self.n_agents)]
