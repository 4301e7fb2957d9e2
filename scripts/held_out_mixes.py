"""CDGMP on traffic mixes that are in no file of the project: scenarios drawn from the suite's ranges (4-16 CAVs, 0-8
slow vehicles at 0.1-0.6 m/s) with a draw seed, each run by `comocavs compare` beside sumo-lc2013 and rule-shield on
seeds no report uses, and the issue's targets checked per mix (as the suite checks them; a mix without slow vehicles
gets free_road's speed target).

    .venv/bin/python scripts/held_out_mixes.py --out DIR [--mixes 8] [--draw-seed 2026] [--seeds 100-102]
        [--stack taught] [--workers 2]

Writes DIR/mix<K>.yaml (the scenario), DIR/mix<K>.json (compare's output), DIR/held_out.json and DIR/held_out.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from comocavs_sumo.base.io import write_json_atomic, write_text_atomic
from comocavs_sumo.cli.args import JoinSeedRanges, seed_range
from comocavs_sumo.evaluation.suite import RULE_BASELINE, TARGETS, cell_targets

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = "sumo-lc2013"
CONTROLLERS = ("cdgmp", REFERENCE, RULE_BASELINE)


def draw_mixes(count: int, seed: int) -> list[dict]:
    """``count`` scenarios from the suite's ranges: CAVs 4-16, slow vehicles 0-8, their speeds a sub-range of
    0.1-0.6 m/s (two draws, sorted, rounded to 0.05)."""
    rng = np.random.default_rng(seed)
    mixes = []
    for _ in range(count):
        low, high = sorted(np.round(rng.uniform(0.1, 0.6, size=2) / 0.05) * 0.05)
        mixes.append(
            {
                "n_cavs": int(rng.integers(4, 17)),
                "n_slow": int(rng.integers(0, 9)),
                "slow": {"speed_min": round(float(low), 2), "speed_max": round(float(high), 2)},
            }
        )
    return mixes


def targets(cells: dict[str, dict], free_road: bool) -> dict[str, bool]:
    floor = TARGETS["speed_ratio_min_by_scenario"]["free_road"] if free_road else TARGETS["speed_ratio_min"]
    return cell_targets(cells["cdgmp"], cells[REFERENCE], cells[RULE_BASELINE], floor)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for the scenarios, results and table")
    parser.add_argument("--mixes", type=int, default=8, help="how many mixes to draw (default: %(default)s)")
    parser.add_argument("--draw-seed", type=int, default=2026, help="seed of the draw (default: %(default)s)")
    parser.add_argument("--stack", default="taught", help="cdgmp's --stack (default: %(default)s)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seeds", type=seed_range, action=JoinSeedRanges, nargs="+", default=[100, 101, 102],
                        help="scenario seeds, numbers or ranges A-B, none of 0-11 (default: 100-102)")  # fmt: skip
    args = parser.parse_args()
    seeds = list(args.seeds)
    if set(seeds) & set(range(12)):
        print(f"--seeds {seeds}: seeds 0-11 are the suite's; held-out mixes run on others", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for k, mix in enumerate(draw_mixes(args.mixes, args.draw_seed)):
        scenario, result = args.out / f"mix{k}.yaml", args.out / f"mix{k}.json"
        slow = mix["slow"]
        scenario.write_text(
            f"scenario:\n  n_cavs: {mix['n_cavs']}\n  n_slow: {mix['n_slow']}\n"
            f"  slow: {{speed_min: {slow['speed_min']}, speed_max: {slow['speed_max']}}}\n"
        )
        command = [sys.executable, "-m", "comocavs_sumo.cli", "compare", "--controllers", *CONTROLLERS, "--stack",
                   args.stack, "--config", str(scenario), "--seeds", *map(str, seeds), "--workers", str(args.workers),
                   "--json", str(result), "--no-progress"]  # fmt: skip
        print(f"mix {k}: {mix['n_cavs']} CAVs, {mix['n_slow']} slow at {slow['speed_min']}-{slow['speed_max']} m/s",
              file=sys.stderr, flush=True)  # fmt: skip
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
        if done.returncode != 0:
            print(f"mix {k}: {done.stderr.strip().splitlines()[-1]}", file=sys.stderr)
            return done.returncode
        data = json.loads(result.read_text())
        cells = {r["controller"]: r["summary"] for r in data["results"]}
        rows.append({"mix": k, **mix, "cells": cells, "targets": targets(cells, mix["n_slow"] == 0)})
    write_json_atomic(args.out / "held_out.json", {"seeds": seeds, "draw_seed": args.draw_seed, "mixes": rows})
    lines = [
        f"# CDGMP (`--stack {args.stack}`) on {len(rows)} traffic mixes in no file of the project",
        "",
        f"Drawn with seed {args.draw_seed} from 4-16 CAVs, 0-8 slow vehicles at 0.1-0.6 m/s; seeds "
        f"{', '.join(map(str, seeds))}, 2,000 steps; `scripts/held_out_mixes.py`. Collisions per run / mean CAV speed "
        "(m/s); targets as the suite's (a mix without slow vehicles: free_road's speed target).",
        "",
        f"| mix | CAVs | slow vehicles | slow speeds (m/s) | cdgmp | {REFERENCE} | {RULE_BASELINE} "
        f"| cdgmp / {REFERENCE} | road departures | targets |",
        "|---:|---:|---:|---|---:|---:|---:|---:|---:|---|",
    ]
    for row in rows:
        c = row["cells"]
        ratio, departures = c["cdgmp"]["mean_speed"] / c[REFERENCE]["mean_speed"], c["cdgmp"]["road_departures_avg"]
        missed = [name for name, ok in row["targets"].items() if not ok]
        speeds = "-" if not row["n_slow"] else f"{row['slow']['speed_min']:g}-{row['slow']['speed_max']:g}"
        lines.append(
            f"| {row['mix']} | {row['n_cavs']} | {row['n_slow']} | {speeds} | "
            + " | ".join(f"{c[n]['collisions_avg']:.2f} / {c[n]['mean_speed']:.3f}" for n in CONTROLLERS)
            + f" | {ratio:.2f} | {departures:.2f}"
            + f" | {'met' if not missed else 'missed: ' + ', '.join(missed)} |"
        )
    met = sum(not [n for n, ok in r["targets"].items() if not ok] for r in rows)
    lines += ["", f"{met} of {len(rows)} mixes meet every target."]
    write_text_atomic(args.out / "held_out.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
