"""Argument types and the flag groups that several commands share (each flag defined once, next to its help)."""

from __future__ import annotations

import argparse
import dataclasses
import math
import shlex
import sys
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any

from comocavs_sumo.base.config import ScenarioConfig, load_scenario, scenario_names, scenario_path
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import check_output_path
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.control.shield import LANE_CHANGE_CHECKS
from comocavs_sumo.evaluation.registry import CONTROLLERS, controller_class, controller_entry_point
from comocavs_sumo.learning.seeds import policy_variants as variants_of
from comocavs_sumo.learning.stacks import DEFAULT_STACK, STACKS, named_stack, stack_gates
from comocavs_sumo.sim.sumo_net import SUMO_APIS

if TYPE_CHECKING:
    from comocavs_sumo.sim.sumo_sim import SumoBackend

DEFAULT_SEEDS = [0, 1, 2, 3, 4, 5]
CONTROLLER_KINDS = f"{', '.join(sorted(CONTROLLERS))}, an installed controller, or module:Class (your own)"
"""What a controller argument takes, for the flags' help (the installed ones: ``comocavs controllers``)."""


def controller_name(text: str) -> str:
    """argparse type of a controller name (see :mod:`comocavs_sumo.evaluation.registry`), checked without importing
    the controller; its class is checked when the command runs it."""
    try:
        controller_entry_point(text)
    except ComocavsError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def check_controllers(names: list[str]) -> None:
    """Before any run: ``--controllers`` names each controller once, and each one's class imports and can run."""
    if len(set(names)) != len(names):
        raise ComocavsError(f"--controllers {' '.join(names)} names a controller twice")
    for name in names:
        controller_class(name)


def non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; allowed: an integer >= 0")
    return value


def positive_int(text: str) -> int:
    value = non_negative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError("0 is not allowed; allowed: an integer >= 1")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed: a number > 0")
    return value


def non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed: a number >= 0")
    return value


def add_net_args(p: argparse.ArgumentParser) -> None:
    """Where the SUMO net and the map are."""
    p.add_argument("--net-dir", type=Path, default=SUMO_NET_DIR, help="SUMO net directory (default: %(default)s)")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")


def seed_range(text: str) -> list[int]:
    """One seed (``4``) or an inclusive range of them (``0-29``)."""
    first, dash, last = text.partition("-")
    if not dash or not first:
        return [non_negative_int(text)]  # a plain number, or a negative one (refused there)
    low, high = non_negative_int(first), non_negative_int(last)
    if high < low:
        raise argparse.ArgumentTypeError(f"{text} ends before it starts; allowed: a range A-B with A <= B")
    return list(range(low, high + 1))


class JoinSeedRanges(argparse.Action):
    """``--seeds 0-2 7`` -> [0, 1, 2, 7]."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, [seed for seeds in values for seed in seeds])


def add_seeds_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--seeds",
        type=seed_range,
        action=JoinSeedRanges,
        nargs="+",
        default=DEFAULT_SEEDS,
        help="scenario seeds, each a number or a range A-B (default: 0-5)",
    )


REFERENCE_CONTROLLER = "sumo-lc2013"
"""What every controller's speed is compared with unless ``--reference`` names another."""


def add_reference_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--reference",
        default=REFERENCE_CONTROLLER,
        type=controller_name,
        help="the controller every other one's chance of driving faster is measured against, run too when not among "
        "the controllers (default: %(default)s)",
    )


def add_suite_scope_args(p: argparse.ArgumentParser) -> None:
    """What a run over the scenario suite covers: the scenarios (named, or YAMLs of one's own), the seeds and the
    steps per seed."""
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=scenario_names(),
        metavar="NAME",
        help="named scenarios of training/configs/scenarios/, or scenario YAMLs of your own (paths ending in .yaml, "
        "named in the results by their file name) (default: all: %(default)s)",
    )
    add_seeds_arg(p)
    p.add_argument("--steps", type=positive_int, default=2000, help="simulation steps per seed (default: %(default)s)")


def add_workers_arg(p: argparse.ArgumentParser, default: int = 1) -> None:
    p.add_argument(
        "--workers",
        type=positive_int,
        default=default,
        help="run seeds in this many processes (same numbers; default: %(default)s)",
    )


def add_ray_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDR",
        help="run every seed as a Ray task, all at once: on an embedded Ray on this machine, or on the cluster whose "
        "head is at ADDR (HOST:PORT); the same numbers and traces as a local run",
    )


def add_sumo_args(p: argparse.ArgumentParser, *, fcd: bool = True) -> None:
    """How SUMO runs (libsumo, TraCI or sumo-gui) and, with ``fcd``, SUMO's own floating-car output."""
    p.add_argument(
        "--sumo",
        choices=SUMO_APIS,
        default=None,
        help="how SUMO runs: libsumo inside this process (the default, fastest) or a SUMO process over TraCI; the "
        "same numbers",
    )
    p.add_argument(
        "--gui",
        action="store_true",
        help="watch in sumo-gui (over TraCI; seeds one after another in one window; the same numbers as headless). "
        "Without a display it runs on a virtual one (Xvfb)",
    )
    p.add_argument(
        "--delay",
        type=non_negative_float,
        default=None,
        metavar="MS",
        help="with --gui: wait MS milliseconds between steps (100 is real time at dt 0.1 s)",
    )
    if fcd:
        p.add_argument(
            "--fcd",
            type=Path,
            default=None,
            metavar="OUT.xml",
            help="write SUMO's floating-car data of every vehicle, in SUMO's units (see docs/gui.md); several seeds "
            "write OUT.seedS.xml each",
        )


