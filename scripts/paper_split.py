"""An evaluation JSON split into seeds 0-5 and 6-11, as the rows of the paper-setting table of
training/checkpoints/README.md: collisions avg, best, CAV-CAV / CAV-slow / departures summed over the runs, mean
speed and lane changes per run (a gate of several training seeds has a run per seed of each; the seeds cell counts
them).

    .venv/bin/python scripts/paper_split.py training/reports/paper_setting/*.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def split(path: Path) -> str:
    runs = json.loads(path.read_text())["per_seed"]
    lines = []
    for seeds in (range(0, 6), range(6, 12)):
        rows = [r for r in runs if r["seed"] in seeds]  # a gate of several training seeds: a run per seed of each
        n = len(rows)
        cells = [
            f"{seeds.start}-{seeds.stop - 1}" + (f" ({n} runs)" if n != len(seeds) else ""),
            f"{sum(r['collisions'] for r in rows) / n:.2f}",
            str(min(r["collisions"] for r in rows)),
            *(str(sum(r[k] for r in rows)) for k in ("cav_cav", "cav_slow", "road_departures")),
            f"{sum(r['mean_speed'] for r in rows) / n:.3f}",
            f"{sum(r['lane_changes'] for r in rows) / n:.1f}",
        ]
        lines.append(f"| {path.stem} | {' | '.join(cells)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    for name in sys.argv[1:]:
        print(split(Path(name)))
