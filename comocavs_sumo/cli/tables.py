"""``comocavs tables``: the paper's two result tables, re-measured beside the baselines."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from comocavs_sumo.base.config import load_scenario
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import write_json_atomic, write_text_atomic
from comocavs_sumo.cli.args import (
    add_net_args,
    add_ray_arg,
    add_scenario_args,
    add_seeds_arg,
    add_workers_arg,
    check_outputs,
    check_seeds,
    command_line,
    positive_int,
    ray_context,
    require_cavs,
    scenario_file,
)


def tables_command(args: argparse.Namespace) -> int:
    # Heavy (torch, matplotlib, tensorboard): imported when used.
    from comocavs_sumo.evaluation.tables import check_table_checkpoints, make_tables, tables_markdown, training_runs
    from comocavs_sumo.viz.charts import save_tables_plot
    from comocavs_sumo.viz.curves import save_reward_curves

    check_seeds(args.seeds)
    if args.out_dir.exists() and not args.out_dir.is_dir():
        raise ComocavsError(f"--out-dir {args.out_dir} is a file; give a folder")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    paths = {suffix: args.out_dir / f"tables.{suffix}" for suffix in ("md", "json", "png")}
    paths["curves"] = args.out_dir / "gate_training_rewards.png"
    check_outputs(*paths.values())
    cfg = load_scenario(scenario_file(args))
    require_cavs(cfg)
    check_table_checkpoints(args.checkpoints)
    announce = None if args.no_progress else lambda key: print(f"tables: evaluating {key} ...", file=sys.stderr)
    with ray_context(args):
        tables = make_tables(
            cfg,
            args.seeds,
            args.steps,
            workers=args.workers,
            checkpoints_dir=args.checkpoints,
            net_dir=args.net_dir,
            map_path=args.map,
            progress=not args.no_progress,
            announce=announce,
            ray=args.ray is not None,
        )
    markdown = tables_markdown(tables, command_line())
    print(markdown)
    write_text_atomic(paths["md"], markdown)
    write_json_atomic(paths["json"], tables.to_dict())
    save_tables_plot(tables, paths["png"])
    save_reward_curves(training_runs(args.checkpoints), paths["curves"])
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tables",
        help="the paper's two result tables (by gate backbone, by safety threshold) with the baselines, re-measured",
    )
    add_seeds_arg(p)
    p.add_argument("--steps", type=positive_int, default=2000, help="simulation steps per seed (default: %(default)s)")
    add_workers_arg(p, default=2)
    add_ray_arg(p)
    add_scenario_args(p)
    p.add_argument(
        "--checkpoints",
        type=Path,
        default=None,
        help="folder with imitation/seed<S>/gate_<backbone>_t1/ (the taught gates), gate_<backbone>_t<threshold>/ "
        "(v1), paper_<backbone>_t<threshold>/ and monolithic/ (default: training/checkpoints)",
    )
    p.add_argument(
        "--out-dir",
        type=Path,
        default=Path("training/reports"),
        help="where tables.md/.json/.png and gate_training_rewards.png go (default: %(default)s)",
    )
    add_net_args(p)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.set_defaults(func=tables_command)
