"""``comocavs tune-lc2013``: search LC2013's parameters for ``sumo-lc2013-tuned`` (one set for every scenario)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from comocavs_sumo.base.config import scenario_path
from comocavs_sumo.base.io import write_text_atomic
from comocavs_sumo.base.paths import LC2013_TUNED_PATH
from comocavs_sumo.cli.args import (
    add_net_args,
    add_suite_scope_args,
    add_workers_arg,
    check_outputs,
    check_seeds,
    command_line,
    non_negative_int,
    positive_int,
)
from comocavs_sumo.cli.output import report_written, write_output


def tune_command(args: argparse.Namespace) -> int:
    # Optuna: imported when used.
    from comocavs_sumo.evaluation.lc2013_search import (
        best_trial,
        search_lc2013,
        search_markdown,
        search_report,
        tuned_yaml,
    )

    check_seeds(args.seeds)
    check_outputs(args.out, args.json, args.markdown)
    for name in args.scenarios:
        scenario_path(name)

    def announce(t) -> None:
        if not args.no_progress:
            print(
                f"tune-lc2013: trial {t.number}: speed x{t.speed_ratio:.3f}, collisions above the default's "
                f"{t.excess_collisions:.2f}",
                file=sys.stderr,
            )

    trials = search_lc2013(
        args.scenarios, args.seeds, args.steps, args.trials, args.sampler_seed, args.workers, args.net_dir, args.map,
        announce,
    )  # fmt: skip
    command = command_line()
    table = search_markdown(trials, command)
    print(table)
    write_output(args.json, search_report(trials, command, args.seeds, args.steps))
    write_output(args.markdown, table)
    write_text_atomic(args.out, tuned_yaml(best_trial(trials), command))
    report_written(args.out)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune-lc2013",
        help="search LC2013's parameters (Optuna TPE) for the sumo-lc2013-tuned baseline, one set for every scenario",
    )
    p.add_argument(
        "--trials", type=positive_int, default=24, help="trials, the first the defaults (default: %(default)s)"
    )
    p.add_argument("--sampler-seed", type=non_negative_int, default=0, help="the TPE sampler's seed (default: 0)")
    add_suite_scope_args(p)
    add_workers_arg(p, default=2)
    p.add_argument(
        "--out", type=Path, default=LC2013_TUNED_PATH, help="the best parameters, as YAML (default: %(default)s)"
    )
    p.add_argument("--json", type=Path, default=None, help="write every trial as JSON (atomically)")
    p.add_argument("--markdown", type=Path, default=None, help="write the trials' table as Markdown (atomically)")
    add_net_args(p)
    p.add_argument("--no-progress", action="store_true", help="say nothing while trials run")
    p.set_defaults(func=tune_command, outputs_as_they_come=True)
