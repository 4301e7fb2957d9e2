"""The three kinds of trained policy in one table: expert, gate and monolithic.

Each kind names its training config, its environment, where its checkpoint goes by default and
what its checkpoint records; :func:`train` and :func:`load_config` work for every kind from this
table (as SB3's ``policy_aliases`` and this project's ``backbones.BACKBONES`` do for theirs).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from comocavs_sumo.base.config import deep_merge, from_dict, load_training_config
from comocavs_sumo.base.errors import ComocavsError, ConfigError
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR, TRAINED_OUT_DIR, TRAINING_CONFIG_DIR
from comocavs_sumo.base.signals import StopFlag
from comocavs_sumo.envs.expert_env import ExpertEnvConfig, MultiAgentExpertEnv
from comocavs_sumo.envs.gate_env import GateEnvConfig, MultiAgentGateEnv
from comocavs_sumo.envs.monolithic_env import MonolithicEnvConfig, MultiAgentMonolithicEnv
from comocavs_sumo.envs.multi_agent import MultiAgentCoSimEnv
from comocavs_sumo.learning.backbones import backbone_class
from comocavs_sumo.learning.checkpoints import EXPERT_KIND, GATE_KIND, MONOLITHIC_DIR, MONOLITHIC_KIND
from comocavs_sumo.learning.policies import ExpertDriver
from comocavs_sumo.learning.seeds import expert_dir, gate_dir
from comocavs_sumo.learning.training import (
    ADAM_KWARGS,
    ExpertTrainingConfig,
    GateTrainingConfig,
    MonolithicTrainingConfig,
    PolicyEvaluator,
    TrainingJob,
    TrainingReport,
    continuous_policy_kwargs,
    run_training,
)


def _gate_env(cfg: GateEnvConfig, seed: int, net_dir: Path, map_path: Path) -> MultiAgentGateEnv:
    """The gate env driving the experts and shield its config names."""
    return MultiAgentGateEnv(cfg, partial(ExpertDriver.for_gate, cfg, scenario=cfg.scenario), seed, net_dir, map_path)


def _gate_policy_kwargs(cfg: GateTrainingConfig) -> dict[str, Any]:
    return {
        "features_extractor_class": backbone_class(cfg.backbone),
        "features_extractor_kwargs": {"features_dim": cfg.features_dim},
        "net_arch": {"pi": list(cfg.ppo.net_arch), "vf": list(cfg.ppo.net_arch)},
        "optimizer_kwargs": dict(ADAM_KWARGS),
    }


@dataclass(frozen=True)
class PolicyKind:
    """One kind of trained policy (see the module docstring); the callables take the kind's training config."""

    name: str
    config_class: type
    env_config_class: type
    make_env: Callable[[Any, int, Path, Path], MultiAgentCoSimEnv]
    """(env config, seed, net dir, map path) -> the multi-agent env one worker runs."""
    checkpoint_dir: Callable[[Any], str]
    """Folder name of the trained policy under ``training/checkpoints/`` (or ``--out``'s parent)."""
    schema: Callable[[Any], dict[str, int]]
    metadata: Callable[[Any], dict[str, Any]]
    policy_kwargs: Callable[[Any], dict[str, Any]]
    title: Callable[[Any], str]


POLICY_KINDS: dict[str, PolicyKind] = {
    kind.name: kind
    for kind in (
        PolicyKind(
            name=EXPERT_KIND,
            config_class=ExpertTrainingConfig,
            env_config_class=ExpertEnvConfig,
            make_env=MultiAgentExpertEnv,
            checkpoint_dir=lambda cfg: expert_dir(cfg.env.lane),
            schema=lambda cfg: cfg.env.observation.schema().to_dict(),
            metadata=lambda cfg: {"lane": cfg.env.lane},
            policy_kwargs=lambda cfg: continuous_policy_kwargs(cfg.ppo),
            title=lambda cfg: f"expert for lane {cfg.env.lane}",
        ),
        PolicyKind(
            name=GATE_KIND,
            config_class=GateTrainingConfig,
            env_config_class=GateEnvConfig,
            make_env=_gate_env,
            checkpoint_dir=lambda cfg: gate_dir(cfg.backbone, cfg.env.safety_threshold),
            schema=lambda cfg: cfg.env.observation.schema().to_dict(),
            metadata=lambda cfg: {"backbone": cfg.backbone, "safety_threshold": cfg.env.safety_threshold},
            policy_kwargs=_gate_policy_kwargs,
            title=lambda cfg: f"gate ({cfg.backbone}, safety threshold {cfg.env.safety_threshold} m)",
        ),
        PolicyKind(
            name=MONOLITHIC_KIND,
            config_class=MonolithicTrainingConfig,
            env_config_class=MonolithicEnvConfig,
            make_env=MultiAgentMonolithicEnv,
            checkpoint_dir=lambda cfg: MONOLITHIC_DIR,
            schema=lambda cfg: cfg.env.schema().to_dict(),
            metadata=lambda cfg: {"safety_threshold": cfg.env.safety_threshold},
            policy_kwargs=lambda cfg: continuous_policy_kwargs(cfg.ppo),
            title=lambda cfg: "monolithic policy",
        ),
    )
}


