"""comocavs-sumo: CoMoCAVs / CDGMP lane-change decisions and motion control on a SUMO co-simulation.

Public units are lab metres, seconds and radians; public lane numbers follow the paper
(0 = left/outer lane, 1 = right/inner lane). See :mod:`comocavs_sumo.base.units` and
:mod:`comocavs_sumo.base.lanes` for the only places where SUMO's conventions appear.

Importing the package registers the gymnasium ids of :data:`ENV_IDS` (by entry-point name, so
nothing heavy loads until ``gym.make``); :func:`parallel_env` makes the PettingZoo env.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym

__version__ = "0.1.0"

ENV_MAKERS = "comocavs_sumo.learning.env_makers"
"""The module that makes every env (named here, imported on first use)."""

ENV_IDS = {"comocavs/Expert-v0": "expert", "comocavs/Gate-v0": "gate", "comocavs/Monolithic-v0": "monolithic"}
"""The single-agent gymnasium ids and their policy kind: CAV 0 learns, the rule driver (or ``others="cdgmp"``)
drives the other CAVs; ``gym.make`` keyword arguments override env config keys."""

for _env_id, _kind in ENV_IDS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point=f"{ENV_MAKERS}:make_single_agent_env", kwargs={"kind": _kind})


def parallel_env(kind: str = "expert", config: Any = None, **kwargs: Any) -> Any:
    """A PettingZoo ``ParallelEnv`` of ``kind`` ("expert", "gate" or "monolithic"), every CAV an agent; see
    :func:`comocavs_sumo.learning.env_makers.parallel_env` (seed, render_mode, in_process, config overrides)."""
    return importlib.import_module(ENV_MAKERS).parallel_env(kind, config, **kwargs)


__all__ = ["ENV_IDS", "parallel_env"]
