"""Whether two result files hold the same numbers, timings aside: evaluation / compare / tables JSON, or trace CSV byte
for byte.

    .venv/bin/python scripts/same_results.py training/reports/baselines.json /tmp/new/baselines.json [more pairs ...]

Prints one line per pair (the first difference, if any) and exits 1 when any pair differs. A
refactor that is not meant to change behaviour re-runs the committed reports and checks them
with this.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

TIMING_KEYS = {"decide_ms", "wall_s", "steps_per_s", "reset_ms", "version"}
"""Keys whose values are wall-clock timings (or the writer's version), not results."""


def first_difference(a: Any, b: Any, where: str = "") -> str | None:
    """Where ``a`` and ``b`` first differ (JSON values; TIMING_KEYS ignored), or None when they agree exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key in TIMING_KEYS:
                continue
            if key not in a or key not in b:
                return f"{where}.{key}: only in one file"
            found = first_difference(a[key], b[key], f"{where}.{key}")
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{where}: {len(a)} against {len(b)} entries"
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            found = first_difference(x, y, f"{where}[{k}]")
            if found:
                return found
        return None
    return None if a == b else f"{where}: {a!r} against {b!r}"


def compare(a: Path, b: Path) -> str | None:
    if a.suffix == ".json":
        return first_difference(json.loads(a.read_text()), json.loads(b.read_text()))
    return None if a.read_bytes() == b.read_bytes() else "the bytes differ"


def main(argv: list[str]) -> int:
    if len(argv) < 2 or len(argv) % 2:
        print("usage: same_results.py A B [A B ...]", file=sys.stderr)
        return 2
    differ = False
    for a, b in zip(argv[::2], argv[1::2], strict=True):
        found = compare(Path(a), Path(b))
        differ |= found is not None
        print(f"{'DIFFERENT' if found else 'same'}: {a} {b}{f' ({found})' if found else ''}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
