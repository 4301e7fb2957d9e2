"""The ``comocavs`` command line: build the net, simulate, (later) train, evaluate and render."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from comocavs_sumo import __version__
from comocavs_sumo.errors import ComocavsError
from comocavs_sumo.paths import MAP_PATH, SUMO_NET_DIR


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument as one line (and exit status 2)."""

    def error(self, message: str) -> None:  # noqa: D401
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; allowed: an integer >= 0")
    return value


def _positive_int(text: str) -> int:
    value = _non_negative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError("0 is not allowed; allowed: an integer >= 1")
    return value


def _cmd_build_net(args: argparse.Namespace) -> int:
    from comocavs_sumo.net_builder import build_net

    report = build_net(map_path=args.map, out_dir=args.out)
    print(f"built SUMO net in {report.files.directory}")
    for path in report.files.all():
        print(f"  {path.name}")
    print("lane centre-line lengths (lab m):")
    print(f"  lane 0 (left, outer): {report.lane_lengths[0]:.3f}")
    print(f"  lane 1 (right, inner): {report.lane_lengths[1]:.3f}")
    print(f"  dashed centre line:    {report.centre_length:.3f}")
    return 0


def _scenario_from_args(args: argparse.Namespace, controllers: list[str] | None = None):
    """The scenario from --config and the count flags; a controller's own defaults (e.g. experts: no slow vehicles) apply when unset."""
    from comocavs_sumo.config import load_scenario
    from comocavs_sumo.controllers import controller_class

    overrides: dict = {}
    for name in controllers or []:
        overrides.update(controller_class(name).scenario_defaults)
    given = {"n_cavs": args.n_cavs, "n_slow": args.n_slow}
    return load_scenario(args.config, **{**overrides, **{k: v for k, v in given.items() if v is not None}})


def _options_from_args(args: argparse.Namespace):
    from comocavs_sumo.controllers import ControllerOptions

    return ControllerOptions(backbone=args.backbone, checkpoint=args.checkpoint, lane=args.lane)


def _check_outputs(*paths: Path | None) -> None:
    """Refuse unwritable outputs before a long run, not after it."""
    from comocavs_sumo.io import check_output_path

    for path in paths:
        if path is not None:
            check_output_path(path)


def _check_seeds(seeds: list[int]) -> None:
    if len(set(seeds)) != len(seeds):
        raise ComocavsError(f"--seeds {' '.join(map(str, seeds))} repeats a seed; give each seed once")


