"""``comocavs sweep``: a grid of today's training commands as Ray Tune trials, on this machine or on a cluster.

A grid file (``training/configs/sweeps/*.yaml``) lists groups of trials; each trial is one
training command (an expert, a gate with a backbone, threshold and seed, the monolithic
policy) and lands where that command would put it: ``<out>/<kind's folder>``, or
``<out>/<kind's folder>/seed<S>`` when a group trains several seeds (as ``--seeds`` writes them; the trial is
named ``<folder>_s<seed>``). Experts and the monolithic policy run first; the gates run after them, on the
experts the sweep trained (when it trains any).

Each trial reserves the CPUs of its SUMO workers (``max(1, ppo.n_workers)``). A trial that
fails (its process killed, a node lost) is retried up to ``max_failures`` times and resumes
from its last periodic checkpoint; a stopped sweep continues with ``resume`` and re-runs no
trial that finished. A trial whose folder already holds the finished training of the same
config is not trained again. Every trial start, resume and finish is one line of
``<out>/sweeps/<name>/trials.jsonl``; the sweep writes its results table beside it.

A stop signal (SIGINT, SIGTERM) to the sweep asks every running trial to stop at its next iteration boundary (a
file beside the trial log, ``STOP``): each saves a checkpoint there and holds; then Ray Tune ends the run with its
experiment state saved, and ``resume`` continues every trial from where it stopped. A second signal stops at once
(the trials resume from their last periodic checkpoint).

On a cluster, every node needs the project installed at the same path (``make setup``) and
``<out>`` on a file system all nodes share.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

from comocavs_sumo.base.config import deep_merge, from_dict, load_yaml
from comocavs_sumo.base.errors import ComocavsError, ConfigError
from comocavs_sumo.base.io import write_json_atomic, write_text_atomic
from comocavs_sumo.base.paths import DATA_ROOT, TRAINING_CONFIG_DIR
from comocavs_sumo.base.signals import StopFile, StopFlag, Stopped, deferred_stop
from comocavs_sumo.learning.backbones import backbone_class
from comocavs_sumo.learning.checkpoints import EXPERT_KIND, GATE_KIND, MODEL_FILE, latest_checkpoint, read_metadata
from comocavs_sumo.learning.kinds import POLICY_KINDS, load_config, policy_kind, train
from comocavs_sumo.learning.seeds import GATE_FAMILY, PAPER_GATE_FAMILY, gate_dir, seed_dir

SWEEP_DIR = TRAINING_CONFIG_DIR / "sweeps"
GROUP_KEYS = {
    "common": ("kind", "config", "preset", "seeds", "total_steps", "workers", "overrides"),
    EXPERT_KIND: ("lanes",),
    GATE_KIND: ("backbones", "safety_thresholds", "family"),
}
GRID_KEYS = ("name", "out", "max_failures", "trials")
STAGES = ("experts", "policies")
"""Experts first (with the monolithic policy, which needs none); the gates after them."""
STOP_FILE = "STOP"
STOP_WAIT_S = 600.0
"""How long a stopped sweep waits for its running trials' checkpoints (an iteration's PPO update) before it ends
without them."""
HOLD_S = 3600.0
"""How long a trial that stopped waits for the sweep to end it (the sweep is gone if nothing ends it by then)."""


@dataclass(frozen=True)
class Trial:
    """One training command of a sweep."""

    name: str
    kind: str
    config: dict[str, Any]
    """The kind's training config, as a dict (validated when the grid is read)."""
    out_dir: str
    total_steps: int | None
    cpus: int

    @property
    def stage(self) -> str:
        return STAGES[1] if self.kind == GATE_KIND else STAGES[0]

    def training_config(self) -> Any:
        return _config_from_dict(self.kind, self.config)

    def total(self) -> int:
        cfg = self.training_config()
        return self.total_steps if self.total_steps is not None else cfg.ppo.n_iters * cfg.ppo.frames_per_batch


@dataclass(frozen=True)
class Grid:
    name: str
    out: Path
    max_failures: int
    trials: list[Trial] = field(default_factory=list)

    @property
    def log_dir(self) -> Path:
        return self.out / "sweeps" / self.name

    def stage(self, stage: str) -> list[Trial]:
        return [t for t in self.trials if t.stage == stage]