def policy_kind(name: str) -> PolicyKind:
    """The kind called ``name``; an unknown name is a ComocavsError listing the known ones."""
    try:
        return POLICY_KINDS[name]
    except KeyError:
        raise ComocavsError(f"unknown policy kind {name!r}; allowed: {', '.join(POLICY_KINDS)}") from None


@dataclass(frozen=True)
class PolicyEnvFactory:
    """Picklable recipe for the multi-agent env of policy kind ``kind``, built inside each worker process."""

    kind: str
    config: Any
    """The kind's env config."""
    net_dir: Path = SUMO_NET_DIR
    map_path: Path = MAP_PATH

    def __call__(self, seed: int) -> MultiAgentCoSimEnv:
        return policy_kind(self.kind).make_env(self.config, seed, self.net_dir, self.map_path)


def load_config(kind: str, path: Path | None, preset: str | None = None) -> Any:
    """Kind ``kind``'s training config from a YAML file (and one of its presets), or the defaults when ``path`` is
    None."""
    return load_training_config(policy_kind(kind).config_class, path, preset)


EnvConfigSource = str | Path | Mapping[str, Any] | None
"""Where an env config comes from: a training YAML (its ``env`` section), a mapping of env keys, an env config
object, or None for the kind's shipped training config (``training/configs/<kind>.yaml``)."""


def env_config(kind: str, config: Any = None, **overrides: Any) -> Any:
    """Kind ``kind``'s env config from ``config`` (see :data:`EnvConfigSource`), with ``overrides`` (env keys; a
    dict value is merged into that section, e.g. ``scenario={"n_cavs": 4}``) validated like a YAML file's."""
    k = policy_kind(kind)
    if config is None:
        config = TRAINING_CONFIG_DIR / f"{kind}.yaml"
    if isinstance(config, k.env_config_class):
        data = config.to_dict()
    elif isinstance(config, Mapping):
        data = dict(config)
    elif isinstance(config, str | Path):
        data = load_training_config(k.config_class, Path(config)).env.to_dict()
    else:
        raise ConfigError(
            f"config = {config!r} is not an env config; allowed: a YAML path, a dict of env keys, "
            f"a {k.env_config_class.__name__} or None"
        )
    return from_dict(k.env_config_class, deep_merge(data, overrides), prefix="env.")


def default_out_dir(kind: str, cfg: Any) -> Path:
    """Where a training of this config writes by default, ``training/checkpoints/<folder>``: the shipped policy's
    folder in a clone (:data:`~comocavs_sumo.base.paths.TRAINED_OUT_DIR`)."""
    return TRAINED_OUT_DIR / policy_kind(kind).checkpoint_dir(cfg)


def train(
    kind: str,
    cfg: Any,
    out_dir: Path,
    total_steps: int | None = None,
    resume: bool = False,
    progress: bool = True,
    command: str = "",
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    on_iteration: Callable[[dict[str, float]], None] | None = None,
    update_threads: int | None = None,
    init: Path | None = None,
    stop: StopFlag | None = None,
    evaluator: PolicyEvaluator | None = None,
    eval_every: int = 10,
) -> TrainingReport:
    """Train (or resume) a policy of kind ``kind`` with training config ``cfg`` (see
    :func:`~comocavs_sumo.learning.training.run_training`)."""
    job = training_job(kind, cfg, net_dir, map_path)
    return run_training(
        job, cfg, out_dir, total_steps, resume, progress, command, on_iteration, update_threads, init, stop,
        evaluator, eval_every,
    )  # fmt: skip


def training_job(kind: str, cfg: Any, net_dir: Path = SUMO_NET_DIR, map_path: Path = MAP_PATH) -> TrainingJob:
    """What training a policy of kind ``kind`` with config ``cfg`` needs besides the config (checked against it)."""
    k = policy_kind(kind)
    if not isinstance(cfg, k.config_class):
        raise ComocavsError(f"a {kind} policy trains with a {k.config_class.__name__}, got a {type(cfg).__name__}")
    return TrainingJob(
        kind=kind,
        factory=PolicyEnvFactory(kind, cfg.env, net_dir, map_path),
        schema=k.schema(cfg),
        metadata=k.metadata(cfg),
        policy_kwargs=k.policy_kwargs(cfg),
        title=k.title(cfg),
    )
