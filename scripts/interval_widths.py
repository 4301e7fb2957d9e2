"""How wide the 95 % intervals of an evaluation are with its first N seeds, for several N.

    .venv/bin/python scripts/interval_widths.py RESULT.json [6 12 30]

RESULT.json is `comocavs evaluate --json` output (one policy, or a variant of several: every policy's runs on the
first N seeds); prints a Markdown table of collisions and mean speed per N, over the runs and over the seeds (each
seed's mean over the variant's policies).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from statistics import mean

from comocavs_sumo.evaluation.statistics import mean_interval


def main(path: str, counts: list[int]) -> None:
    runs = json.loads(Path(path).read_text())["per_seed"]
    seeds = sorted({r["seed"] for r in runs})
    print(
        "| seeds | runs | collisions avg [95 % CI] | width | mean speed (m/s) [95 % CI] | width | "
        "by seed: mean speed [95 % CI] | width |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in counts:
        if n > len(seeds):
            raise SystemExit(f"{path} has {len(seeds)} seeds; {n} asked for")
        chosen = [r for r in runs if r["seed"] in set(seeds[:n])]  # a variant: every policy's runs on these seeds
        collisions = mean_interval([r["collisions"] for r in chosen])
        speed = mean_interval([r["mean_speed"] for r in chosen])
        # The policies of a variant drive the same traffic on a seed: one value per seed (their mean) counts the
        # traffic's draws, not the runs.
        per_seed = mean_interval([mean(r["mean_speed"] for r in chosen if r["seed"] == s) for s in seeds[:n]])
        cells = [f"{collisions.text(2)} | {collisions.high - collisions.low:.2f}"]
        cells += [f"{i.text(3)} | {i.high - i.low:.3f}" for i in (speed, per_seed)]
        print(f"| {n} | {len(chosen)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1], [int(n) for n in sys.argv[2:]] or [6, 12, 30])
