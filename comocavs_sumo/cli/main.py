"""The ``comocavs`` command line: one sub-command group per module, each registering its own parsers next to its
handlers."""

from __future__ import annotations

import argparse
import gc
import os
import sys

from comocavs_sumo import __version__
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import outputs_land_together
from comocavs_sumo.base.signals import Stopped, raise_on_stop_signals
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
    """Run one command. Its outputs land together at its end, or none does (a command that keeps state as it goes,
    as training's checkpoints, sets ``outputs_as_they_come``); SIGINT and SIGTERM stop it cleanly (see
    :mod:`comocavs_sumo.base.signals`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    raise_on_stop_signals()
    try:
        if getattr(args, "outputs_as_they_come", False):
            return args.func(args)
        with outputs_land_together():
            return args.func(args)
    except ComocavsError as exc:
        print(f"comocavs: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of the output went away (`| head`): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at the interpreter's exit
        return 1
    except OSError as exc:  # outside the atomic writers (which name their output): the file and the cause
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"comocavs: error: {where}{exc.strerror or exc} (errno {exc.errno})", file=sys.stderr)
        return 1
    except Stopped as exc:
        print(f"comocavs: {exc}", file=sys.stderr)
        status = exc.exit_status
    except KeyboardInterrupt:
        print("comocavs: stopped by SIGINT", file=sys.stderr)
        status = 130
    # A stop leaves the stopped work's objects (a process pool, its queues' semaphores) in reference cycles through
    # the traceback: collect them now, while multiprocessing can still release their semaphores, not at the end of
    # the interpreter (which its resource tracker reports as "leaked semaphore objects").
    gc.collect()
    return status


if __name__ == "__main__":
    sys.exit(main())