def _config_from_dict(kind: str, data: dict[str, Any]) -> Any:
    return from_dict(policy_kind(kind).config_class, data)


def _list(group: dict[str, Any], key: str, default: list[Any], where: str) -> list[Any]:
    value = group.get(key, default)
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{where}.{key} = {value!r} is not a non-empty list")
    return value


def _resolve(path: str | Path) -> Path:
    path = Path(path)
    return path if path.is_absolute() else DATA_ROOT / path


def _group_trials(group: Any, index: int, out: Path, trains_experts: bool) -> list[Trial]:
    where = f"trials[{index}]"
    if not isinstance(group, dict):
        raise ConfigError(f"{where} is not a mapping of trial keys")
    kind = group.get("kind")
    if not isinstance(kind, str) or kind not in POLICY_KINDS:
        raise ConfigError(f"{where}.kind = {kind!r} is not a policy kind; allowed: {', '.join(POLICY_KINDS)}")
    allowed = GROUP_KEYS["common"] + GROUP_KEYS.get(kind, ())
    unknown = sorted(set(group) - set(allowed))
    if unknown:
        raise ConfigError(f"unknown grid key {where}.{unknown[0]} (kind {kind}); allowed: {', '.join(allowed)}")
    config_path = _resolve(group.get("config", TRAINING_CONFIG_DIR / f"{kind}.yaml"))
    base = load_config(kind, config_path, group.get("preset")).to_dict()
    base = deep_merge(base, group.get("overrides") or {})
    if group.get("workers") is not None:
        base = deep_merge(base, {"ppo": {"n_workers": group["workers"]}})
    seeds = _list(group, "seeds", [base["seed"]], where)
    total_steps = group.get("total_steps")
    if total_steps is not None and (not isinstance(total_steps, int) or total_steps < 1):
        raise ConfigError(f"{where}.total_steps = {total_steps!r} is out of range; allowed: an integer >= 1")
    variants: list[dict[str, Any]] = [{}]
    if kind == EXPERT_KIND:
        variants = [{"env": {"lane": lane}} for lane in _list(group, "lanes", [0, 1], where)]
    elif kind == GATE_KIND:
        backbones = _list(group, "backbones", [base["backbone"]], where)
        for backbone in backbones:
            backbone_class(backbone)  # an unknown backbone fails here, before any trial
        thresholds = _list(group, "safety_thresholds", [base["env"]["safety_threshold"]], where)
        for t in thresholds:
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 < t < math.inf:
                raise ConfigError(f"{where}.safety_thresholds has {t!r}; allowed: numbers > 0 (metres)")
        variants = [{"backbone": b, "env": {"safety_threshold": float(t)}} for b in backbones for t in thresholds]
        if trains_experts:  # the gates drive the experts this sweep trains
            variants = [deep_merge(v, {"env": {"experts_dir": str(out)}}) for v in variants]
    trials = []
    for variant in variants:
        for seed in seeds:
            data = deep_merge(base, {**variant, "seed": seed})
            cfg = _config_from_dict(kind, data)  # validates every key and value
            folder = _folder(kind, cfg, group)
            name, out_dir = folder, out / folder
            if len(seeds) > 1:  # a folder of seeds, as `--seeds` writes it and the evaluation reads it as one variant
                name, out_dir = f"{folder}_s{seed}", seed_dir(out / folder, seed)
            trials.append(Trial(name, kind, cfg.to_dict(), str(out_dir), total_steps, max(1, cfg.ppo.n_workers)))
    return trials


def _folder(kind: str, cfg: Any, group: dict[str, Any]) -> str:
    """The folder today's commands use; a gate group's ``family`` (default: ``paper`` for the paper preset, else
    ``gate``) is its prefix, as in ``training/checkpoints``."""
    if kind != GATE_KIND:
        return policy_kind(kind).checkpoint_dir(cfg)
    family = group.get("family", PAPER_GATE_FAMILY if group.get("preset") == "paper" else GATE_FAMILY)
    if family not in (GATE_FAMILY, PAPER_GATE_FAMILY):
        raise ConfigError(f"family = {family!r} is not a gate family; allowed: {GATE_FAMILY}, {PAPER_GATE_FAMILY}")
    return gate_dir(cfg.backbone, cfg.env.safety_threshold, family)


