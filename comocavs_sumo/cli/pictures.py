"""``comocavs render`` and ``time-space``: pictures of a run."""

from __future__ import annotations

import argparse
from pathlib import Path

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.paths import MAP_PATH
from comocavs_sumo.cli.args import (
    CONTROLLER_KINDS,
    add_run_args,
    check_outputs,
    controller_name,
    non_negative_int,
    options_from_args,
    positive_int,
    scenario_from_args,
)
from comocavs_sumo.cli.output import report_written

RENDER_BACKENDS = ("matplotlib", "sumo-gui")


def render_command(args: argparse.Namespace) -> int:
    # Heavy (matplotlib, torch via the learned controllers): imported when used.
    from comocavs_sumo.geometry.track import load_track
    from comocavs_sumo.viz.figures import ANIMATION_SUFFIXES, IMAGE_SUFFIXES, check_picture_path
    from comocavs_sumo.viz.ring import record_frames, save_animation, save_frame

    out = check_picture_path(args.out, IMAGE_SUFFIXES + ANIMATION_SUFFIXES)
    check_outputs(out)
    still = out.suffix.lower() in IMAGE_SUFFIXES
    if args.frame is not None and not still:
        raise ComocavsError(
            f"--frame picks the step of a .png; {out.name} is an animation (use --every to thin its frames)"
        )
    frame = args.steps if args.frame is None else args.frame
    if frame > args.steps:
        raise ComocavsError(f"--frame {frame} is after the last step; allowed: 1..--steps ({args.steps})")
    wanted = [frame] if still else list(range(args.every, args.steps + 1, args.every))
    if not wanted:
        raise ComocavsError(
            f"--every {args.every} is larger than --steps {args.steps}: the animation would have no frames"
        )
    cfg = scenario_from_args(args, [args.controller])
    if args.backend == "sumo-gui":
        from comocavs_sumo.base.display import check_display
        from comocavs_sumo.viz.sumo_gui import render_with_sumo_gui

        check_display()
        count, result = render_with_sumo_gui(
            args.controller,
            cfg,
            args.seed,
            args.steps,
            wanted,
            out,
            fps=args.fps,
            options=options_from_args(args, args.controller),
            net_dir=args.net_dir,
            map_path=args.map,
            progress=not args.no_progress,
        )
        print(result.table())
        print(f"wrote {out} ({count} frame(s), sumo-gui)")
        return 0
    frames, result = record_frames(
        args.controller,
        cfg,
        args.seed,
        args.steps,
        wanted,
        options_from_args(args, args.controller),
        net_dir=args.net_dir,
        map_path=args.map,
        progress=not args.no_progress,
    )
    title = f"{result.controller}{f' ({result.backbone})' if result.backbone else ''}, seed {args.seed}"
    track = load_track(args.map)
    if still:
        save_frame(track, frames[0], title, out)
    else:
        save_animation(track, frames, title, out, fps=args.fps)
    print(result.table())
    print(f"wrote {out} ({len(frames)} frame(s))")
    return 0


def time_space_command(args: argparse.Namespace) -> int:
    # Heavy (matplotlib): imported when used.
    from comocavs_sumo.evaluation.trace import read_trace
    from comocavs_sumo.geometry.track import load_track
    from comocavs_sumo.viz.figures import check_picture_path
    from comocavs_sumo.viz.time_space import save_time_space

    out = check_picture_path(args.out, (".png",))
    check_outputs(out)
    trace = read_trace(args.trace)
    seed = int(trace.seed[0]) if args.seed is None and len(trace.seed) else args.seed
    save_time_space(load_track(args.map), trace, 0 if seed is None else seed, out)
    report_written(out)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="draw the ring from above: one frame (.png) or an animation (.gif, .mp4)")
    p.add_argument(
        "--controller",
        default="rule",
        type=controller_name,
        help=f"who drives the CAVs: {CONTROLLER_KINDS} (default: %(default)s)",
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="scenario seed (default: %(default)s)")
    p.add_argument("--out", type=Path, required=True, help="output file: .png, .gif or .mp4")
    p.add_argument("--frame", type=positive_int, default=None, help="the step a .png shows (default: the last)")
    p.add_argument("--every", type=positive_int, default=1, help="animate every N-th step (default: %(default)s)")
    p.add_argument("--fps", type=positive_int, default=10, help="animation frames per second (default: %(default)s)")
    p.add_argument(
        "--backend",
        choices=RENDER_BACKENDS,
        default=RENDER_BACKENDS[0],
        help="who draws: matplotlib (the project's own picture, with reference paths) or sumo-gui (SUMO's own view, "
        "screenshots over TraCI; on a virtual display when there is none) (default: %(default)s)",
    )
    add_run_args(p, steps=200)
    p.set_defaults(func=render_command)

    p = sub.add_parser(
        "time-space", help="time-space diagram of a trace (arc length vs time per lane, coloured by speed)"
    )
    p.add_argument("--trace", type=Path, required=True, help="trace CSV written by `comocavs evaluate --trace`")
    p.add_argument("--out", type=Path, required=True, help="output .png")
    p.add_argument("--seed", type=non_negative_int, default=None, help="which seed of the trace (default: the first)")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")
    p.set_defaults(func=time_space_command)
