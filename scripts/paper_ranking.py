"""The paper's backbone ranking (Transformer < LSTM < MLP by collisions) tested over training seeds: the three
paper-setting gates at 2.0 m, each a folder of training seeds evaluated as one variant, with the generated statement.

    .venv/bin/python scripts/paper_ranking.py training/reports/paper_setting \
        --markdown training/reports/paper_setting/paper_ranking.md

reads ``paper_<backbone>_t2.json`` (``comocavs evaluate --controller cdgmp --checkpoint
training/checkpoints/paper_<backbone>_t2 --seeds 0-11 --json ...``, as ``scripts/rerun_reports.sh OUT
paper_setting`` makes them) from the folder, and prints (and writes, with --markdown) a table and the statement,
computed as ``comocavs tables`` computes its own (:func:`~comocavs_sumo.evaluation.tables.ranking_statement`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import write_text_atomic
from comocavs_sumo.evaluation.results import EvaluationResult
from comocavs_sumo.evaluation.tables import (
    PAPER_BACKBONE_RANKING,
    PAPER_BY_BACKBONE,
    PAPER_SETTING,
    RANKING_INTRO,
    ranking_probabilities,
    ranking_statement,
)


def report_name(backbone: str) -> str:
    return f"paper_{backbone}_t2.json"


def load(folder: Path) -> list[EvaluationResult]:
    results = []
    for backbone in PAPER_BACKBONE_RANKING:
        path = folder / report_name(backbone)
        if not path.is_file():
            raise ComocavsError(f"no {path}: make it with scripts/rerun_reports.sh {folder.parent} paper_setting")
        result = EvaluationResult.from_dict(json.loads(path.read_text()))
        if result.backbone != backbone:
            raise ComocavsError(f"{path} holds a {result.backbone} gate; allowed: a {backbone} gate")
        results.append(result)
    if len({tuple(r.seeds) for r in results}) != 1:
        raise ComocavsError(f"the reports in {folder} are over other seeds; allowed: the same seeds")
    return results


def markdown(results: list[EvaluationResult], folder: Path) -> str:
    seeds = results[0].seeds
    lines = [
        "# The paper's backbone ranking over training seeds",
        "",
        f"The paper-setting gates at 2.0 m (`train-gate --preset paper`, shield off), each over its training seeds "
        f"as one variant, on seeds {seeds[0]}-{seeds[-1]} ({results[0].steps} steps each; a run is one (training "
        f"seed, seed) pair). Made by `scripts/paper_ranking.py {folder}` from its "
        f"`{'`, `'.join(report_name(b) for b in PAPER_BACKBONE_RANKING)}`.",
        "",
        "| gate | training seeds | runs | collisions per run [95 % CI] | per training seed | mean speed (m/s) "
        "[95 % CI] | paper avg |",
        "|---|---:|---:|---:|---|---:|---:|",
    ]
    for backbone, result in zip(PAPER_BACKBONE_RANKING, results, strict=True):
        per_policy = [
            np.mean([r.collisions for r in result.per_seed if r.policy == policy]) for policy in result.policies
        ]
        lines.append(
            f"| {backbone} | {len(result.policies)} | {len(result.per_seed)} | {result.collisions_interval().text(2)} "
            f"| {' / '.join(f'{v:.2f}' for v in per_policy)} | {result.speed_interval().text(3)} "
            f"| {PAPER_BY_BACKBONE[backbone][0]:.2f} |"
        )
    where = f"{PAPER_SETTING.name}, {PAPER_SETTING.backbone_threshold:g} m"  # as the tables name it
    lines += ["", RANKING_INTRO, "", f"- {where}: {ranking_statement(ranking_probabilities(results))}", ""]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path, help="the folder with the three reports (training/reports/paper_setting)")
    parser.add_argument("--markdown", type=Path, default=None, help="write the Markdown here too (atomically)")
    args = parser.parse_args()
    try:
        text = markdown(load(args.folder), args.folder)
    except ComocavsError as err:
        print(f"paper_ranking: {err}", file=sys.stderr)
        return 2
    print(text)
    if args.markdown is not None:
        write_text_atomic(args.markdown, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