def backend_from_args(args: argparse.Namespace) -> SumoBackend:
    """The SUMO backend that --sumo, --gui and --delay ask for, refused in one line where it cannot run."""
    from comocavs_sumo.base.display import check_display
    from comocavs_sumo.sim.sumo_sim import SumoBackend  # libsumo loads with it: imported when used

    if args.delay is not None and not args.gui:
        raise ComocavsError(f"--delay {args.delay:g} sets sumo-gui's pace between steps; it needs --gui")
    if not args.gui:
        return SumoBackend(args.sumo or "libsumo")
    if args.sumo == "libsumo":
        raise ComocavsError("--gui runs sumo-gui, driven over TraCI; drop --sumo libsumo, or give --sumo traci")
    workers = getattr(args, "workers", 1)
    if workers > 1:
        raise ComocavsError(
            f"--gui shows one simulation in one window; --workers {workers} would run {workers} at once: allowed: "
            "--workers 1"
        )
    if getattr(args, "ray", None) is not None:
        raise ComocavsError("--gui shows the simulation here; it cannot run as Ray tasks: drop --ray")
    check_display()
    return SumoBackend.sumo_gui(args.delay or 0.0)


def ray_context(args: argparse.Namespace) -> AbstractContextManager[Any]:
    """The Ray session ``--ray`` asks for (embedded, or the cluster at ADDR), or nothing."""
    if getattr(args, "ray", None) is None:
        return nullcontext()
    from comocavs_sumo.base.cluster import ray_session  # Ray starts only when asked for

    return ray_session(args.ray or None)


def add_run_args(p: argparse.ArgumentParser, *, steps: int = 2000) -> None:
    """Scenario, net and controller-option flags shared by every command that runs the simulation."""
    p.add_argument("--steps", type=positive_int, default=steps, help="simulation steps per seed (default: %(default)s)")
    p.add_argument("--n-cavs", type=non_negative_int, default=None, help="number of CAVs (default: the config's, 6)")
    p.add_argument(
        "--n-slow", type=non_negative_int, default=None, help="number of slow vehicles (default: the config's, 3)"
    )
    add_scenario_args(p)
    p.add_argument("--backbone", default=None, help="gate backbone, for learned controllers")
    p.add_argument(
        "--checkpoint",
        type=Path,
        nargs="+",
        default=None,
        help="policy checkpoint, for learned controllers: a model.zip, a folder with one, or a folder of seed<S>/ "
        "folders (`train-* --seeds`); evaluate and compare take several as one variant, whose runs are every "
        "(policy, seed) pair",
    )
    p.add_argument("--lane", type=int, choices=(0, 1), default=None, help="target lane, for a single expert")
    p.add_argument(
        "--teacher-preset",
        default=None,
        metavar="NAME",
        help="for rule-teacher: the preset of training/configs/imitation.yaml whose teacher drives, behind its shield "
        "(default: preview_teacher, the default stack's teacher)",
    )
    add_cdgmp_setting_args(p)
    p.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="run a learned policy with another time step or vehicle than it was trained for (marked in the JSON)",
    )
    add_net_args(p)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def add_cdgmp_setting_args(p: argparse.ArgumentParser) -> None:
    """CDGMP's shipped stack, and settings that differ from how its gate was trained (each one marked in the
    results)."""
    p.add_argument(
        "--stack",
        choices=STACKS,
        default=None,
        help="for cdgmp without --checkpoint: the shipped gates and experts to run; taught: taught by the preview "
        "teacher (every backbone), training seeds 0-2 as one variant (commands that run one policy, and evaluate's "
        "--gui, --fcd and --trace, take seed 0's); v1: the PPO-trained gate and experts of earlier releases "
        f"(default: {DEFAULT_STACK}; recorded in the JSON)",
    )
    p.add_argument(
        "--lane-check",
        choices=LANE_CHANGE_CHECKS,
        default=None,
        help="for cdgmp: the shield's lane-change rule, flat gaps or Krauss' safe speed (default: the one the gate was "
        "trained with; marked in the JSON)",
    )
    p.add_argument(
        "--announced-lanes",
        choices=("on", "off"),
        default=None,
        help="for cdgmp: whether the shield counts each CAV in the lane it announced (default: as the gate was "
        "trained; marked in the JSON)",
    )
    p.add_argument(
        "--experts",
        type=Path,
        default=None,
        metavar="DIR",
        help="for cdgmp: drive with the lane experts in DIR/expert_lane{0,1}/, or with each training seed's of "
        "DIR/expert_lane{0,1}/seed<S>/ as one variant (default: those the gate was trained with; marked in the JSON)",
    )
    p.add_argument(
        "--edge-guard",
        type=edge_guard_arg,
        default=None,
        metavar="SECONDS|off",
        help="for cdgmp: the shield's edge guard, which slows a CAV whose box would cross a road edge within SECONDS "
        "with its steering held (default: as the gate was trained; marked in the JSON)",
    )


