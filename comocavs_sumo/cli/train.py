"""``comocavs train-expert``, ``train-gate`` and ``train-monolithic``: SB3 PPO on the policy kinds' envs."""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from comocavs_sumo.base.config import scenario_names
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.paths import TRAINED_OUT_DIR, TRAINING_CONFIG_DIR, portable_path
from comocavs_sumo.cli.args import (
    JoinSeedRanges,
    add_net_args,
    command_line,
    non_negative_int,
    positive_float,
    positive_int,
    seed_range,
)
from comocavs_sumo.learning.backbone_names import BACKBONE_NAMES
from comocavs_sumo.learning.seeds import expert_seeds, seed_children, seed_dir

EVAL_SCENARIOS = ("default", "dense", "mixed_speeds", "corner_dense_crawling")
"""``--eval-scenarios``' default: scenarios of the suite where the taught stack's speed differs most from its
teacher's and from LC2013's."""
EVAL_SEEDS = (900, 901)
"""``--eval-seeds``' default: scenario seeds that no committed report uses."""


def _training_out(args: argparse.Namespace, out: Path, resume: bool) -> Path:
    """The output folder of a training run; refuses to resume nothing or to overwrite silently."""
    # Heavy (torch, SB3): imported when used.
    from comocavs_sumo.learning.checkpoints import MODEL_FILE, latest_checkpoint
    from comocavs_sumo.learning.training import INIT_WITH_RESUME

    if args.init is not None and args.resume:  # before the resume checks below, which it makes moot
        raise ComocavsError(INIT_WITH_RESUME)
    if resume and not latest_checkpoint(out).is_file():
        raise ComocavsError(f"--resume: no checkpoint to resume from in {latest_checkpoint(out).parent}")
    if not resume and (out / MODEL_FILE).exists() and not args.overwrite:
        raise ComocavsError(
            f"{out / MODEL_FILE} exists; pass --resume to continue it, --overwrite to train a new one, or --out DIR"
        )
    return out


def _with_training_overrides(cfg: Any, args: argparse.Namespace, **changes: Any) -> Any:
    """A training config with the shared CLI overrides (--workers, --seed) and command-specific ``changes``."""
    return dataclasses.replace(
        cfg,
        **changes,
        ppo=cfg.ppo if args.workers is None else dataclasses.replace(cfg.ppo, n_workers=args.workers),
        seed=cfg.seed if args.seed is None else args.seed,
    )


def _run_training(
    kind: str, cfg: Any, args: argparse.Namespace, what: str, for_seed: Callable[[Any, int], Any] | None = None
) -> int:
    """Train a policy of ``kind`` with the shared CLI arguments (with ``--seeds``, one per seed into ``seed<S>/``
    folders of the output folder, one after the other), draw each one's learning curve and report what it wrote.
    ``for_seed(cfg, seed)`` gives a training seed's config (the gate's: its experts of the same seed)."""
    from comocavs_sumo.learning.kinds import default_out_dir  # heavy: imported when used

    out = args.out if args.out is not None else default_out_dir(kind, cfg)
    configure = for_seed or (lambda c, _: c)
    if args.seeds is None:
        return _train_one(
            kind, configure(cfg, cfg.seed), args, what, _training_out(args, out, args.resume), args.resume
        )
    if len(set(args.seeds)) != len(args.seeds):
        raise ComocavsError(f"--seeds {' '.join(map(str, args.seeds))} repeats a seed; give each seed once")
    configs = {seed: configure(dataclasses.replace(cfg, seed=seed), seed) for seed in args.seeds}
    # --resume continues the seeds that have a checkpoint and starts the others (a stop left them unstarted)
    resumes = {seed: args.resume and _has_checkpoint(seed_dir(out, seed)) for seed in args.seeds}
    if args.resume and not any(resumes.values()):
        raise ComocavsError(f"--resume: no checkpoint to resume from in any {out}/seed<S>/checkpoints")
    outs = {seed: _training_out(args, seed_dir(out, seed), resumes[seed]) for seed in args.seeds}  # before training
    for seed, seed_out in outs.items():
        _train_one(kind, configs[seed], args, f"{what}, training seed {seed}", seed_out, resumes[seed])
    return 0


