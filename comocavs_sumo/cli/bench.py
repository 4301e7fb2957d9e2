"""``comocavs bench``: environment throughput against the bare SUMO loop, in one run."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from comocavs_sumo.cli.args import check_outputs
from comocavs_sumo.cli.output import write_output


def bench_command(args: argparse.Namespace) -> int:
    from comocavs_sumo.evaluation.bench import bench_table, run_bench  # heavy (torch, SB3): imported when used

    check_outputs(args.json)
    result = run_bench(
        quick=args.quick, progress=None if args.no_progress else lambda msg: print(f"bench: {msg} ...", file=sys.stderr)
    )
    print(bench_table(result))
    write_output(args.json, result)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="environment throughput against the bare SUMO loop, scaling, latency, memory")
    p.add_argument("--quick", action="store_true", help="short repeats (under a minute)")
    p.add_argument("--json", type=Path, default=None, help="write the results as JSON (atomically)")
    p.add_argument("--no-progress", action="store_true", help="do not report which part is running")
    p.set_defaults(func=bench_command)