def edge_guard_arg(text: str) -> float:
    """``--edge-guard``'s value: a look-ahead > 0 s, or off (0)."""
    if text == "off":
        return 0.0
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not 0.0 < value < math.inf:  # nan fails too
        raise argparse.ArgumentTypeError(f"{text!r} is not a look-ahead; allowed: seconds > 0, or off")
    return value


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` or ``--scenario NAME`` (a file of the suite), not both."""
    group = p.add_mutually_exclusive_group()
    group.add_argument("--config", type=Path, default=None, help="scenario YAML (e.g. training/configs/scenario.yaml)")
    group.add_argument(
        "--scenario",
        default=None,
        metavar="NAME",
        help=f"a named scenario of the suite ({', '.join(scenario_names())}; training/configs/scenarios/NAME.yaml)",
    )


def scenario_file(args: argparse.Namespace) -> Path | None:
    """The scenario YAML that --config or --scenario names (None: the built-in defaults)."""
    return scenario_path(args.scenario) if args.scenario is not None else args.config


def scenario_from_args(args: argparse.Namespace, controllers: list[str] | None = None) -> ScenarioConfig:
    """The scenario from --config and the count flags; a controller's own defaults (e.g. experts: no slow vehicles)
    apply when unset."""
    overrides: dict[str, Any] = {}
    for name in controllers or []:
        overrides.update(controller_class(name).scenario_defaults)
    given = {"n_cavs": args.n_cavs, "n_slow": args.n_slow}
    cfg = load_scenario(scenario_file(args), **{**overrides, **{k: v for k, v in given.items() if v is not None}})
    require_cavs(cfg)
    return cfg


def require_cavs(cfg: ScenarioConfig) -> None:
    """Every command that runs a controller needs a CAV for it to drive (0 would report a speed of nobody)."""
    if cfg.n_cavs < 1:
        raise ComocavsError(
            f"n_cavs = {cfg.n_cavs}: there is no CAV for the controller to drive; allowed: at least 1 "
            "(--n-cavs N, or n_cavs in --config)"
        )


def policy_variants(args: argparse.Namespace, controller: str) -> list[ControllerOptions]:
    """The options ``controller`` runs with on the command line, one per policy that ``--checkpoint`` and
    ``--experts`` name (see :func:`comocavs_sumo.learning.seeds.policy_variants`); for cdgmp without
    ``--checkpoint``, one per gate of its ``--stack``."""
    if args.checkpoint is not None and args.stack is not None:
        raise ComocavsError("--stack names shipped gates and --checkpoint others; give one of them")
    options = ControllerOptions(
        backbone=args.backbone,
        lane=args.lane,
        teacher_preset=args.teacher_preset,
        allow_mismatch=args.allow_mismatch,
        **cdgmp_settings(args),
    )
    if controller != "cdgmp" or args.checkpoint is not None:
        return variants_of(options, args.checkpoint)
    stack = named_stack(args.stack)
    gates = stack_gates(stack, args.backbone)  # a stack of one gate: the controller's own default, run as before
    return variants_of(dataclasses.replace(options, stack=stack), gates if len(gates) > 1 else None)


def options_from_args(args: argparse.Namespace, controller: str) -> ControllerOptions:
    """The options ``controller`` runs with in a command that runs one policy (``--checkpoint`` naming one; a
    stack's first training seed)."""
    variants = policy_variants(args, controller)
    if len(variants) > 1 and stack_of_seeds(args):
        return variants[0]  # the stack's gates: its first training seed's
    if len(variants) > 1:
        raise ComocavsError(
            f"--checkpoint and --experts name {len(variants)} policies; this command runs one (evaluate and compare "
            "take several)"
        )
    return variants[0]


def stack_of_seeds(args: argparse.Namespace) -> bool:
    """Whether the several policies of a command are its stack's training seeds (nothing named them), so that an
    output of one policy's runs can take the first seed's."""
    return args.checkpoint is None and args.experts is None


def cdgmp_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The ControllerOptions fields of :func:`add_cdgmp_setting_args`."""
    return {
        "stack": args.stack,
        "lane_check": args.lane_check,
        "announced_lanes": None if args.announced_lanes is None else args.announced_lanes == "on",
        "experts": args.experts,
        "edge_guard": args.edge_guard,
    }


def check_outputs(*paths: Path | None) -> None:
    """Refuse unwritable outputs before a long run, not after it."""
    for path in paths:
        if path is not None:
            check_output_path(path)


def check_seeds(seeds: list[int]) -> None:
    if len(set(seeds)) != len(seeds):
        raise ComocavsError(f"--seeds {' '.join(map(str, seeds))} repeats a seed; give each seed once")


def command_line() -> str:
    """The command as typed, recorded beside trained policies and in reports."""
    return "comocavs " + " ".join(shlex.quote(a) for a in sys.argv[1:])