def _has_checkpoint(out: Path) -> bool:
    from comocavs_sumo.learning.checkpoints import latest_checkpoint  # heavy: imported when used

    return latest_checkpoint(out).is_file()


def _train_one(kind: str, cfg: Any, args: argparse.Namespace, what: str, out: Path, resume: bool) -> int:
    from comocavs_sumo.learning.kinds import train  # heavy: imported when used
    from comocavs_sumo.viz.curves import save_training_curve

    evaluator = None
    if args.eval_every:
        from comocavs_sumo.evaluation.during_training import FixedScenarioEvaluation

        evaluator = FixedScenarioEvaluation(
            kind, args.eval_scenarios, args.eval_seeds, args.eval_steps, lane=getattr(args, "lane", None),
            net_dir=args.net_dir, map_path=args.map,
        )  # fmt: skip
    report = train(
        kind,
        cfg,
        out,
        total_steps=args.total_steps,
        resume=resume,
        progress=not args.no_progress,
        command=command_line(),
        net_dir=args.net_dir,
        map_path=args.map,
        init=args.init,
        evaluator=evaluator,
        eval_every=args.eval_every or 1,
    )
    save_training_curve(
        report.curve_path, report.out_dir / "training_curve.png", f"{report.title} ({report.num_timesteps} transitions)"
    )
    print(
        f"trained {what}: {report.num_timesteps} transitions in {report.wall_s:.0f} s "
        f"({report.env_steps_per_s:.0f}/s incl. updates); wrote {report.model_path}"
    )
    return 0


def train_expert_command(args: argparse.Namespace) -> int:
    from comocavs_sumo.learning.kinds import load_config  # heavy: imported when used

    cfg = load_config("expert", args.config, preset=args.preset)
    cfg = _with_training_overrides(cfg, args, env=cfg.env.replace(lane=args.lane))
    return _run_training("expert", cfg, args, f"the lane-{args.lane} expert")


def train_gate_command(args: argparse.Namespace) -> int:
    from comocavs_sumo.learning.kinds import load_config  # heavy: imported when used

    cfg = load_config("gate", args.config, preset=args.preset)
    env = cfg.env
    if args.safety_threshold is not None:
        env = dataclasses.replace(env, safety_threshold=args.safety_threshold)
    if args.experts is not None:
        env = dataclasses.replace(env, experts_dir=portable_path(args.experts))
    cfg = _with_training_overrides(cfg, args, env=env, backbone=args.backbone or cfg.backbone)
    experts = expert_seeds(cfg.env.experts_path())

    def on_experts_of_seed(c: Any, seed: int) -> Any:
        """A folder of expert seeds: training seed S trains on the experts of seed S."""
        if seed not in experts:
            raise ComocavsError(
                f"training seed {seed}: the experts in {cfg.env.experts_path()} have seeds "
                f"{' '.join(map(str, experts))}; allowed: a training seed among them (gate seed S on experts seed S)"
            )
        return dataclasses.replace(c, env=dataclasses.replace(c.env, experts_seed=seed))

    return _run_training(
        "gate",
        cfg,
        args,
        f"the {cfg.backbone} gate (safety threshold {cfg.env.safety_threshold:g} m)",
        on_experts_of_seed if experts else None,
    )


def train_monolithic_command(args: argparse.Namespace) -> int:
    from comocavs_sumo.learning.kinds import load_config  # heavy: imported when used

    cfg = load_config("monolithic", args.config, preset=args.preset)
    env = (
        cfg.env
        if args.safety_threshold is None
        else dataclasses.replace(cfg.env, safety_threshold=args.safety_threshold)
    )
    cfg = _with_training_overrides(cfg, args, env=env)
    return _run_training("monolithic", cfg, args, "the monolithic policy")


