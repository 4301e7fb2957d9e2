"""``comocavs simulate``, ``evaluate`` and ``compare``: controllers on seeds, the paper's protocol."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from comocavs_sumo.base.config import load_scenario
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.cli.args import (
    CONTROLLER_KINDS,
    add_net_args,
    add_ray_arg,
    add_reference_arg,
    add_run_args,
    add_scenario_args,
    add_seeds_arg,
    add_sumo_args,
    add_workers_arg,
    backend_from_args,
    check_controllers,
    check_outputs,
    check_seeds,
    controller_name,
    non_negative_int,
    options_from_args,
    policy_variants,
    ray_context,
    scenario_file,
    scenario_from_args,
    stack_of_seeds,
)
from comocavs_sumo.cli.output import exit_status, report_written, write_output
from comocavs_sumo.evaluation.fcd import fcd_paths
from comocavs_sumo.evaluation.registry import controller_class


def simulate_command(args: argparse.Namespace) -> int:
    # Heavy (torch via the learned controllers): imported when used.
    from comocavs_sumo.evaluation.runner import evaluate

    check_outputs(args.json, args.fcd)
    backend = backend_from_args(args)
    cfg = scenario_from_args(args, [args.controller])
    seed = cfg.seed if args.seed is None else args.seed
    result = evaluate(
        args.controller,
        cfg,
        [seed],
        args.steps,
        options_from_args(args, args.controller),
        net_dir=args.net_dir,
        map_path=args.map,
        progress=not args.no_progress,
        backend=backend,
        fcd_path=args.fcd,
    )
    print(result.table())
    write_output(args.json, result.to_dict())
    report_written(args.fcd)
    return 0


def evaluate_command(args: argparse.Namespace) -> int:
    from comocavs_sumo.evaluation.runner import EvaluationBatch, policy_label  # heavy: imported when used

    check_seeds(args.seeds)
    check_outputs(args.json, args.trace)
    backend = backend_from_args(args)
    fcd = fcd_paths(args.fcd, args.seeds)
    cfg = scenario_from_args(args, [args.controller])
    with ray_context(args):
        batch = EvaluationBatch(args.workers, ray=args.ray is not None, progress=not args.no_progress)
        variants = policy_variants(args, args.controller)
        one_run_outputs = backend.gui or args.fcd is not None or args.trace is not None
        if len(variants) > 1 and one_run_outputs and stack_of_seeds(args):
            print(
                f"comocavs: --gui, --fcd and --trace show one policy's runs: those of the {variants[0].stack} "
                f"stack's first training seed (of {len(variants)}; evaluate without them runs every seed)",
                file=sys.stderr,
            )
            variants = variants[:1]
            first_seed = policy_label(variants[0])  # each run says which of the stack's policies drove it
        else:
            first_seed = None
        if len(variants) == 1:
            batch.add(
                args.controller,
                args.controller,
                cfg,
                args.seeds,
                args.steps,
                variants[0],
                args.net_dir,
                args.map,
                args.trace,
                backend,
                args.fcd,
                first_seed,
            )
        else:
            if backend.gui or args.fcd is not None:
                raise ComocavsError("--gui and --fcd show one policy's runs: give --checkpoint one policy")
            batch.add_policies(
                args.controller, args.controller, cfg, args.seeds, args.steps, variants, args.net_dir, args.map,
                args.trace,
            )  # fmt: skip
        result = batch.results()[args.controller]
    print(result.table())
    write_output(args.json, result.to_dict())
    report_written(args.trace)
    for seed, path in fcd.items():
        if seed not in result.failed_seeds:
            report_written(path)
    return exit_status([result])


def compare_command(args: argparse.Namespace) -> int:
    # Heavy (torch, matplotlib): imported when used.
    from comocavs_sumo.evaluation.results import comparison_markdown, comparison_text, faster_probability
    from comocavs_sumo.evaluation.runner import compare
    from comocavs_sumo.viz.charts import save_comparison_plot
    from comocavs_sumo.viz.figures import check_picture_path

    check_seeds(args.seeds)
    check_outputs(args.json, args.markdown, args.plot)
    controllers = list(args.controllers) + ([] if args.reference in args.controllers else [args.reference])
    check_controllers(list(args.controllers))
    controller_class(args.reference)
    if args.plot is not None:
        check_picture_path(args.plot, (".png",))
    cfg = scenario_from_args(args)
    per_controller = {name: policy_variants(args, name) for name in controllers}
    per_controller = {
        name: variants if set(variants[0].given()) <= controller_class(name).accepts else None
        for name, variants in per_controller.items()
    }
    with ray_context(args):
        results = compare(
            controllers,
            cfg,
            args.seeds,
            args.steps,
            per_controller,
            net_dir=args.net_dir,
            map_path=args.map,
            progress=not args.no_progress,
            workers=args.workers,
            ray=args.ray is not None,
        )
    reference = results[controllers.index(args.reference)]
    print(comparison_text(results, reference))
    faster = {r.controller: faster_probability(r, reference).to_dict() for r in results}
    write_output(
        args.json,
        {
            "seeds": args.seeds,
            "steps": args.steps,
            "reference": args.reference,
            "p_faster_than_reference": faster,
            "results": [r.to_dict() for r in results],
        },
    )
    write_output(args.markdown, comparison_markdown(results, reference))
    if args.plot:
        save_comparison_plot(results, args.plot)
        report_written(args.plot)
    return exit_status(results)


def replay_command(args: argparse.Namespace) -> int:
    from comocavs_sumo.evaluation.replay import replay  # SUMO loads with it: imported when used

    check_outputs(args.fcd)
    backend = backend_from_args(args)
    result = replay(
        args.trace,
        load_scenario(scenario_file(args)),
        args.seed,
        backend,
        args.fcd,
        net_dir=args.net_dir,
        map_path=args.map,
        progress=not args.no_progress,
    )
    print(result.summary())
    report_written(args.fcd)
    return 0


def controllers_command(args: argparse.Namespace) -> int:
    from comocavs_sumo.evaluation.registry import controller_listing

    rows = [("controller", "entry point", "from"), *controller_listing()]
    widths = [max(len(row[k]) for row in rows) for k in range(2)]
    for name, entry_point, source in rows:
        print(f"{name:<{widths[0]}}  {entry_point:<{widths[1]}}  {source}")
    print("\nAny Controller subclass also runs as module:Class (from the Python path or the current folder).")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "controllers", help="the controllers that run by name: the project's and those installed packages offer"
    )
    p.set_defaults(func=controllers_command)

    p = sub.add_parser("simulate", help="run a controller on one seed and print what happened")
    p.add_argument(
        "--controller",
        default="rule",
        type=controller_name,
        help=f"who drives the CAVs: {CONTROLLER_KINDS} (default: %(default)s)",
    )
    p.add_argument("--seed", type=non_negative_int, default=None, help="scenario seed (default: the config's, 0)")
    p.add_argument("--json", type=Path, default=None, help="also write the result as JSON (atomically)")
    add_sumo_args(p)
    add_run_args(p)
    p.set_defaults(func=simulate_command)

    p = sub.add_parser(
        "evaluate", help="collisions, speed and lane changes of a controller over seeds (the paper's protocol)"
    )
    p.add_argument("--controller", required=True, type=controller_name, help=f"who drives the CAVs: {CONTROLLER_KINDS}")
    add_seeds_arg(p)
    p.add_argument("--json", type=Path, default=None, help="write the results as JSON (atomically)")
    p.add_argument("--trace", type=Path, default=None, help="write one CSV row per vehicle per step (atomically)")
    add_workers_arg(p)
    add_ray_arg(p)
    add_sumo_args(p)
    add_run_args(p)
    p.set_defaults(func=evaluate_command)

    p = sub.add_parser(
        "replay", help="replay a recorded trace in SUMO (every vehicle placed where the trace says; no policy runs)"
    )
    p.add_argument("--trace", type=Path, required=True, help="trace CSV written by `comocavs evaluate --trace`")
    p.add_argument("--seed", type=non_negative_int, default=None, help="which seed of the trace (default: the first)")
    add_sumo_args(p)
    add_scenario_args(p)
    add_net_args(p)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=replay_command)

    p = sub.add_parser("compare", help="several controllers on the same seeds, side by side")
    p.add_argument(
        "--controllers",
        required=True,
        nargs="+",
        type=controller_name,
        help=f"controllers to compare: {CONTROLLER_KINDS}",
    )
    add_reference_arg(p)
    add_seeds_arg(p)
    p.add_argument("--json", type=Path, default=None, help="write all results as JSON (atomically)")
    p.add_argument("--markdown", type=Path, default=None, help="write the side-by-side table as Markdown (atomically)")
    p.add_argument("--plot", type=Path, default=None, help="write bar charts of the comparison (.png)")
    add_workers_arg(p)
    add_ray_arg(p)
    add_run_args(p)
    p.set_defaults(func=compare_command)
