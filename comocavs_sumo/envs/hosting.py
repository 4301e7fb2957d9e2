"""Where an env's one simulation runs: in this process while libsumo is free here, else in a worker process.

libsumo holds one simulation per process, but users of gymnasium and PettingZoo make several
envs in one process (``parallel_seed_test`` makes two at once, ``gym.make_vec`` makes many). A
:class:`SimulationHost` runs the first live simulation of a process here and any further one in
a worker process of the VecEnv's machinery (:class:`~comocavs_sumo.envs.vec_env.CoSimVecEnv`).
Every request is a picklable function of the hosted env, run where the simulation is.
"""

from __future__ import annotations

import weakref
from typing import Any

from comocavs_sumo.envs.vec_env import CoSimVecEnv, EnvFactory, EnvFunction
from comocavs_sumo.sim.sumo_sim import libsumo_in_use

_IN_PROCESS: weakref.ref[SimulationHost] | None = None
"""The host of this process whose simulation runs in this process, if any."""


def in_process_free() -> bool:
    """Whether a new host may run its simulation in this process (no live one here)."""
    owner = _IN_PROCESS() if _IN_PROCESS is not None else None
    return (owner is None or owner.closed) and not libsumo_in_use()


class SimulationHost:
    """One hosted env (see the module docstring). ``in_process``: None chooses (here if free), True forces this
    process (a second live simulation is then refused with libsumo's guard error), False forces a worker."""

    def __init__(self, factory: EnvFactory, seed: int = 0, in_process: bool | None = None) -> None:
        global _IN_PROCESS
        self.closed = True
        self.in_process = in_process_free() if in_process is None else bool(in_process)
        self._vec = CoSimVecEnv(factory, n_workers=0 if self.in_process else 1, seed=seed)
        self.closed = False
        if self.in_process:
            _IN_PROCESS = weakref.ref(self)
        self.observation_space = self._vec.observation_space
        self.action_space = self._vec.action_space
        self.n_agents = self._vec.n_agents

    def call(self, function: EnvFunction, argument: Any = None) -> Any:
        """``function(env, argument)`` where the simulation runs."""
        return self._vec.call(function, [argument])[0]

    def close(self) -> None:
        if not self.closed:
            self._vec.close()
            self.closed = True
