"""``comocavs build-net``: the SUMO net from the CPM Lab map."""

from __future__ import annotations

import argparse
from pathlib import Path

from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.sim.net_builder import build_net


def build_net_command(args: argparse.Namespace) -> int:
    report = build_net(map_path=args.map, out_dir=args.out)
    print(f"built SUMO net in {report.files.directory}")
    for path in report.files.all():
        print(f"  {path.name}")
    print("lane centre-line lengths (lab m):")
    print(f"  lane 0 (left, outer): {report.lane_lengths[0]:.3f}")
    print(f"  lane 1 (right, inner): {report.lane_lengths[1]:.3f}")
    print(f"  dashed centre line:    {report.centre_length:.3f}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("build-net", help="regenerate sumo_net/ from the CPM Lab map with netconvert")
    p.add_argument("--map", type=Path, default=MAP_PATH, help="CommonRoad map (default: %(default)s)")
    p.add_argument("--out", type=Path, default=SUMO_NET_DIR, help="output directory (default: %(default)s)")
    p.set_defaults(func=build_net_command, outputs_as_they_come=True)
