"""Two evaluations of one scenario (e.g. two variants of CDGMP) side by side, with the sentence their statistics
support: mean speed and collisions with 95 % intervals, and P(a run of X is faster / collides more than one of Y).

    .venv/bin/python scripts/compare_variants.py X.json Y.json [--names X Y] [--seeds 0-11]

X.json and Y.json are `comocavs evaluate --json` outputs; runs of seeds outside --seeds are left out (so a
variant evaluated on seeds 0-29 can be set against one on 0-11).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from comocavs_sumo.cli.args import JoinSeedRanges, seed_range
from comocavs_sumo.evaluation.statistics import improvement_probability, improvement_statement, mean_interval


def runs(path: Path, seeds: list[int] | None) -> list[dict]:
    every = json.loads(path.read_text())["per_seed"]
    return [r for r in every if seeds is None or r["seed"] in seeds]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("x", type=Path)
    p.add_argument("y", type=Path)
    p.add_argument("--names", nargs=2, default=None, metavar=("X", "Y"))
    p.add_argument("--seeds", type=seed_range, action=JoinSeedRanges, nargs="+", default=None)
    args = p.parse_args()
    names = args.names or [args.x.stem, args.y.stem]
    rx, ry = runs(args.x, args.seeds), runs(args.y, args.seeds)
    print("| variant | runs | collisions avg [95 % CI] | mean speed (m/s) [95 % CI] |")
    print("|---|---:|---:|---:|")
    for name, r in zip(names, (rx, ry), strict=True):
        collisions = mean_interval([run["collisions"] for run in r])
        speed = mean_interval([run["mean_speed"] for run in r])
        print(f"| {name} | {len(r)} | {collisions.text(2)} | {speed.text(3)} |")
    print()
    for key, quantity in (("mean_speed", "mean speed"), ("collisions", "collisions")):
        probability = improvement_probability([run[key] for run in rx], [run[key] for run in ry])
        print(f"- {improvement_statement(names[0], names[1], quantity, probability)}")


if __name__ == "__main__":
    main()