def _add_seed_args(p: argparse.ArgumentParser, seeds_help: str) -> None:
    """``--seed S`` or ``--seeds S1 S2 ...`` (one run per training seed)."""
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=non_negative_int, default=None, help="training seed (default: the config's)")
    seeds.add_argument("--seeds", type=seed_range, action=JoinSeedRanges, nargs="+", default=None, help=seeds_help)


def _add_training_args(p: argparse.ArgumentParser, config: Path, out_default: str) -> None:
    """Flags shared by the training commands (the config from the project's data, the outputs from the working
    directory)."""
    p.add_argument("--config", type=Path, default=config, help="training YAML (default: %(default)s)")
    p.add_argument("--preset", default=None, help="a named preset under `presets:` in the YAML")
    p.add_argument(
        "--total-steps",
        type=positive_int,
        default=None,
        help="transitions to train (default: ppo.n_iters x ppo.frames_per_batch)",
    )
    _add_seed_args(
        p,
        "train one policy per training seed (numbers or ranges A-B), each into <out>/seed<S>/: a folder that "
        "evaluate and compare take as one variant (--checkpoint <out>)",
    )
    p.add_argument(
        "--workers",
        type=non_negative_int,
        default=None,
        help="SUMO worker processes (default: the config's ppo.n_workers)",
    )
    p.add_argument("--out", type=Path, default=None, help=f"output directory (default: {out_default})")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in <out>/checkpoints/")
    p.add_argument("--overwrite", action="store_true", help="replace an existing trained model in <out>")
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        metavar="MODEL.zip",
        help="start from this trained policy's weights (same kind, lane and observation schema): fine-tuning",
    )
    p.add_argument(
        "--eval-every",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="evaluate the deterministic policy at the start, every N iterations and at the end, on fixed scenarios "
        "against LC2013, into <out>/evaluation_curve.csv and <out>/evaluations/ (default: 0, none)",
    )
    p.add_argument(
        "--eval-scenarios",
        nargs="+",
        choices=scenario_names(),
        default=list(EVAL_SCENARIOS),
        metavar="NAME",
        help="the suite's scenarios of those evaluations (default: %(default)s)",
    )
    p.add_argument(
        "--eval-seeds",
        type=seed_range,
        action=JoinSeedRanges,
        nargs="+",
        default=list(EVAL_SEEDS),
        help="their scenario seeds, numbers or ranges A-B (default: 900 901, which no report uses)",
    )
    p.add_argument("--eval-steps", type=positive_int, default=1000, help="their steps per seed (default: %(default)s)")
    add_net_args(p)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-expert", help="train the low-level expert of one lane with SB3 PPO")
    p.add_argument("--lane", type=int, choices=(0, 1), required=True, help="the expert's target lane")
    _add_training_args(p, TRAINING_CONFIG_DIR / "expert.yaml", "training/checkpoints/expert_lane<L>")
    p.set_defaults(func=train_expert_command, outputs_as_they_come=True)

    p = sub.add_parser(
        "train-gate", help="train the high-level gate (lane decisions over the frozen experts) with SB3 PPO"
    )
    p.add_argument(
        "--backbone",
        choices=sorted(BACKBONE_NAMES),
        default=None,
        help="feature extractor (default: the config's, transformer)",
    )
    p.add_argument(
        "--safety-threshold",
        type=positive_float,
        default=None,
        help="risky-lane distance in m (default: the config's, 1.0)",
    )
    p.add_argument(
        "--experts",
        type=Path,
        default=None,
        help="folder with expert_lane0/ and expert_lane1/, each a run or a folder of training seeds (then gate seed S "
        "trains on experts seed S) (default: training/checkpoints)",
    )
    _add_training_args(p, TRAINING_CONFIG_DIR / "gate.yaml", "training/checkpoints/gate_<backbone>_t<threshold>")
    p.set_defaults(func=train_gate_command, outputs_as_they_come=True)

    p = sub.add_parser(
        "train-monolithic",
        help="train the monolithic baseline (one policy, continuous speed and steering, no gate) with SB3 PPO",
    )
    p.add_argument(
        "--safety-threshold",
        type=positive_float,
        default=None,
        help="risky-lane distance in m (default: the config's, 1.0)",
    )
    _add_training_args(p, TRAINING_CONFIG_DIR / "monolithic.yaml", "training/checkpoints/monolithic")
    p.set_defaults(func=train_monolithic_command, outputs_as_they_come=True)

    p = sub.add_parser(
        "imitate",
        help="teach CDGMP's lane experts and gate the rule driver's decisions and motion in CDGMP's own loop (DAgger)",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=TRAINING_CONFIG_DIR / "imitation.yaml",
        help="imitation YAML (default: %(default)s)",
    )
    p.add_argument("--preset", default=None, help="a named preset under `presets:` in the YAML")
    p.add_argument("--backbone", choices=sorted(BACKBONE_NAMES), default=None, help="the gate's feature extractor")
    p.add_argument("--safety-threshold", type=positive_float, default=None, help="the gate's risky-lane distance in m")
    _add_seed_args(
        p,
        "one run per training seed (numbers or ranges A-B), each into <out>/seed<S>/ (evaluate --checkpoint "
        "<out>/seed*/gate_<backbone>_t<threshold>/model.zip runs their gates, each with its experts, as one variant)",
    )
    p.add_argument(
        "--experts",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep these lane experts (expert_lane0/, expert_lane1/; a folder of seed<S>/ folders: each training "
        "seed's own) and teach only the gate, into <out>/gate_<backbone>_t<threshold>/ with its data and log "
        "(default: teach the experts too)",
    )
    p.add_argument("--workers", type=positive_int, default=None, help="episode processes (default: the config's)")
    p.add_argument(
        "--out", type=Path, default=None, help=f"output directory (default: {TRAINED_OUT_DIR / 'imitation'})"
    )
    p.add_argument("--resume", action="store_true", help="continue a stopped run from its last whole round")
    p.add_argument("--overwrite", action="store_true", help="start a new run in an <out> that holds one")
    add_net_args(p)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=imitate_command, outputs_as_they_come=True)


