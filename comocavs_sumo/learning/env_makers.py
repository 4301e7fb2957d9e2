"""Every env kind as users of PettingZoo and gymnasium make it: :func:`parallel_env` and the entry point of the
``comocavs/*`` ids (registered by name in the package's ``__init__``, as highway-env does).

Both take the kind's env config from ``config`` (a training YAML, a dict of env keys, an env
config object, or None for ``training/configs/<kind>.yaml``) with keyword overrides of its keys;
see :func:`comocavs_sumo.learning.kinds.env_config`. A gate env drives its lane choices with the
shipped experts.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.base import Controller
from comocavs_sumo.control.rule import RuleController
from comocavs_sumo.envs.multi_agent import MultiAgentCoSimEnv
from comocavs_sumo.envs.parallel import CoSimParallelEnv
from comocavs_sumo.envs.single_agent import SingleAgentCoSimEnv, SingleAgentDriving
from comocavs_sumo.learning.controllers import CdgmpController
from comocavs_sumo.learning.kinds import PolicyEnvFactory, env_config

OTHER_DRIVERS: dict[str, type[Controller]] = {"rule": RuleController, "cdgmp": CdgmpController}
"""Who drives the other CAVs of a single-agent view: the rule driver, or CDGMP with the shipped gate."""


def parallel_env(
    kind: str = "expert",
    config: Any = None,
    *,
    seed: int = 0,
    render_mode: str | None = None,
    in_process: bool | None = None,
    **overrides: Any,
) -> CoSimParallelEnv:
    """A PettingZoo ``ParallelEnv`` of kind ``kind`` ("expert", "gate" or "monolithic") over one simulation; every
    CAV is an agent (see :mod:`comocavs_sumo.envs.parallel` for the agent life cycle)."""
    cfg = env_config(kind, config, **overrides)
    return CoSimParallelEnv(PolicyEnvFactory(kind, cfg), seed, render_mode, in_process, name=f"comocavs_{kind}")


@dataclass(frozen=True)
class SingleAgentFactory:
    """Picklable recipe for a :class:`SingleAgentDriving` of kind ``kind`` (built where its simulation runs)."""

    kind: str
    config: Any
    others: str
    net_dir: Path = SUMO_NET_DIR
    map_path: Path = MAP_PATH

    def __call__(self, seed: int) -> SingleAgentDriving:
        env: MultiAgentCoSimEnv = PolicyEnvFactory(self.kind, self.config, self.net_dir, self.map_path)(seed)
        try:
            return SingleAgentDriving(env, OTHER_DRIVERS[self.others](env.track, env.scenario))
        except Exception:
            env.close()
            raise


def make_single_agent_env(
    kind: str,
    config: Any = None,
    others: str = "rule",
    render_mode: str | None = None,
    in_process: bool | None = None,
    **overrides: Any,
) -> SingleAgentCoSimEnv:
    """The gymnasium view of kind ``kind``: CAV 0 follows the actions, ``others`` ("rule" or "cdgmp") drives the
    rest (the entry point of ``comocavs/Expert-v0``, ``Gate-v0`` and ``Monolithic-v0``)."""
    if others not in OTHER_DRIVERS:
        raise ConfigError(f"others = {others!r} is not a driver; allowed: {', '.join(OTHER_DRIVERS)}")
    cfg = env_config(kind, config, **overrides)
    title = f"comocavs {kind} (CAV 0 learns, {others} drives the others)"
    return SingleAgentCoSimEnv(SingleAgentFactory(kind, cfg, others), render_mode, in_process, title)
