"""Results compared across runs: everything but the wall-clock timings, as text to compare byte for byte."""

from __future__ import annotations

import json
from typing import Any

from comocavs_sumo.evaluation.metrics import TIMING_FIELDS


def without_timings(value: Any) -> Any:
    """``value`` (JSON data) with every TIMING_FIELDS key left out, at any depth."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if k not in TIMING_FIELDS}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def numbers_text(data: Any) -> str:
    """An evaluation's JSON data without its timings, as canonical text."""
    return json.dumps(without_timings(data), sort_keys=True)
