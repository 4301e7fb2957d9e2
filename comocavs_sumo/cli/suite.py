"""``comocavs suite``: every controller on every scenario of the suite, beside SUMO's LC2013."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from comocavs_sumo.base.config import scenario_path
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.cli.args import (
    CONTROLLER_KINDS,
    add_cdgmp_setting_args,
    add_net_args,
    add_ray_arg,
    add_reference_arg,
    add_suite_scope_args,
    add_workers_arg,
    cdgmp_settings,
    check_controllers,
    check_outputs,
    check_seeds,
    command_line,
    controller_name,
    ray_context,
)
from comocavs_sumo.cli.output import report_written, write_output
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.learning.backbone_names import check_backbone_name

DEFAULT_CONTROLLERS = (
    "cdgmp",
    "sumo-lc2013",
    "sumo-lc2013-tuned",
    "sumo-sl2015",
    "rule",
    "rule-shield",
    "rule-teacher",
    "rule-lc2013",
)


def suite_command(args: argparse.Namespace) -> int:
    # Heavy (torch, matplotlib): imported when used, the charts' (torch) once the arguments are checked.
    from comocavs_sumo.evaluation.suite import run_suite, suite_entries, suite_markdown, suite_text
    from comocavs_sumo.viz.figures import check_picture_path

    check_seeds(args.seeds)
    check_outputs(args.json, args.markdown, args.plot, args.profile)
    for picture in (args.plot, args.profile):
        if picture is not None:
            check_picture_path(picture, (".png",))
    check_controllers(list(args.controllers))
    if len(set(args.backbones)) != len(args.backbones):
        raise ComocavsError(f"--backbones {' '.join(args.backbones)} names a backbone twice")
    for backbone in args.backbones:
        check_backbone_name(backbone)  # unknown names fail before any run
    for name in args.scenarios:
        scenario_path(name)
    if args.checkpoints is not None and not args.checkpoints.is_dir():
        raise ComocavsError(f"--checkpoints {args.checkpoints} is not a folder")
    from comocavs_sumo.viz.charts import save_performance_profile, save_suite_plot

    announce = None if args.no_progress else lambda what: print(f"suite: {what} ...", file=sys.stderr)
    with ray_context(args):
        suite = run_suite(
            suite_entries(
                args.controllers,
                args.backbones,
                args.checkpoints,
                ControllerOptions(**cdgmp_settings(args)),
                args.reference,
            ),
            args.scenarios,
            args.seeds,
            args.steps,
            workers=args.workers,
            net_dir=args.net_dir,
            map_path=args.map,
            progress=not args.no_progress,
            announce=announce,
            ray=args.ray is not None,
            reference=args.reference,
        )
    print(suite_text(suite))
    write_output(args.json, suite.to_dict())
    write_output(args.markdown, suite_markdown(suite, command_line()))
    if args.plot is not None:
        save_suite_plot(suite, args.plot)
        report_written(args.plot)
    if args.profile is not None:
        save_performance_profile(suite, args.profile)
        report_written(args.profile)
    return 0


def suite_report_command(args: argparse.Namespace) -> int:
    from comocavs_sumo.evaluation.suite_report import with_variant

    data = load_suite_json(args.suite)
    for spec in args.add or []:
        label, _, path = spec.partition("=")
        if not (label and path):
            raise ComocavsError(f"--add {spec!r} is not LABEL=FILE")
        data = with_variant(data, load_suite_json(Path(path)), label)
    print("\n".join(suite_report(data, args.against, args.intervals)))
    return 0


def load_suite_json(path: Path) -> dict:
    """A ``comocavs suite --json`` output; anything else is one error line naming the file."""
    import json

    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise ComocavsError(f"cannot read {path}: {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ComocavsError(f"{path} is not JSON ({e}); allowed: what `comocavs suite --json` writes") from None
    if not (isinstance(data, dict) and isinstance(data.get("scenarios"), dict) and data["scenarios"]):
        raise ComocavsError(f"{path} is not a suite's results; allowed: what `comocavs suite --json` writes")
    return data


def suite_report(data: dict, against: str | None, intervals: str | None) -> list[str]:
    """The Markdown lines ``suite-report`` prints (and the documentation's suite page includes)."""
    from comocavs_sumo.evaluation.suite_report import against_table, interval_table

    try:
        return against_table(data, against) if against is not None else interval_table(data, intervals or "mean_speed")
    except (KeyError, TypeError) as e:
        raise ComocavsError(f"the suite's results lack {e}; allowed: what `comocavs suite --json` writes") from None


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "suite-report",
        help="tables of a saved suite without running it: a metric with its intervals, or every controller against one",
    )
    p.add_argument("suite", type=Path, help="a `comocavs suite --json` output")
    how = p.add_mutually_exclusive_group()
    how.add_argument(
        "--intervals",
        choices=("mean_speed", "collisions"),
        default=None,
        help="a row per scenario, a column per controller: the mean over the runs with its 95 %% interval (default: "
        "mean_speed)",
    )
    how.add_argument(
        "--against",
        default=None,
        metavar="LABEL",
        help="the aggregates over the suite (P(faster), speed ratio mean and IQM) and each scenario's speed ratio of "
        "every controller against this one of the suite's controllers, e.g. rule-teacher",
    )
    p.add_argument(
        "--add",
        action="append",
        metavar="LABEL=FILE",
        help="another suite's cdgmp (transformer) column as a column LABEL (the same scenarios, seeds and steps): a "
        "variant beside the suite's controllers; repeatable",
    )
    p.set_defaults(func=suite_report_command)

    p = sub.add_parser(
        "suite", help="every controller on every named scenario, on the same seeds, with the speed ratio to LC2013"
    )
    p.add_argument(
        "--controllers",
        nargs="+",
        type=controller_name,
        default=list(DEFAULT_CONTROLLERS),
        help=f"controllers: {CONTROLLER_KINDS} (sumo-lc2013, the reference, is added when missing; default: "
        "%(default)s)",
    )
    p.add_argument(
        "--backbones",
        nargs="+",
        default=["transformer"],
        help="the shipped CDGMP gates to run, by backbone (default: %(default)s)",
    )
    p.add_argument(
        "--checkpoints",
        type=Path,
        default=None,
        help="folder with the gates to run: gate_<backbone>_t1/ (a run folder or a folder of seed<S>/ folders) or "
        "seed<S>/gate_<backbone>_t1/ (what imitate --seeds writes); the seeds are one variant (default: the shipped "
        "ones, training/checkpoints)",
    )
    add_cdgmp_setting_args(p)
    add_reference_arg(p)
    add_suite_scope_args(p)
    add_workers_arg(p, default=2)
    add_ray_arg(p)
    p.add_argument("--json", type=Path, default=None, help="write every cell and evaluation as JSON (atomically)")
    p.add_argument("--markdown", type=Path, default=None, help="write the suite's tables as Markdown (atomically)")
    p.add_argument("--plot", type=Path, default=None, help="write speed against collisions per scenario (.png)")
    p.add_argument(
        "--profile",
        type=Path,
        default=None,
        help="write the performance profile: share of runs above each speed ratio to the reference (.png)",
    )
    add_net_args(p)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.set_defaults(func=suite_command)
