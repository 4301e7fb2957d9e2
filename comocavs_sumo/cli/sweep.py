"""``comocavs sweep``: a grid of training commands as Ray Tune trials, embedded on this machine or on a cluster."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from comocavs_sumo.base.paths import TRAINING_CONFIG_DIR
from comocavs_sumo.cli.args import command_line, non_negative_int

DEFAULT_GRID = TRAINING_CONFIG_DIR / "sweeps" / "paper.yaml"


def sweep_command(args: argparse.Namespace) -> int:
    # Heavy (torch, SB3, Ray): imported when used.
    from comocavs_sumo.base.cluster import ray_session
    from comocavs_sumo.learning.sweep import load_grid, run_sweep
    from comocavs_sumo.viz.curves import save_training_curve

    grid = load_grid(args.grid, args.out, args.max_failures)  # every trial's config is checked before Ray starts
    say = (lambda text: None) if args.no_progress else (lambda text: print(text, file=sys.stderr))
    with ray_session(args.address):
        rows = run_sweep(grid, args.resume, command_line(), say, verbose=0 if args.no_progress else 1)
    for row in rows:
        out = Path(row["model"]).parent
        save_training_curve(
            out / "training_curve.csv", out / "training_curve.png", f"{row['trial']} (sweep {grid.name})"
        )
    width = max(len(r["trial"]) for r in rows)
    for row in rows:
        print(f"{row['trial']:<{width}}  {row['status']}  {row['timesteps']} transitions  {row['model']}")
    log_dir = grid.log_dir
    print(f"wrote {log_dir / 'results.md'}, {log_dir / 'results.json'}; trial log {log_dir / 'trials.jsonl'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help="train a grid of policies (experts, gates, monolithic) as Ray Tune trials, here or on a cluster"
    )
    p.add_argument("--grid", type=Path, default=DEFAULT_GRID, help="the grid of trials (YAML; default: %(default)s)")
    p.add_argument(
        "--address",
        default=None,
        metavar="HOST:PORT",
        help="run on the Ray cluster whose head is there (default: an embedded Ray on this machine, loopback only)",
    )
    p.add_argument(
        "--max-failures",
        type=non_negative_int,
        default=None,
        help="retries of a failed trial, each from its last checkpoint (default: the grid's, 2)",
    )
    p.add_argument("--resume", action="store_true", help="continue a stopped sweep; finished trials are not re-run")
    p.add_argument("--out", type=Path, default=None, help="where the trials' folders land (default: the grid's `out`)")
    p.add_argument("--no-progress", action="store_true", help="hide Ray Tune's trial table")
    p.set_defaults(func=sweep_command, outputs_as_they_come=True)