def load_grid(path: Path, out: Path | None = None, max_failures: int | None = None) -> Grid:
    """Read and check a grid file; every trial's config is built (and validated) here, before Ray starts."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--grid {path} is not a file")
    data = load_yaml(path)
    unknown = sorted(set(data) - set(GRID_KEYS))
    if unknown:
        raise ConfigError(f"unknown grid key {unknown[0]} in {path}; allowed: {', '.join(GRID_KEYS)}")
    groups = data.get("trials")
    if not isinstance(groups, list) or not groups:
        raise ConfigError(f"{path} has no trials: list groups under `trials:`")
    # outputs, as every command's, from the working directory (absolute: the trials may run elsewhere)
    out = out if out is not None else data.get("out", "training/checkpoints")
    if not isinstance(out, (str, Path)) or not str(out):
        raise ConfigError(f"out = {out!r} in {path} is not a folder; allowed: a path")
    out = Path(out).resolve()
    failures = max_failures if max_failures is not None else data.get("max_failures", 2)
    if isinstance(failures, bool) or not isinstance(failures, int) or failures < 0:
        raise ConfigError(f"max_failures = {failures} is out of range; allowed: an integer >= 0")
    trains_experts = any(isinstance(g, dict) and g.get("kind") == EXPERT_KIND for g in groups)
    trials = [t for i, g in enumerate(groups) for t in _group_trials(g, i, out, trains_experts)]
    names = [t.name for t in trials]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"the grid {path} trains {twice[0]} twice; every trial needs its own folder")
    return Grid(str(data.get("name", path.stem)), out, failures, trials)


def _same_config(recorded: Any, trial: Trial) -> bool:
    """Whether a checkpoint's recorded config is the trial's (compared as JSON: tuples and lists alike)."""
    return json.loads(json.dumps(recorded)) == json.loads(json.dumps(trial.config))


def finished(trial: Trial) -> bool:
    """Whether the trial's folder holds its finished training (same config, every transition)."""
    model = Path(trial.out_dir) / MODEL_FILE
    if not model.is_file():
        return False
    meta = read_metadata(model)
    return _same_config(meta.get("config"), trial) and int(meta.get("num_timesteps", 0)) >= trial.total()


def check_folders(grid: Grid) -> None:
    """Refuse, before anything runs, a trial folder holding another training (another config)."""
    for trial in grid.trials:
        model = Path(trial.out_dir) / MODEL_FILE
        latest = latest_checkpoint(Path(trial.out_dir))
        for path in (model, latest):
            if path.is_file():
                config = read_metadata(path).get("config")
                if not _same_config(config, trial):
                    raise ComocavsError(
                        f"{path} was trained with another config than trial {trial.name}; remove it or sweep into "
                        "another --out"
                    )


def log_event(log: Path, trial: Trial, event: str, **fields: Any) -> None:
    """One line of the sweep's trial log (appends of one short line are atomic on POSIX file systems)."""
    line = json.dumps({"time": round(time.time(), 3), "trial": trial.name, "event": event, **fields})
    with open(log, "a") as fh:
        fh.write(line + "\n")


def run_trial(config: dict[str, Any], specs: dict[str, dict[str, Any]]) -> None:
    """The Ray Tune trainable of trial ``config["trial"]`` (its spec in ``specs``): one training command, resumed
    from its periodic checkpoint after a failure."""
    from ray import tune

    spec = specs[config["trial"]]
    trial = Trial(**spec["trial"])
    log = Path(spec["log"])
    out = Path(trial.out_dir)
    stop = StopFile(log.parent / STOP_FILE)
    if finished(trial):
        log_event(log, trial, "already trained")
        tune.report({"timesteps": int(read_metadata(out / MODEL_FILE)["num_timesteps"]), "done": 1})
        return
    if stop:  # started after the sweep was stopped: train nothing
        log_event(log, trial, "stopped", pid=os.getpid(), timesteps=None)
        _hold(stop)
    resume = latest_checkpoint(out).is_file()
    start = int(read_metadata(latest_checkpoint(out)).get("num_timesteps", 0)) if resume else 0
    log_event(log, trial, "resume" if resume else "start", pid=os.getpid(), from_timesteps=start)

    def report(row: dict[str, float]) -> None:
        tune.report({"timesteps": int(row["timesteps"]), "ep_rew_mean": float(row["ep_rew_mean"]), "done": 0})

    try:
        result = train(
            trial.kind,
            trial.training_config(),
            out,
            total_steps=trial.total_steps,
            resume=resume,
            progress=False,
            command=spec["command"],
            on_iteration=report,
            update_threads=trial.cpus,  # the CPUs this trial reserved, not every core of its node
            stop=stop,
        )
    except Stopped:
        timesteps = int(read_metadata(latest_checkpoint(out))["num_timesteps"])
        log_event(log, trial, "stopped", pid=os.getpid(), timesteps=timesteps)
        _hold(stop)
    log_event(log, trial, "finish", timesteps=result.num_timesteps, wall_s=round(result.wall_s, 1))
    tune.report({"timesteps": result.num_timesteps, "done": 1})


