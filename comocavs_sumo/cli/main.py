"""The ``comocavs`` command line: one sub-command group per module, each registering its own parsers next to its
handlers."""

from __future__ import annotations

import argparse
import sys

from comocavs_sumo import __version__
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.cli import bench, net, pictures, run, suite, sweep, tables, train, tune


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument as one line (and exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


COMMAND_GROUPS = (net, run, pictures, train, sweep, tables, suite, tune, bench)
"""The modules whose ``register`` adds their sub-commands, in the order ``--help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="comocavs", description="CoMoCAVs / CDGMP on a SUMO co-simulation of the CPM Lab ring.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for group in COMMAND_GROUPS:
        group.register(sub)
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
