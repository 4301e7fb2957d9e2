"""How wide the 95 % intervals of an evaluation are with its first N seeds, for several N.

    .venv/bin/python scripts/interval_widths.py RESULT.json [6 12 30]

RESULT.json is `comocavs evaluate --json` output; prints a Markdown table of collisions and mean speed per N.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from comocavs_sumo.evaluation.statistics import mean_interval


def main(path: str, counts: list[int]) -> None:
    runs = json.loads(Path(path).read_text())["per_seed"]
    print("| seeds | collisions avg [95 % CI] | width | mean speed (m/s) [95 % CI] | width |")
    print("|---:|---:|---:|---:|---:|")
    for n in counts:
        if n > len(runs):
            raise SystemExit(f"{path} has {len(runs)} runs; {n} asked for")
        collisions = mean_interval([r["collisions"] for r in runs[:n]])
        speed = mean_interval([r["mean_speed"] for r in runs[:n]])
        print(
            f"| {n} | {collisions.text(2)} | {collisions.high - collisions.low:.2f} | {speed.text(3)} | "
            f"{speed.high - speed.low:.3f} |"
        )


if __name__ == "__main__":
    main(sys.argv[1], [int(n) for n in sys.argv[2:]] or [6, 12, 30])