def _hold(stop: StopFile) -> NoReturn:
    """Wait, stopped, for the sweep to end this trial (returning would make Ray Tune count it as finished, and a
    resumed sweep would not continue it). Raises if the sweep never does."""
    deadline = time.monotonic() + HOLD_S
    while stop.path.exists() and time.monotonic() < deadline:
        time.sleep(0.5)
    raise ComocavsError(f"trial stopped by {stop.path}, and the sweep did not end it")


def _stop_trials(flag: StopFlag, stop: StopFile, log: Path) -> Any:
    """A Ray Tune callback of the sweep's driver: after a stop signal (``flag``) it asks the running trials to stop
    (``stop``), and once each has logged that it stopped (or after ``STOP_WAIT_S``) ends the Tune run the way Ray
    Tune has for a graceful stop, a SIGUSR1 to the driver (Tune saves its experiment state and stops the trials)."""
    from ray import tune

    class StopTrials(tune.Callback):
        asked_at: float | None = None
        log_lines = 0
        ended = False

        def on_step_begin(self, iteration: int, trials: list[Any], **info: Any) -> None:
            if not flag or self.ended:
                return
            if self.asked_at is None:
                self.asked_at = time.monotonic()
                self.log_lines = len(_read_log(log))
                stop.request(flag.signum or 0)
            stopped = {e["trial"] for e in _read_log(log)[self.log_lines :] if e["event"] == "stopped"}
            running = {t.config["trial"] for t in trials if t.status == "RUNNING"}
            if running <= stopped or time.monotonic() - self.asked_at > STOP_WAIT_S:
                self.ended = True
                # Tune's lines on this stop name its own restore API; the sweep's one line names --resume
                logging.getLogger("ray.tune.tune").setLevel(logging.ERROR)
                os.kill(os.getpid(), signal.SIGUSR1)

    return StopTrials()


def _read_log(log: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in log.read_text().splitlines()] if log.is_file() else []


def run_sweep(
    grid: Grid, resume: bool, command: str, say: Callable[[str], None] = print, verbose: int = 1
) -> list[dict[str, Any]]:
    """Run the grid's stages with Ray Tune (inside :func:`comocavs_sumo.base.cluster.ray_session`); returns the
    results table (a row per trial) and writes it as ``results.json`` / ``results.md`` in the sweep's log folder.
    A stop signal ends it with :class:`~comocavs_sumo.base.signals.Stopped` once the running trials have saved a
    checkpoint."""
    grid.log_dir.mkdir(parents=True, exist_ok=True)
    log = grid.log_dir / "trials.jsonl"
    check_folders(grid)
    stop = StopFile(grid.log_dir / STOP_FILE)
    stop.withdraw()  # the request of a stopped run before this one
    # SIGINT is the sweep's, as SIGTERM is: Tune's own handler would end the run without the trials' checkpoints
    os.environ["TUNE_DISABLE_SIGINT_HANDLER"] = "1"
    try:
        with deferred_stop() as flag:
            return _run_stages(grid, resume, command, say, verbose, log, _stop_trials(flag, stop, log), flag)
    finally:
        stop.withdraw()


