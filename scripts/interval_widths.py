"""How wide the 95 % intervals of an evaluation are with its first N seeds, for several N.

    .venv/bin/python scripts/interval_widths.py RESULT.json [6 12 30]

RESULT.json is `comocavs evaluate --json` output (one policy, or a variant of several: every policy's runs on the
first N seeds); prints a Markdown table of collisions and mean speed per N.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from comocavs_sumo.evaluation.statistics import mean_interval


def main(path: str, counts: list[int]) -> None:
    runs = json.loads(Path(path).read_text())["per_seed"]
    seeds = sorted({r["seed"] for r in runs})
    print("| seeds | runs | collisions avg [95 % CI] | width | mean speed (m/s) [95 % CI] | width |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in counts:
        if n > len(seeds):
            raise SystemExit(f"{path} has {len(seeds)} seeds; {n} asked for")
        first = set(seeds[:n])  # a variant of several policies: every policy's runs on these seeds
        chosen = [r for r in runs if r["seed"] in first]
        collisions = mean_interval([r["collisions"] for r in chosen])
        speed = mean_interval([r["mean_speed"] for r in chosen])
        print(
            f"| {n} | {len(chosen)} | {collisions.text(2)} | {collisions.high - collisions.low:.2f} | "
            f"{speed.text(3)} | {speed.high - speed.low:.3f} |"
        )


if __name__ == "__main__":
    main(sys.argv[1], [int(n) for n in sys.argv[2:]] or [6, 12, 30])
