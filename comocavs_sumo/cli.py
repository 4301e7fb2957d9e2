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


def _scenario_from_args(args: argparse.Namespace):
    from comocavs_sumo.config import load_scenario

    return load_scenario(args.config, n_cavs=args.n_cavs, n_slow=args.n_slow, seed=args.seed)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from comocavs_sumo.placement import check_capacity
    from comocavs_sumo.simulate import run_simulation
    from comocavs_sumo.track import load_track

    cfg = _scenario_from_args(args)
    check_capacity(load_track(args.map), cfg)
    summary = run_simulation(args.controller, cfg, args.steps, net_dir=args.net_dir, map_path=args.map, progress=not args.no_progress)
    print(summary.table())
    if args.json:
        from comocavs_sumo.io import write_json_atomic

        write_json_atomic(args.json, {"summary": summary.to_dict(), "scenario": cfg.to_dict()})
        print(f"wrote {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from comocavs_sumo.controllers import CONTROLLERS

    parser = _Parser(prog="comocavs", description="CoMoCAVs / CDGMP on a SUMO co-simulation of the CPM Lab ring.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("build-net", help="regenerate sumo_net/ from the CPM Lab map with netconvert")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")
    p.add_argument("--out", type=Path, default=SUMO_NET_DIR, help="output directory (default: %(default)s)")
    p.set_defaults(func=_cmd_build_net)

    p = sub.add_parser("simulate", help="run a controller headless and print a summary")
    p.add_argument("--controller", default="rule", choices=sorted(CONTROLLERS), help="who drives the CAVs (default: %(default)s)")
    p.add_argument("--steps", type=_positive_int, default=2000, help="simulation steps (default: %(default)s)")
    p.add_argument("--seed", type=_non_negative_int, default=None, help="scenario seed (default: the config's, 0)")
    p.add_argument("--n-cavs", type=_non_negative_int, default=None, help="number of CAVs (default: the config's, 6)")
    p.add_argument("--n-slow", type=_non_negative_int, default=None, help="number of slow vehicles (default: the config's, 3)")
    p.add_argument("--config", type=Path, default=None, help="scenario YAML (e.g. training/configs/scenario.yaml)")
    p.add_argument("--net-dir", type=Path, default=SUMO_NET_DIR, help="SUMO net directory (default: %(default)s)")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")
    p.add_argument("--json", type=Path, default=None, help="also write the summary as JSON (atomically)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_simulate)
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