def _seed_experts(experts: Path | None, seed: int) -> str | None:
    """The experts folder a training seed's gate-only run keeps: ``experts`` itself, or its ``seed<S>/`` when it is
    a folder of seeds (what imitate --seeds writes)."""
    if experts is None:
        return None
    if seed_children(experts):
        folder = seed_dir(experts, seed)
        if not folder.is_dir():
            have = " ".join(p.name for p in seed_children(experts))
            raise ComocavsError(f"--experts {experts} has no {folder.name}/ for training seed {seed}; it has: {have}")
        experts = folder
    return portable_path(experts)


def imitate_command(args: argparse.Namespace) -> int:
    from comocavs_sumo.learning.imitation import load_imitation_config, run_imitation  # heavy: imported when used

    if args.resume and args.overwrite:
        raise ComocavsError("--resume continues a run, --overwrite starts a new one: give one of them")
    out = args.out if args.out is not None else TRAINED_OUT_DIR / "imitation"
    seeds = args.seeds if args.seeds is not None else [args.seed]
    overrides = {"backbone": args.backbone, "safety_threshold": args.safety_threshold, "n_workers": args.workers}
    configs = {
        seed: load_imitation_config(
            args.config, args.preset, seed=seed, experts_dir=_seed_experts(args.experts, seed), **overrides
        )
        for seed in seeds
    }
    for seed, cfg in configs.items():  # every seed's config is checked before the first runs
        run_out = out if args.seeds is None else seed_dir(out, seed)
        report = run_imitation(
            cfg,
            run_out,
            resume=args.resume,
            progress=not args.no_progress,
            command=command_line(),
            net_dir=args.net_dir,
            map_path=args.map,
            overwrite=args.overwrite,
        )
        print(
            f"imitation (training seed {cfg.seed}): {cfg.rounds} rounds in {report.wall_s:.0f} s; wrote {report.gate}"
        )
    return 0
