"""SB3 PPO training of the low-level experts, with the paper's hyper-parameters by default.

Mapping of the paper's (TorchRL) hyper-parameters to SB3 PPO:
``frames_per_batch`` = ``n_steps`` x number of sub-environments (workers x CAVs);
``num_epochs`` -> ``n_epochs``; ``minibatch_size`` -> ``batch_size``; ``lr`` decays linearly to
``lr_min`` over the run; ``clip_epsilon`` -> ``clip_range``; ``lambda`` -> ``gae_lambda``;
``entropy_epsilon`` -> ``ent_coef``; ``max_steps`` is the environment's episode length.
A run is ``n_iters`` x ``frames_per_batch`` transitions unless ``--total-steps`` says otherwise.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import shutil
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from tqdm import tqdm

from comocavs_sumo.base.config import MAX_SEED, check_count
from comocavs_sumo.base.errors import ComocavsError, ConfigError
from comocavs_sumo.base.io import atomic_path, write_text_atomic
from comocavs_sumo.base.signals import StopFlag, Stopped, deferred_stop
from comocavs_sumo.base.workers import MAX_WORKERS
from comocavs_sumo.envs.expert_env import ExpertEnvConfig
from comocavs_sumo.envs.gate_env import GateEnvConfig
from comocavs_sumo.envs.monolithic_env import MonolithicEnvConfig
from comocavs_sumo.envs.vec_env import CoSimVecEnv
from comocavs_sumo.learning.backbones import BACKBONES
from comocavs_sumo.learning.checkpoints import (
    GATE_KIND,
    MODEL_FILE,
    check_metadata,
    latest_checkpoint,
    load_model,
    load_policy,
    read_metadata,
    restore_rng_state,
    rng_states,
    save_checkpoint,
    save_latest_checkpoint,
    set_rng_states,
)
from comocavs_sumo.learning.rollouts import CoSimPPO

MAX_FRAMES = 10_000_000
MAX_EPOCHS = 10_000
MAX_LAYERS, MAX_WIDTH = 64, 4096
"""Upper bounds of a training config's sizes: larger ones do not fit a machine's memory (a rollout's transitions,
one layer's weights) or never finish an update; each is refused in one line instead."""


def check_training_seed(seed: int) -> None:
    check_count("seed", seed, 0, MAX_SEED, "numpy's and torch's seeds")


@dataclass(frozen=True)
class PPOParams:
    """PPO settings (paper names; see the module docstring for the SB3 mapping)."""

    n_iters: int = 200
    frames_per_batch: int = 4096
    num_epochs: int = 70
    minibatch_size: int = 512
    lr: float = 1e-4
    lr_min: float = 1e-5
    max_grad_norm: float = 1.0
    clip_epsilon: float = 0.1
    gamma: float = 0.99
    gae_lambda: float = 0.9
    entropy_epsilon: float = 0.1
    net_arch: tuple[int, ...] = (128, 128)
    """Hidden layers of the policy and of the value network (separate networks)."""
    log_std_init: float = -0.5
    n_workers: int = 2
    """SUMO worker processes (one simulation each)."""
    checkpoint_every: int = 10
    """Iterations between periodic checkpoints."""
    value_warmup_iters: int = 0
    """The first iterations of a run whose update trains only the value function (the actions stay as they were):
    for a fine-tune (``--init``) from a policy whose critic never learnt these returns, e.g. a taught one."""
    anchor_kl: float = 0.0
    """The weight of KL(the ``--init`` policy || the policy) added to each update's loss: a fine-tune pulled back
    towards the policy it started from (0: none; above 0 needs ``--init``)."""
    anchor_decay_iters: int = 0
    """Iterations over which ``anchor_kl`` falls linearly to 0 (0: it stays)."""
    target_kl: float | None = None
    """An update's epochs stop once a minibatch's approximate KL to the rollout's policy passes 1.5 x this (SB3's
    ``target_kl``); None: every epoch runs."""
    entropy_price: float = 0.0
    """A price on the policy's entropy (the entropy bonus turned round: ``ent_coef = entropy_epsilon -
    entropy_price``): a fine-tuned gate kept decisive, so that its argmax (as ``cdgmp`` drives) stays the choice its
    samples make; 0: none."""
    mask_vetoed: bool = False
    """A gate's lane choices drawn and learnt among the lanes the shield leaves open (invalid-action masking): a
    choice the shield would veto changes nothing, so without the mask its advantage is noise the policy follows."""

    def __post_init__(self) -> None:
        for name in ("n_iters", "checkpoint_every"):
            check_count(f"ppo.{name}", getattr(self, name), 1)
        check_count("ppo.value_warmup_iters", self.value_warmup_iters, 0, self.n_iters, "iterations of the run")
        check_count("ppo.anchor_decay_iters", self.anchor_decay_iters, 0, self.n_iters, "iterations of the run")
        if self.target_kl is not None and not 0.0 < self.target_kl < math.inf:
            raise ConfigError(f"ppo.target_kl = {self.target_kl} is out of range; allowed: a number > 0, or null (off)")
        if not isinstance(self.mask_vetoed, bool):
            raise ConfigError(f"ppo.mask_vetoed = {self.mask_vetoed!r} is not allowed; allowed: true or false")
        if not 0.0 <= self.entropy_price < math.inf:
            raise ConfigError(f"ppo.entropy_price = {self.entropy_price} is out of range; allowed: a number >= 0")
        if not 0.0 <= self.anchor_kl < math.inf:
            raise ConfigError(f"ppo.anchor_kl = {self.anchor_kl} is out of range; allowed: a number >= 0")
        check_count("ppo.frames_per_batch", self.frames_per_batch, 1, MAX_FRAMES, "a rollout is held in memory")
        check_count("ppo.num_epochs", self.num_epochs, 1, MAX_EPOCHS, "passes over each rollout")
        check_count("ppo.minibatch_size", self.minibatch_size, 2, why="advantages are normalised per minibatch")
        check_count("ppo.n_workers", self.n_workers, 0, MAX_WORKERS, "0: in-process; one SUMO process each")
        if not 1 <= len(self.net_arch) <= MAX_LAYERS or not all(1 <= width <= MAX_WIDTH for width in self.net_arch):
            raise ConfigError(
                f"ppo.net_arch = {list(self.net_arch)} is out of range; allowed: 1 to {MAX_LAYERS} layer widths, each "
                f"an integer from 1 to {MAX_WIDTH:,}"
            )
        if not 0.0 < self.lr_min <= self.lr:
            raise ConfigError(f"ppo.lr_min = {self.lr_min} is out of range; allowed: 0 < lr_min <= lr ({self.lr})")
        for name in ("gamma", "gae_lambda"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ConfigError(f"ppo.{name} = {getattr(self, name)} is out of range; allowed: 0 < value <= 1")
        if self.clip_epsilon <= 0 or self.max_grad_norm <= 0 or self.entropy_epsilon < 0:
            raise ConfigError("ppo.clip_epsilon and ppo.max_grad_norm must be > 0 and ppo.entropy_epsilon >= 0")
        if self.frames_per_batch % self.minibatch_size:
            raise ConfigError(
                f"ppo.minibatch_size = {self.minibatch_size} must divide ppo.frames_per_batch = {self.frames_per_batch}"
            )


@dataclass(frozen=True)
class ExpertTrainingConfig:
    """``training/configs/expert.yaml``: the environment, PPO and the seed."""

    env: ExpertEnvConfig = field(default_factory=ExpertEnvConfig)
    ppo: PPOParams = field(default_factory=PPOParams)
    seed: int = 0

    def __post_init__(self) -> None:
        check_training_seed(self.seed)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class GateTrainingConfig:
    """``training/configs/gate.yaml``: the gate environment, PPO, the backbone and the seed."""

    env: GateEnvConfig = field(default_factory=GateEnvConfig)
    ppo: PPOParams = field(default_factory=PPOParams)
    seed: int = 0
    backbone: str = "transformer"
    features_dim: int = 64

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise ConfigError(f"backbone = {self.backbone!r} is unknown; allowed: {', '.join(BACKBONES)}")
        check_count("features_dim", self.features_dim, 1, MAX_WIDTH)
        check_training_seed(self.seed)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class MonolithicTrainingConfig:
    """``training/configs/monolithic.yaml``: the monolithic environment, PPO and the seed."""

    env: MonolithicEnvConfig = field(default_factory=MonolithicEnvConfig)
    ppo: PPOParams = field(default_factory=PPOParams)
    seed: int = 0

    def __post_init__(self) -> None:
        check_training_seed(self.seed)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def linear_schedule(start: float, end: float):
    """SB3 schedule from ``start`` (progress_remaining = 1) to ``end`` (0)."""

    def schedule(progress_remaining: float) -> float:
        return end + (start - end) * progress_remaining

    return schedule


class _Progress(BaseCallback):
    def __init__(self, total: int, desc: str, enabled: bool) -> None:
        super().__init__()
        self.total, self.desc, self.enabled = total, desc, enabled
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(
            total=self.total,
            initial=self.model.num_timesteps,
            desc=self.desc,
            unit="step",
            disable=not self.enabled,
            smoothing=0.05,
        )

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class _Statistics(BaseCallback):
    """Per-term reward means, collision and departure rates and throughput to TensorBoard; a row per iteration to
    CSV."""

    def __init__(
        self, venv: CoSimVecEnv, log_path: Path, on_iteration: Callable[[dict[str, float]], None] | None = None
    ) -> None:
        super().__init__()
        self.venv = venv
        self.log_path = log_path
        self.on_iteration = on_iteration
        self._t = time.perf_counter()
        self._n = 0
        self.rows: list[dict[str, float]] = []

    def _on_training_start(self) -> None:
        self._t, self._n = time.perf_counter(), self.model.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        stats = self.venv.pop_statistics()
        now = time.perf_counter()
        stats["time/env_steps_per_s"] = (self.model.num_timesteps - self._n) / max(now - self._t, 1e-9)
        self._t, self._n = now, self.model.num_timesteps
        for key, value in stats.items():
            self.logger.record(key, value)
        ep = [e["r"] for e in self.model.ep_info_buffer]
        row = {
            "timesteps": self.model.num_timesteps,
            "ep_rew_mean": float(np.mean(ep)) if ep else float("nan"),
            **stats,
        }
        self.rows.append(row)
        append_curve_row(self.log_path, row)
        if self.on_iteration is not None:
            self.on_iteration(row)


class _IterationBoundary(BaseCallback):
    """Checkpoints at iteration boundaries (every ``every`` iterations, before the next rollout: after the last
    update, so that a resume neither repeats nor skips one), and the stop of a run at a stop signal.

    After the first stop signal (``stop``), the run ends at its next step (mid-rollout, or before the next rollout)
    with :class:`_StopAtBoundary`; :func:`run_training` then saves the state of the boundary where that iteration
    began: its step count and RNG states (the rollout's partial data is dropped; the rollout seeds are a function of
    the iteration, so the resumed run samples that iteration anew)."""

    def __init__(
        self, out_dir: Path, every: int, metadata: dict[str, Any], stop: StopFlag, earlier_wall_s: float | None = None
    ) -> None:
        super().__init__()
        self.out_dir, self.every, self.metadata, self.stop = out_dir, every, metadata, stop
        self.earlier_wall_s = earlier_wall_s
        """The wall time of the parts before this one (None: a checkpoint that did not record it)."""
        self.t0 = time.perf_counter()
        self.iterations = 0
        self.boundary: tuple[int, dict[str, Any]] | None = None
        """(steps, RNG states) where the current iteration began."""

    def _on_rollout_start(self) -> None:
        self.boundary = (int(self.model.num_timesteps), rng_states())
        if self.stop:
            raise _StopAtBoundary
        if self.iterations and self.iterations % self.every == 0:
            self.save()

    def _on_step(self) -> bool:
        if self.stop:
            raise _StopAtBoundary
        return True

    def _on_rollout_end(self) -> None:
        self.iterations += 1

    def save(self) -> Path:
        return save_latest_checkpoint(self.model, self.out_dir, self._metadata())

    def _metadata(self) -> dict[str, Any]:
        """The run's metadata at this boundary: its step count and the wall time of every part so far (a resumed
        run's summary reports it)."""
        wall = None if self.earlier_wall_s is None else self.earlier_wall_s + time.perf_counter() - self.t0
        return {**self.metadata, "num_timesteps": int(self.model.num_timesteps), "wall_s_so_far": wall}

    def save_boundary(self) -> Path:
        """Put the model back at the boundary where the current iteration began and checkpoint it there."""
        assert self.boundary is not None
        steps, rng = self.boundary
        self.model.num_timesteps = steps
        set_rng_states(rng)
        return self.save()


PolicyEvaluator = Callable[[Path], dict[str, float]]
"""A saved policy (its ``.zip``, metadata beside it) -> the figures of its evaluation, e.g. its speed over LC2013's
and its collisions on fixed scenarios (given by the command line: the training layer runs no evaluation itself)."""
EVALUATIONS_DIR = "evaluations"
"""Under a run's folder: the policy of every evaluated iteration (``step<N>.zip``), for a look at any of them later."""
EVALUATION_CURVE_FILE = "evaluation_curve.csv"


class _Evaluations(BaseCallback):
    """The deterministic policy evaluated during training, every ``every`` iterations (counted from the run's
    start, resumed or not) and at its start and end: what PPO's curve of sampled returns on ever-changing traffic
    does not show. Each evaluation saves the policy of that boundary and appends a row to
    :data:`EVALUATION_CURVE_FILE`; it runs in other processes, so the training's numbers do not change."""

    def __init__(
        self, out_dir: Path, every: int, frames_per_batch: int, metadata: dict[str, Any], evaluator: PolicyEvaluator
    ) -> None:
        super().__init__()
        self.out_dir, self.every, self.frames_per_batch = out_dir, every, frames_per_batch
        self.metadata, self.evaluator = metadata, evaluator
        self.path = out_dir / EVALUATION_CURVE_FILE
        self.done = {int(float(row["timesteps"])) for row in read_curve(self.path)} if self.path.is_file() else set()

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0:
            self.evaluate()

    def _on_rollout_start(self) -> None:
        iteration = self.model.num_timesteps // self.frames_per_batch
        if iteration and iteration % self.every == 0:
            self.evaluate()

    def _on_step(self) -> bool:
        return True

    def evaluate(self) -> None:
        steps = int(self.model.num_timesteps)
        if steps in self.done:
            return
        policy = self.out_dir / EVALUATIONS_DIR / f"step{steps}.zip"
        policy.parent.mkdir(parents=True, exist_ok=True)
        save_checkpoint(self.model, policy, {**self.metadata, "num_timesteps": steps})
        append_curve_row(self.path, {"timesteps": steps, **self.evaluator(policy)})
        self.done.add(steps)


class _StopAtBoundary(Exception):
    """Raised inside ``learn`` by :class:`_IterationBoundary` after a stop signal."""


@dataclass
class TrainingReport:
    out_dir: Path
    model_path: Path
    num_timesteps: int
    wall_s: float
    env_steps_per_s: float
    curve: list[dict[str, float]]
    """One row per iteration, a resumed run's earlier ones too."""
    title: str
    """What was trained, in words (for the summary and the curve's picture)."""
    resumed_at: int = 0
    """The transitions of the checkpoint this run resumed from (0: it started afresh)."""
    earlier_wall_s: float | None = 0.0
    """The wall time of the parts before this one (None: their checkpoint did not record it)."""

    @property
    def curve_path(self) -> Path:
        return self.out_dir / CURVE_FILE


CURVE_FILE = "training_curve.csv"
INIT_WITH_RESUME = "--init starts a new run from a trained policy; --resume continues one: give one of them"


def _ppo(cfg: Any, venv: CoSimVecEnv, tb_dir: Path | None, policy_kwargs: dict[str, Any]) -> CoSimPPO:
    p = cfg.ppo
    if p.frames_per_batch % venv.num_envs:
        raise ConfigError(
            f"ppo.frames_per_batch = {p.frames_per_batch} is not a multiple of the {venv.num_envs} sub-environments "
            f"(ppo.n_workers {max(p.n_workers, 1)} x env.scenario.n_cavs {venv.n_agents})"
        )
    return CoSimPPO(
        "MlpPolicy",
        venv,
        n_steps=p.frames_per_batch // venv.num_envs,
        batch_size=p.minibatch_size,
        n_epochs=p.num_epochs,
        learning_rate=linear_schedule(p.lr, p.lr_min),
        gamma=p.gamma,
        gae_lambda=p.gae_lambda,
        clip_range=p.clip_epsilon,
        ent_coef=p.entropy_epsilon - p.entropy_price,
        target_kl=p.target_kl,
        max_grad_norm=p.max_grad_norm,
        seed=cfg.seed,
        device="cpu",
        verbose=0,
        tensorboard_log=None if tb_dir is None else str(tb_dir),
        policy_kwargs=policy_kwargs,
    )


ADAM_KWARGS: dict[str, Any] = {"eps": 1e-5, "fused": True}
"""The optimizer settings of every policy: SB3's Adam for PPO (eps 1e-5, which SB3 sets only when it is given no
optimizer settings) as torch's fused CPU kernel. The same algorithm; measured per minibatch of 512, paired over 12
rounds: 0.86 of the time for an expert's MLPs, 0.92 for the Transformer gate, 0.93 for the LSTM gate."""


def continuous_policy_kwargs(p: PPOParams) -> dict[str, Any]:
    """Separate policy and value MLPs and the initial log-std of the Gaussian (speed, steering) actions."""
    return {
        "net_arch": {"pi": list(p.net_arch), "vf": list(p.net_arch)},
        "log_std_init": p.log_std_init,
        "optimizer_kwargs": dict(ADAM_KWARGS),
    }


@dataclass(frozen=True)
class TrainingJob:
    """What one training run needs besides its config: the policy kind's pieces (from
    :mod:`comocavs_sumo.learning.kinds`)."""

    kind: str
    factory: Callable[[int], Any]
    """Picklable: builds the multi-agent env of one worker from its seed."""
    schema: dict[str, int]
    """The observation fields, recorded in the checkpoint and checked on resume."""
    metadata: dict[str, Any]
    """Kind-specific checkpoint metadata (lane, backbone, safety threshold)."""
    policy_kwargs: dict[str, Any]
    title: str


def run_training(
    job: TrainingJob,
    cfg: Any,
    out_dir: Path,
    total_steps: int | None = None,
    resume: bool = False,
    progress: bool = True,
    command: str = "",
    on_iteration: Callable[[dict[str, float]], None] | None = None,
    update_threads: int | None = None,
    init: Path | None = None,
    stop: StopFlag | None = None,
    evaluator: PolicyEvaluator | None = None,
    eval_every: int = 10,
) -> TrainingReport:
    """Train (or resume) a policy; writes ``out_dir/model.zip`` + ``.json``, TensorBoard logs, a CSV curve and
    TRAINING.md; with ``evaluator``, the policy is evaluated at the start, every ``eval_every`` iterations and at the
    end (:class:`_Evaluations`). ``on_iteration`` gets each iteration's curve row (a sweep reports it to Ray Tune);
    ``update_threads`` caps the update's threads (default: every core of this process). ``init`` (a trained
    policy of the same kind, lane and observation schema) gives the network's starting weights: a fine-tuning
    run, with a fresh optimizer and learning-rate schedule. ``stop`` (default: this process's stop signals) ends
    the run at its next iteration boundary with a checkpoint there and :class:`~comocavs_sumo.base.signals.Stopped`."""
    if init is not None:  # before any work: a bad source leaves nothing behind
        if resume:
            raise ComocavsError(INIT_WITH_RESUME)
        _check_init(Path(init), job)
    elif cfg.ppo.anchor_kl > 0 and not resume:
        raise ConfigError(f"ppo.anchor_kl = {cfg.ppo.anchor_kl} keeps a fine-tune near its --init policy: give --init")
    if cfg.ppo.mask_vetoed and job.kind != GATE_KIND:
        raise ConfigError(f"ppo.mask_vetoed masks a gate's lane choices; a {job.kind} policy has none; allowed: false")
    if evaluator is not None:
        check_count("eval_every", eval_every, 1)
        if cfg.ppo.n_workers == 0:  # the evaluations' simulations would share this process with the env's
            raise ConfigError(
                "evaluations during training need the training's simulations in worker processes: ppo.n_workers = 0; "
                "allowed: 1 or more (--workers)"
            )
    torch.set_num_threads(1)
    out_dir = Path(out_dir)
    latest = latest_checkpoint(out_dir)
    total = total_steps if total_steps is not None else cfg.ppo.n_iters * cfg.ppo.frames_per_batch
    venv = CoSimVecEnv(job.factory, n_workers=cfg.ppo.n_workers, seed=cfg.seed)
    obs_size = int(venv.observation_space.shape[0])
    metadata = {
        "kind": job.kind,
        **job.metadata,
        "observation_size": obs_size,
        "observation_schema": job.schema,
        "config": cfg.to_dict(),
        "command": command,
        "seed": cfg.seed,
        **({"init": str(init)} if init is not None else {}),
    }
    curve_path = out_dir / CURVE_FILE
    earlier_wall_s: float | None = 0.0
    try:
        if resume:
            resumed = read_metadata(latest)
            check_metadata(latest, resumed, job.kind, obs_size, job.metadata.get("lane"), schema=job.schema)
            earlier_wall_s = resumed.get("wall_s_so_far")  # None: written before checkpoints recorded it
            init = resumed.get("init")  # a fine-tune's source, for its record and its anchor
            metadata |= {"init": init} if init is not None else {}
            model = load_model(latest, env=venv, algorithm=CoSimPPO, tensorboard_log=str(out_dir / "tb"))
            restore_rng_state(latest)
            trim_curve(curve_path, model.num_timesteps)
            trim_curve(out_dir / EVALUATION_CURVE_FILE, model.num_timesteps)
            if model.n_steps * venv.num_envs != cfg.ppo.frames_per_batch:
                trained_envs = cfg.ppo.frames_per_batch // model.n_steps
                raise ConfigError(
                    f"{latest} was trained with {trained_envs} sub-environments ({model.n_steps} steps each per "
                    "iteration); "
                    f"this run has {venv.num_envs}: resume with the same --workers (sub-environments = workers x "
                    "env.scenario.n_cavs)"
                )
        else:
            model = _ppo(cfg, venv, out_dir / "tb", job.policy_kwargs)
            if init is not None:
                _start_from(model, Path(init))
            curve_path.unlink(missing_ok=True)
            (out_dir / EVALUATION_CURVE_FILE).unlink(missing_ok=True)
            shutil.rmtree(out_dir / EVALUATIONS_DIR, ignore_errors=True)  # an overwritten run's evaluated policies
        _fine_tune(model, cfg.ppo, init, job, obs_size)
        out_dir.mkdir(parents=True, exist_ok=True)  # once the model is built: a refused config leaves no folder
        model.update_threads = update_threads
        remaining = max(total - model.num_timesteps, 0)
        stats = _Statistics(venv, curve_path, on_iteration)
        t0 = time.perf_counter()
        start_steps = model.num_timesteps
        model.set_logger(configure(str(out_dir / "tb" / "ppo"), ["tensorboard"]))
        with deferred_stop() if stop is None else nullcontext(stop) as stop:
            boundaries = _IterationBoundary(out_dir, cfg.ppo.checkpoint_every, metadata, stop, earlier_wall_s)
            parts: list[BaseCallback] = [_Progress(total, f"train {job.title}", progress), stats, boundaries]
            evaluations = None
            if evaluator is not None:
                evaluations = _Evaluations(out_dir, eval_every, cfg.ppo.frames_per_batch, metadata, evaluator)
                parts.append(evaluations)
            callbacks = CallbackList(parts)
            try:
                if remaining:
                    model.learn(remaining, callback=callbacks, reset_num_timesteps=False, progress_bar=False)
            except _StopAtBoundary:
                callbacks.on_training_end()
                saved = boundaries.save_boundary()
                raise Stopped(
                    stop.signum or 0,
                    f"saved a checkpoint at {model.num_timesteps} of {total} transitions ({saved}): "
                    "continue with the same command and --resume",
                ) from None
        wall = time.perf_counter() - t0
        if evaluations is not None:
            evaluations.evaluate()  # the final policy (a no-op where the last boundary evaluated it)
        metadata = {**metadata, "num_timesteps": int(model.num_timesteps), "wall_s": wall}
        if start_steps:  # a resumed run: where it took over, and the time of the parts before
            metadata |= {"resumed_at": int(start_steps), "earlier_wall_s": earlier_wall_s}
        save_latest_checkpoint(model, out_dir, metadata)
        save_checkpoint(model, out_dir / MODEL_FILE, metadata)
    finally:
        venv.close()
    steps_per_s = (model.num_timesteps - start_steps) / wall if wall > 0 else float("nan")
    curve = read_curve(curve_path) if start_steps else stats.rows  # a resumed run's curve holds the earlier parts'
    report = TrainingReport(
        out_dir,
        out_dir / MODEL_FILE,
        int(model.num_timesteps),
        wall,
        steps_per_s,
        curve,
        job.title,
        resumed_at=int(start_steps),
        earlier_wall_s=earlier_wall_s,
    )
    write_text_atomic(out_dir / "TRAINING.md", training_summary(cfg, report, command, job.title))
    return report


def append_curve_row(path: Path, row: dict[str, float]) -> None:
    """One row more of a curve CSV (its header written with the first row)."""
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)


def read_curve(path: Path) -> list[dict[str, float]]:
    """The rows of a training curve CSV (one per iteration), as numbers."""
    with open(path, newline="") as fh:
        return [{key: float(value) for key, value in row.items()} for row in csv.DictReader(fh)]


def trim_curve(path: Path, steps: int) -> None:
    """Drop the curve's rows past ``steps`` (iterations after the checkpoint a killed run resumes from: the resumed
    run writes them anew)."""
    if not path.is_file():
        return
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        fields, rows = reader.fieldnames, list(reader)
    kept = [row for row in rows if float(row["timesteps"]) <= steps]
    if fields is None or len(kept) == len(rows):
        return
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(kept)


def _fine_tune(model: CoSimPPO, p: PPOParams, init: Path | str | None, job: TrainingJob, obs_size: int) -> None:
    """Give ``model`` the fine-tune's settings of ``p``: the value warm-up, and the KL anchor (``init``'s policy)."""
    model.value_warmup_iters = p.value_warmup_iters
    model.target_kl = p.target_kl  # on resume too: this config's
    model.anchor_kl, model.anchor_decay_iters = p.anchor_kl, p.anchor_decay_iters
    if p.mask_vetoed:
        model.mask_vetoed_choices()
    if p.anchor_kl > 0:
        if init is None:  # a resumed run that did not start from a trained policy
            raise ConfigError(
                f"ppo.anchor_kl = {p.anchor_kl} keeps a fine-tune near its --init policy; this run had none"
            )
        model.anchor = load_policy(Path(init), job.kind, obs_size, job.metadata.get("lane"), schema=job.schema)


def _check_init(init: Path, job: TrainingJob) -> None:
    """Raise unless ``init`` is a trained policy this job can start from: kind, lane, observation schema, backbone."""
    data = read_metadata(init)
    check_metadata(init, data, job.kind, sum(job.schema.values()), job.metadata.get("lane"), schema=job.schema)
    trained, wanted = data.get("backbone"), job.metadata.get("backbone")
    if trained != wanted:
        raise ComocavsError(f"--init {init} is a {trained!r} policy; this run trains a {wanted!r} one")


def _start_from(model: CoSimPPO, init: Path) -> None:
    """Copy the weights of the trained policy ``init`` (checked by :func:`_check_init`) into ``model``."""
    try:
        model.policy.load_state_dict(load_model(init).policy.state_dict())
    except RuntimeError as exc:  # torch names the first parameter whose shape differs
        first = str(exc).strip().splitlines()[-1].strip()
        raise ComocavsError(f"--init {init} has another network shape than this run's config ({first})") from None


class _PhaseClock(BaseCallback):
    """Adds up the wall time of the rollouts (the rest of an iteration is the update)."""

    def __init__(self) -> None:
        super().__init__()
        self.rollout_s = 0.0
        self._t = 0.0

    def _on_rollout_start(self) -> None:
        self._t = time.perf_counter()

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.rollout_s += time.perf_counter() - self._t


@dataclass(frozen=True)
class TrainingRate:
    """Throughput of PPO training (rollouts and updates), measured by :func:`training_rate`."""

    transitions_per_s: float
    rollout_share: float
    """Share of the wall time spent in rollouts; the rest is the PPO update."""
    iterations: int


def training_rate(job: TrainingJob, cfg: Any, iterations: int, warmup_iterations: int = 1) -> TrainingRate:
    """Transitions per second of a real training run with ``cfg``, timed over ``iterations`` PPO iterations after
    ``warmup_iterations`` (worker start-up, first compilations); writes nothing."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in run_training: the update takes every core itself
    frames = cfg.ppo.frames_per_batch
    venv = CoSimVecEnv(job.factory, n_workers=cfg.ppo.n_workers, seed=cfg.seed)
    try:
        model = _ppo(cfg, venv, None, job.policy_kwargs)
        model.learn(warmup_iterations * frames)
        clock = _PhaseClock()
        t0 = time.perf_counter()
        model.learn(iterations * frames, callback=clock, reset_num_timesteps=False)
        wall = time.perf_counter() - t0
    finally:
        venv.close()
        torch.set_num_threads(threads)
    return TrainingRate(iterations * frames / wall, clock.rollout_s / wall, iterations)


def _earlier_parts(report: TrainingReport) -> str:
    if not report.resumed_at:
        return ""
    earlier = "not recorded" if report.earlier_wall_s is None else f"{report.earlier_wall_s:.0f} s"
    return (
        f"; resumed at {report.resumed_at} transitions (with `--resume`): this run made the rest, the parts before "
        f"took {earlier}; the table below covers every part"
    )


def training_summary(cfg: Any, report: TrainingReport, command: str, title: str) -> str:
    """The record that ships beside a trained policy: command, seed, config, time, learning curve."""
    rows = report.curve
    picks = sorted({0, len(rows) // 4, len(rows) // 2, (3 * len(rows)) // 4, len(rows) - 1}) if rows else []
    lines = [
        f"# {title[0].upper()}{title[1:]}",
        "",
        f"- command: `{command}`",
        f"- seed: {cfg.seed}",
        f"- transitions: {report.num_timesteps}",
        f"- wall time (this run): {report.wall_s:.0f} s, {report.env_steps_per_s:.0f} transitions/s incl. PPO updates"
        + _earlier_parts(report),
        f"- workers: {cfg.ppo.n_workers}, CAVs per simulation: {cfg.env.scenario.n_cavs}, slow vehicles: "
        f"{cfg.env.scenario.n_slow}",
        "- config: `model.json` (key `config`); TensorBoard logs: `tb/`; per-iteration curve: `training_curve.csv` and "
        "`training_curve.png`",
    ]
    restarts = int(rows[-1].get("workers/restarts", 0)) if rows else 0
    if restarts:
        lines.append(
            f"- simulation restarts: {restarts} (a simulation worker died or raised, SUMO segfaulting in its step "
            "for one; it went on with a fresh simulation of another seed, so another run of this command need not "
            "give this policy bit for bit)"
        )
    lines += [
        "",
        "| transitions | mean episode return | collisions /1k steps | departures /1k steps | env steps/s |",
        "|---:|---:|---:|---:|---:|",
    ]
    for k in picks:
        r = rows[k]
        lines.append(
            f"| {int(r['timesteps'])} | {r['ep_rew_mean']:.1f} | {r['rates/collisions_per_1k_steps']:.2f} | "
            f"{r['rates/departures_per_1k_steps']:.2f} | {r['time/env_steps_per_s']:.0f} |"
        )
    evaluations = report.out_dir / EVALUATION_CURVE_FILE
    if evaluations.is_file():
        lines += [
            "",
            f"The deterministic policy as it trained (`{EVALUATION_CURVE_FILE}`; each one's policy in "
            f"`{EVALUATIONS_DIR}/`), on fixed scenarios and seeds against LC2013 on the same runs:",
            "",
            "| transitions | speed / LC2013 | mean speed (m/s) | collisions per run |",
            "|---:|---:|---:|---:|",
        ]
        for r in read_curve(evaluations):
            lines.append(
                f"| {int(r['timesteps'])} | {r['speed_ratio_to_lc2013']:.3f} | {r['mean_speed']:.3f} | "
                f"{r['collisions_per_run']:.2f} |"
            )
    return "\n".join(lines) + "\n"
