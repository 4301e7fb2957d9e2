"""Every evaluation cell of two report folders side by side: collisions (and the slow vehicles' share of them), mean
speed and its change, for a change that is meant to move numbers (a fidelity fix, a retrained policy).

    .venv/bin/python scripts/before_after.py training/reports /tmp/reports [--markdown OUT.md]

A cell is an evaluation result (an object with ``controller`` and ``summary``) in a JSON report found in both folders
under the same relative path, at the same place in it (suite: scenario and controller; tables and compare: the row).
Cells only in one folder are listed by name. Prints the Markdown table (and writes it with --markdown).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def cells(data: Any, where: str = "") -> Iterator[tuple[str, dict]]:
    """(place, summary) of every evaluation result in a report, depth first."""
    if isinstance(data, dict):
        if "controller" in data and isinstance(data.get("summary"), dict):
            yield where, data["summary"]
            return
        for key, value in data.items():
            yield from cells(value, f"{where}/{key}" if where else str(key))
    elif isinstance(data, list):
        for k, value in enumerate(data):
            name = value.get("controller") if isinstance(value, dict) else None
            yield from cells(value, f"{where}[{name or k}]")


def report_cells(folder: Path) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for path in sorted(folder.rglob("*.json")):
        rel = path.relative_to(folder).as_posix()
        for where, summary in cells(json.loads(path.read_text())):
            out[f"{rel}: {where}"] = summary
    return out


def row(name: str, a: dict, b: dict) -> str:
    speed_a, speed_b = a["mean_speed"], b["mean_speed"]
    change = 100.0 * (speed_b / speed_a - 1.0) if speed_a else float("nan")
    return (
        f"| {name} | {a['collisions_avg']:.2f} | {b['collisions_avg']:.2f} | {a.get('slow_into_cav_avg', 0.0):.2f} | "
        f"{b.get('slow_into_cav_avg', 0.0):.2f} | {speed_a:.3f} | {speed_b:.3f} | {change:+.1f} % |"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("before", type=Path, help="folder of the reports before the change (e.g. training/reports)")
    p.add_argument("after", type=Path, help="folder of the same reports re-run after it")
    p.add_argument("--markdown", type=Path, default=None, help="also write the table here")
    args = p.parse_args()
    before, after = report_cells(args.before), report_cells(args.after)
    both = [k for k in after if k in before]
    lines = [
        "| cell | collisions before | after | slow into CAV before | after | speed before (m/s) | after | change |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [row(k, before[k], after[k]) for k in both]
    rerun = {k.split(":")[0] for k in after}
    missing = [k for k in before if k not in after and k.split(":")[0] in rerun]
    if missing:
        lines += ["", "Only before: " + ", ".join(missing)]
    new = [k for k in after if k not in before]
    if new:
        lines += ["", "Only after: " + ", ".join(new)]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.markdown:
        args.markdown.write_text(text)


if __name__ == "__main__":
    main()
