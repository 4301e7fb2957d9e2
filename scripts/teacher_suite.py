"""The imitation teacher alone on the scenario suite: the `rule` driver with an imitation config's teacher settings,
behind that config's shield, driving every CAV (the loop of `comocavs imitate`, with no learned part), every suite
scenario, 2,000 steps per seed. Prints collisions, road departures and the mean CAV speed per scenario, and the speed
as a ratio to sumo-lc2013's on the same seeds, read from a committed suite report.

    .venv/bin/python scripts/teacher_suite.py [--preset preview_teacher] [--seeds 0-5] [--reference REPORT.json]

The default reference is training/reports/suite.json for seeds within 0-5 and
training/reports/suite_traffic_seeds6-11.json for seeds within 6-11 (both hold sumo-lc2013 on every scenario).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig, from_dict
from comocavs_sumo.cli.args import add_seeds_arg
from comocavs_sumo.envs.observations import ExpertObservationParams, GateObservationParams
from comocavs_sumo.learning.imitation import EpisodeSpec, load_imitation_config, run_imitation_episode

ROOT = Path(__file__).resolve().parent.parent
REFERENCES = {
    range(0, 6): ROOT / "training/reports/suite.json",
    range(6, 12): ROOT / "training/reports/suite_traffic_seeds6-11.json",
}


def _run(spec: EpisodeSpec) -> tuple[int, int, float]:
    data = run_imitation_episode(spec)
    return data.collisions, data.road_departures, data.speed_sum / data.cav_steps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=None, help="imitation YAML (default: the package's)")
    parser.add_argument("--preset", default="preview_teacher", help="a preset of the imitation YAML")
    add_seeds_arg(parser)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--reference", type=Path, default=None, help="a suite JSON with sumo-lc2013 on these seeds")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    seeds = list(args.seeds)
    reference = args.reference or next((p for r, p in REFERENCES.items() if set(seeds) <= set(r)), None)
    if reference is None:
        print(f"--seeds {args.seeds}: no default reference holds them; name one with --reference", file=sys.stderr)
        return 2
    cfg = load_imitation_config(args.config, args.preset)
    scenarios = json.loads(reference.read_text())["scenarios"]
    jobs, keys = [], []
    for name, entry in scenarios.items():
        scenario = from_dict(ScenarioConfig, entry["scenario"])
        for seed in seeds:
            jobs.append(
                EpisodeSpec(
                    scenario,
                    seed,
                    args.steps,
                    1.0,
                    cfg.shield,
                    cfg.teacher,
                    ExpertObservationParams(),
                    GateObservationParams(),
                    None,
                    None,
                )
            )
            keys.append(name)
    t0 = time.perf_counter()
    rows: dict[str, list[tuple[int, int, float]]] = {}
    with ProcessPoolExecutor(args.workers) as pool:
        for name, row in zip(keys, pool.map(_run, jobs), strict=True):
            rows.setdefault(name, []).append(row)
    print(f"teacher of preset {args.preset!r}, seeds {seeds}, {args.steps} steps; reference {reference.name}")
    print(
        "| scenario | collisions /run | road departures /run | mean speed (m/s) | / sumo-lc2013 "
        "| sumo-lc2013 collisions |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    ratios = []
    for name, r in rows.items():
        r = np.array(r)
        lc = [p for p in scenarios[name]["results"]["sumo-lc2013"]["per_seed"] if p["seed"] in seeds]
        lc_speed = np.mean([p["mean_speed"] for p in lc])
        lc_collisions = np.mean([p["collisions"] for p in lc])
        ratios += list(r[:, 2] / lc_speed)
        print(
            f"| {name} | {r[:, 0].mean():.2f} | {r[:, 1].mean():.2f} | {r[:, 2].mean():.3f} | "
            f"{r[:, 2].mean() / lc_speed:.3f} | {lc_collisions:.2f} |"
        )
    print(f"\nwhole suite: speed ratio to sumo-lc2013, mean over runs {np.mean(ratios):.3f} "
          f"({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