def _run_stages(
    grid: Grid,
    resume: bool,
    command: str,
    say: Callable[[str], None],
    verbose: int,
    log: Path,
    stop_trials: Any,
    flag: StopFlag,
) -> list[dict[str, Any]]:
    from ray import tune

    rows: list[dict[str, Any]] = []
    for stage in STAGES:
        trials = grid.stage(stage)
        if not trials:
            continue
        name = f"{grid.name}-{stage}"
        specs = {t.name: {"trial": dataclasses.asdict(t), "log": str(log), "command": command} for t in trials}
        cpus = {t.name: t.cpus for t in trials}
        trainable = tune.with_resources(
            tune.with_parameters(run_trial, specs=specs), lambda config, cpus=cpus: {"cpu": cpus[config["trial"]]}
        )
        path = grid.log_dir / "tune" / name
        if resume and tune.Tuner.can_restore(str(path)):
            say(f"sweep {grid.name}: resuming stage {stage} from {path}")
            tuner = tune.Tuner.restore(str(path), trainable=trainable, resume_errored=True)
        else:
            say(f"sweep {grid.name}: stage {stage}, {len(trials)} trials: {', '.join(cpus)}")
            tuner = tune.Tuner(
                trainable,
                param_space={"trial": tune.grid_search(list(specs))},
                tune_config=tune.TuneConfig(
                    trial_name_creator=lambda t: t.config["trial"], trial_dirname_creator=lambda t: t.config["trial"]
                ),
                run_config=tune.RunConfig(
                    name=name,
                    storage_path=str(grid.log_dir / "tune"),
                    failure_config=tune.FailureConfig(max_failures=grid.max_failures),
                    verbose=verbose,
                    callbacks=[stop_trials],
                ),
            )
        try:
            results = tuner.fit()
        except (Stopped, SystemError) as exc:  # a second signal; raised inside Ray's core worker it comes wrapped
            second = exc if isinstance(exc, Stopped) else exc.__cause__
            if not isinstance(second, Stopped):
                raise
            raise Stopped(second.signum, "at once: --resume continues each trial from its last checkpoint") from None
        if flag:
            stopped = sorted({e["trial"] for e in _read_log(log)[stop_trials.log_lines :] if e["event"] == "stopped"})
            raise Stopped(
                flag.signum or 0,
                f"stage {stage}: {len(stopped)} trial(s) saved a checkpoint ({', '.join(stopped) or 'none running'}); "
                "continue with the same command and --resume",
            )
        failed = []
        for result in results:
            trial = Trial(**specs[result.config["trial"]]["trial"])
            ok = result.error is None and finished(trial)
            rows.append(_row(trial, result.metrics or {}, ok, result.error))
            if not ok:
                failed.append(trial.name)
        _write_results(grid, rows)
        if failed:
            raise ComocavsError(
                f"sweep {grid.name}: {len(failed)} trial(s) of stage {stage} failed after {grid.max_failures} "
                f"retries: {', '.join(failed)}; see {log} and {path}; --resume continues them"
            )
    return rows


def _row(trial: Trial, metrics: dict[str, Any], ok: bool, error: Any) -> dict[str, Any]:
    model = Path(trial.out_dir) / MODEL_FILE
    meta = read_metadata(model) if ok else {}
    return {
        "trial": trial.name,
        "kind": trial.kind,
        "status": "finished" if ok else f"failed: {type(error).__name__ if error else 'incomplete'}",
        "timesteps": int(meta.get("num_timesteps", metrics.get("timesteps", 0))),
        "wall_s": round(float(meta.get("wall_s", float("nan"))), 1) if ok else None,
        "last_ep_rew_mean": metrics.get("ep_rew_mean"),
        "model": str(model) if ok else None,
    }


def _write_results(grid: Grid, rows: Sequence[dict[str, Any]]) -> None:
    write_json_atomic(grid.log_dir / "results.json", {"sweep": grid.name, "out": str(grid.out), "trials": list(rows)})
    header = "| trial | kind | status | transitions | wall s (last run) | model |\n|---|---|---|---:|---:|---|\n"
    lines = [
        f"| {r['trial']} | {r['kind']} | {r['status']} | {r['timesteps']} | {r['wall_s'] if r['wall_s'] else '-'} "
        f"| {r['model'] or '-'} |"
        for r in rows
    ]
    write_text_atomic(grid.log_dir / "results.md", f"# Sweep {grid.name}\n\n{header}" + "\n".join(lines) + "\n")