def _cmd_simulate(args: argparse.Namespace) -> int:
    from comocavs_sumo.evaluation import evaluate

    _check_outputs(args.json)
    cfg = _scenario_from_args(args, [args.controller])
    seed = cfg.seed if args.seed is None else args.seed
    result = evaluate(args.controller, cfg, [seed], args.steps, _options_from_args(args), net_dir=args.net_dir, map_path=args.map, progress=not args.no_progress)
    print(result.table())
    if args.json:
        from comocavs_sumo.io import write_json_atomic

        write_json_atomic(args.json, result.to_dict())
        print(f"wrote {args.json}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from comocavs_sumo.evaluation import evaluate

    _check_seeds(args.seeds)
    _check_outputs(args.json, args.trace)
    cfg = _scenario_from_args(args, [args.controller])
    result = evaluate(
        args.controller, cfg, args.seeds, args.steps, _options_from_args(args),
        net_dir=args.net_dir, map_path=args.map, trace_path=args.trace, progress=not args.no_progress, workers=args.workers,
    )
    print(result.table())
    if args.json:
        from comocavs_sumo.io import write_json_atomic

        write_json_atomic(args.json, result.to_dict())
        print(f"wrote {args.json}")
    if args.trace:
        print(f"wrote {args.trace}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from comocavs_sumo.controllers import controller_class
    from comocavs_sumo.evaluation import compare, comparison_markdown, comparison_text

    _check_seeds(args.seeds)
    _check_outputs(args.json, args.markdown, args.plot)
    if len(set(args.controllers)) != len(args.controllers):
        raise ComocavsError(f"--controllers {' '.join(args.controllers)} names a controller twice")
    for name in args.controllers:
        controller_class(name)  # unknown names fail before any run
    if args.plot is not None:
        from comocavs_sumo.render import check_picture_path

        check_picture_path(args.plot, (".png",))
    cfg = _scenario_from_args(args)
    options = _options_from_args(args)
    per_controller = {name: options if set(options.given()) <= controller_class(name).accepts else None for name in args.controllers}
    results = compare(args.controllers, cfg, args.seeds, args.steps, per_controller, net_dir=args.net_dir, map_path=args.map,
                      progress=not args.no_progress, workers=args.workers)
    print(comparison_text(results))
    if args.json:
        from comocavs_sumo.io import write_json_atomic

        write_json_atomic(args.json, {"seeds": args.seeds, "steps": args.steps, "results": [r.to_dict() for r in results]})
        print(f"wrote {args.json}")
    if args.markdown:
        from comocavs_sumo.io import write_text_atomic

        write_text_atomic(args.markdown, comparison_markdown(results))
        print(f"wrote {args.markdown}")
    if args.plot:
        from comocavs_sumo.render import save_comparison_plot

        save_comparison_plot(results, args.plot)
        print(f"wrote {args.plot}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from comocavs_sumo.render import ANIMATION_SUFFIXES, IMAGE_SUFFIXES, check_picture_path, record_frames, save_animation, save_frame
    from comocavs_sumo.track import load_track

    out = check_picture_path(args.out, IMAGE_SUFFIXES + ANIMATION_SUFFIXES)
    _check_outputs(out)
    still = out.suffix.lower() in IMAGE_SUFFIXES
    if args.frame is not None and not still:
        raise ComocavsError(f"--frame picks the step of a .png; {out.name} is an animation (use --every to thin its frames)")
    frame = args.steps if args.frame is None else args.frame
    if frame > args.steps:
        raise ComocavsError(f"--frame {frame} is after the last step; allowed: 1..--steps ({args.steps})")
    wanted = [frame] if still else list(range(args.every, args.steps + 1, args.every))
    if not wanted:
        raise ComocavsError(f"--every {args.every} is larger than --steps {args.steps}: the animation would have no frames")
    cfg = _scenario_from_args(args, [args.controller])
    frames, result = record_frames(args.controller, cfg, args.seed, args.steps, wanted, _options_from_args(args),
                                   net_dir=args.net_dir, map_path=args.map, progress=not args.no_progress)
    title = f"{result.controller}{f' ({result.backbone})' if result.backbone else ''}, seed {args.seed}"
    track = load_track(args.map)
    if still:
        save_frame(track, frames[0], title, out)
    else:
        save_animation(track, frames, title, out, fps=args.fps)
    print(result.table())
    print(f"wrote {out} ({len(frames)} frame(s))")
    return 0


def _cmd_time_space(args: argparse.Namespace) -> int:
    from comocavs_sumo.render import check_picture_path, save_time_space
    from comocavs_sumo.trace import read_trace
    from comocavs_sumo.track import load_track

    out = check_picture_path(args.out, (".png",))
    _check_outputs(out)
    trace = read_trace(args.trace)
    seed = int(trace.seed[0]) if args.seed is None and len(trace.seed) else args.seed
    save_time_space(load_track(args.map), trace, 0 if seed is None else seed, out)
    print(f"wrote {out}")
    return 0


def _training_out(args: argparse.Namespace, default: Path) -> Path:
    """The output folder of a training command; refuses to resume nothing or to overwrite silently."""
    out = args.out if args.out is not None else default
    if args.resume and not (out / "checkpoints" / "latest.zip").is_file():
        raise ComocavsError(f"--resume: no checkpoint to resume from in {out / 'checkpoints'}")
    if not args.resume and (out / "model.zip").exists() and not args.overwrite:
        raise ComocavsError(f"{out / 'model.zip'} exists; pass --resume to continue it, --overwrite to train a new one, or --out DIR")
    return out


def _add_training_args(p: argparse.ArgumentParser, config: str, out_default: str) -> None:
    """Flags shared by the training commands."""
    p.add_argument("--config", type=Path, default=Path(config), help="training YAML (default: %(default)s)")
    p.add_argument("--preset", default=None, help="a named preset under `presets:` in the YAML")
    p.add_argument("--total-steps", type=_positive_int, default=None, help="transitions to train (default: ppo.n_iters x ppo.frames_per_batch)")
    p.add_argument("--seed", type=_non_negative_int, default=None, help="training seed (default: the config's)")
    p.add_argument("--workers", type=_non_negative_int, default=None, help="SUMO worker processes (default: the config's ppo.n_workers)")
    p.add_argument("--out", type=Path, default=None, help=f"output directory (default: {out_default})")
    p.add_argument("--resume", action="store_true", help="continue from <out>/checkpoints/latest.zip")
    p.add_argument("--overwrite", action="store_true", help="replace an existing trained model in <out>")
    p.add_argument("--net-dir", type=Path, default=SUMO_NET_DIR, help="SUMO net directory (default: %(default)s)")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _with_training_overrides(cfg, args: argparse.Namespace, **changes):
    """A training config with the shared CLI overrides (--workers, --seed) and command-specific ``changes``."""
    import dataclasses

    return dataclasses.replace(
        cfg, **changes,
        ppo=cfg.ppo if args.workers is None else dataclasses.replace(cfg.ppo, n_workers=args.workers),
        seed=cfg.seed if args.seed is None else args.seed,
    )


def _command_line() -> str:
    """The command as typed, recorded beside trained policies."""
    import shlex

    return "comocavs " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _run_training(train, cfg, args: argparse.Namespace, out: Path, what: str) -> int:
    """Run a training function with the shared CLI arguments and report what it wrote."""
    report = train(cfg, out, total_steps=args.total_steps, resume=args.resume, progress=not args.no_progress,
                   command=_command_line(), net_dir=args.net_dir, map_path=args.map)
    print(f"trained {what}: {report.num_timesteps} transitions in {report.wall_s:.0f} s "
          f"({report.env_steps_per_s:.0f}/s incl. updates); wrote {report.model_path}")
    return 0


def _cmd_train_expert(args: argparse.Namespace) -> int:
    from comocavs_sumo.training import CHECKPOINT_DIR, load_expert_training_config, train_expert

    cfg = load_expert_training_config(args.config, preset=args.preset)
    cfg = _with_training_overrides(cfg, args, env=cfg.env.replace(lane=args.lane))
    out = _training_out(args, CHECKPOINT_DIR / f"expert_lane{args.lane}")
    return _run_training(train_expert, cfg, args, out, f"the lane-{args.lane} expert")


def _cmd_bench(args: argparse.Namespace) -> int:
    from comocavs_sumo.bench import bench_table, run_bench

    _check_outputs(args.json)
    result = run_bench(quick=args.quick, progress=None if args.no_progress else lambda msg: print(f"bench: {msg} ...", file=sys.stderr))
    print(bench_table(result))
    if args.json:
        from comocavs_sumo.io import write_json_atomic

        write_json_atomic(args.json, result)
        print(f"wrote {args.json}")
    return 0


def _cmd_train_gate(args: argparse.Namespace) -> int:
    import dataclasses

    from comocavs_sumo.training import CHECKPOINT_DIR, load_gate_training_config, train_gate

    cfg = load_gate_training_config(args.config, preset=args.preset)
    env = cfg.env
    if args.safety_threshold is not None:
        env = dataclasses.replace(env, safety_threshold=args.safety_threshold)
    if args.experts is not None:
        env = dataclasses.replace(env, experts_dir=str(args.experts.resolve()))
    cfg = _with_training_overrides(cfg, args, env=env, backbone=args.backbone or cfg.backbone)
    out = _training_out(args, CHECKPOINT_DIR / f"gate_{cfg.backbone}_t{cfg.env.safety_threshold:g}")
    return _run_training(train_gate, cfg, args, out, f"the {cfg.backbone} gate (safety threshold {cfg.env.safety_threshold:g} m)")


def _cmd_train_monolithic(args: argparse.Namespace) -> int:
    import dataclasses

    from comocavs_sumo.training import CHECKPOINT_DIR, load_monolithic_training_config, train_monolithic

    cfg = load_monolithic_training_config(args.config, preset=args.preset)
    env = cfg.env if args.safety_threshold is None else dataclasses.replace(cfg.env, safety_threshold=args.safety_threshold)
    cfg = _with_training_overrides(cfg, args, env=env)
    out = _training_out(args, CHECKPOINT_DIR / "monolithic")
    return _run_training(train_monolithic, cfg, args, out, "the monolithic policy")


def _cmd_tables(args: argparse.Namespace) -> int:
    from comocavs_sumo.config import load_scenario
    from comocavs_sumo.io import write_json_atomic, write_text_atomic
    from comocavs_sumo.render import save_reward_curves, save_tables_plot
    from comocavs_sumo.tables import check_table_checkpoints, make_tables, tables_markdown, training_runs

    _check_seeds(args.seeds)
    if args.out_dir.exists() and not args.out_dir.is_dir():
        raise ComocavsError(f"--out-dir {args.out_dir} is a file; give a folder")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    paths = {suffix: args.out_dir / f"tables.{suffix}" for suffix in ("md", "json", "png")}
    paths["curves"] = args.out_dir / "gate_training_rewards.png"
    _check_outputs(*paths.values())
    check_table_checkpoints(args.checkpoints)
    cfg = load_scenario(args.config)
    tables = make_tables(cfg, args.seeds, args.steps, workers=args.workers, checkpoints_dir=args.checkpoints, net_dir=args.net_dir,
                         map_path=args.map, progress=not args.no_progress,
                         announce=None if args.no_progress else lambda key: print(f"tables: evaluating {key} ...", file=sys.stderr))
    markdown = tables_markdown(tables, _command_line())
    print(markdown)
    write_text_atomic(paths["md"], markdown)
    write_json_atomic(paths["json"], tables.to_dict())
    save_tables_plot(tables, paths["png"])
    save_reward_curves(training_runs(args.checkpoints), paths["curves"])
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed: a number > 0")
    return value


def _add_run_args(p: argparse.ArgumentParser, *, steps: int = 2000) -> None:
    """Scenario, net and controller-option flags shared by every command that runs the simulation."""
    p.add_argument("--steps", type=_positive_int, default=steps, help="simulation steps per seed (default: %(default)s)")
    p.add_argument("--n-cavs", type=_non_negative_int, default=None, help="number of CAVs (default: the config's, 6)")
    p.add_argument("--n-slow", type=_non_negative_int, default=None, help="number of slow vehicles (default: the config's, 3)")
    p.add_argument("--config", type=Path, default=None, help="scenario YAML (e.g. training/configs/scenario.yaml)")
    p.add_argument("--backbone", default=None, help="gate backbone, for learned controllers")
    p.add_argument("--checkpoint", type=Path, default=None, help="policy checkpoint, for learned controllers")
    p.add_argument("--lane", type=int, choices=(0, 1), default=None, help="target lane, for a single expert")
    p.add_argument("--net-dir", type=Path, default=SUMO_NET_DIR, help="SUMO net directory (default: %(default)s)")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def build_parser() -> argparse.ArgumentParser:
    from comocavs_sumo.controllers import CONTROLLERS

    names = sorted(CONTROLLERS)
    parser = _Parser(prog="comocavs", description="CoMoCAVs / CDGMP on a SUMO co-simulation of the CPM Lab ring.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("build-net", help="regenerate sumo_net/ from the CPM Lab map with netconvert")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")
    p.add_argument("--out", type=Path, default=SUMO_NET_DIR, help="output directory (default: %(default)s)")
    p.set_defaults(func=_cmd_build_net)

    p = sub.add_parser("simulate", help="run a controller on one seed and print what happened")
    p.add_argument("--controller", default="rule", choices=names, help="who drives the CAVs (default: %(default)s)")
    p.add_argument("--seed", type=_non_negative_int, default=None, help="scenario seed (default: the config's, 0)")
    p.add_argument("--json", type=Path, default=None, help="also write the result as JSON (atomically)")
    _add_run_args(p)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("evaluate", help="collisions, speed and lane changes of a controller over seeds (the paper's protocol)")
    p.add_argument("--controller", required=True, choices=names, help="who drives the CAVs")
    p.add_argument("--seeds", type=_non_negative_int, nargs="+", default=[0, 1, 2, 3, 4, 5], help="scenario seeds (default: 0 1 2 3 4 5)")
    p.add_argument("--json", type=Path, default=None, help="write the results as JSON (atomically)")
    p.add_argument("--trace", type=Path, default=None, help="write one CSV row per vehicle per step (atomically)")
    p.add_argument("--workers", type=_positive_int, default=1, help="run seeds in this many processes (same numbers; default: %(default)s)")
    _add_run_args(p)
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("compare", help="several controllers on the same seeds, side by side")
    p.add_argument("--controllers", required=True, nargs="+", choices=names, help="controllers to compare")
    p.add_argument("--seeds", type=_non_negative_int, nargs="+", default=[0, 1, 2, 3, 4, 5], help="scenario seeds (default: 0 1 2 3 4 5)")
    p.add_argument("--json", type=Path, default=None, help="write all results as JSON (atomically)")
    p.add_argument("--markdown", type=Path, default=None, help="write the side-by-side table as Markdown (atomically)")
    p.add_argument("--plot", type=Path, default=None, help="write bar charts of the comparison (.png)")
    p.add_argument("--workers", type=_positive_int, default=1, help="run seeds in this many processes (same numbers; default: %(default)s)")
    _add_run_args(p)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("render", help="draw the ring from above: one frame (.png) or an animation (.gif, .mp4)")
    p.add_argument("--controller", default="rule", choices=names, help="who drives the CAVs (default: %(default)s)")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="scenario seed (default: %(default)s)")
    p.add_argument("--out", type=Path, required=True, help="output file: .png, .gif or .mp4")
    p.add_argument("--frame", type=_positive_int, default=None, help="the step a .png shows (default: the last)")
    p.add_argument("--every", type=_positive_int, default=1, help="animate every N-th step (default: %(default)s)")
    p.add_argument("--fps", type=_positive_int, default=10, help="animation frames per second (default: %(default)s)")
    _add_run_args(p, steps=200)
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("train-expert", help="train the low-level expert of one lane with SB3 PPO")
    p.add_argument("--lane", type=int, choices=(0, 1), required=True, help="the expert's target lane")
    _add_training_args(p, "training/configs/expert.yaml", "training/checkpoints/expert_lane<L>")
    p.set_defaults(func=_cmd_train_expert)

    from comocavs_sumo.backbones import BACKBONES

    p = sub.add_parser("train-gate", help="train the high-level gate (lane decisions over the frozen experts) with SB3 PPO")
    p.add_argument("--backbone", choices=sorted(BACKBONES), default=None, help="feature extractor (default: the config's, transformer)")
    p.add_argument("--safety-threshold", type=_positive_float, default=None, help="risky-lane distance in m (default: the config's, 1.0)")
    p.add_argument("--experts", type=Path, default=None, help="folder with expert_lane0/ and expert_lane1/ (default: training/checkpoints)")
    _add_training_args(p, "training/configs/gate.yaml", "training/checkpoints/gate_<backbone>_t<threshold>")
    p.set_defaults(func=_cmd_train_gate)

    p = sub.add_parser("train-monolithic", help="train the monolithic baseline (one policy, continuous speed and steering, no gate) with SB3 PPO")
    p.add_argument("--safety-threshold", type=_positive_float, default=None, help="risky-lane distance in m (default: the config's, 1.0)")
    _add_training_args(p, "training/configs/monolithic.yaml", "training/checkpoints/monolithic")
    p.set_defaults(func=_cmd_train_monolithic)

    p = sub.add_parser("tables", help="the paper's two result tables (by gate backbone, by safety threshold) with the baselines, re-measured")
    p.add_argument("--seeds", type=_non_negative_int, nargs="+", default=[0, 1, 2, 3, 4, 5], help="scenario seeds (default: 0 1 2 3 4 5)")
    p.add_argument("--steps", type=_positive_int, default=2000, help="simulation steps per seed (default: %(default)s)")
    p.add_argument("--workers", type=_positive_int, default=2, help="run seeds in this many processes (same numbers; default: %(default)s)")
    p.add_argument("--config", type=Path, default=None, help="scenario YAML (default: the built-in default scenario)")
    p.add_argument("--checkpoints", type=Path, default=None, help="folder with gate_<backbone>_t<threshold>/ and monolithic/ (default: training/checkpoints)")
    p.add_argument("--out-dir", type=Path, default=Path("training/reports"), help="where tables.md/.json/.png and gate_training_rewards.png go (default: %(default)s)")
    p.add_argument("--net-dir", type=Path, default=SUMO_NET_DIR, help="SUMO net directory (default: %(default)s)")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.set_defaults(func=_cmd_tables)

    p = sub.add_parser("bench", help="environment throughput against the bare SUMO loop, scaling, latency, memory")
    p.add_argument("--quick", action="store_true", help="short repeats (under a minute)")
    p.add_argument("--json", type=Path, default=None, help="write the results as JSON (atomically)")
    p.add_argument("--no-progress", action="store_true", help="do not report which part is running")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("time-space", help="time-space diagram of a trace (arc length vs time per lane, coloured by speed)")
    p.add_argument("--trace", type=Path, required=True, help="trace CSV written by `comocavs evaluate --trace`")
    p.add_argument("--out", type=Path, required=True, help="output .png")
    p.add_argument("--seed", type=_non_negative_int, default=None, help="which seed of the trace (default: the first)")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")
    p.set_defaults(func=_cmd_time_space)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ComocavsError as exc:
        print(f"comocavs: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("comocavs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
