"""The one way commands write their result files: atomically, and saying so."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from comocavs_sumo.base.io import write_json_atomic, write_text_atomic

if TYPE_CHECKING:
    from comocavs_sumo.evaluation.results import EvaluationResult


def write_output(path: Path | None, content: Any) -> None:
    """Write ``content`` to ``path`` (text as it is, anything else as JSON) and print ``wrote PATH``; nothing when
    ``path`` is None."""
    if path is None:
        return
    if isinstance(content, str):
        write_text_atomic(path, content)
    else:
        write_json_atomic(path, content)
    print(f"wrote {path}")


def report_written(path: Path | None) -> None:
    """Print ``wrote PATH`` for a file a command wrote itself (a trace, a picture)."""
    if path is not None:
        print(f"wrote {path}")


def exit_status(results: Sequence[EvaluationResult]) -> int:
    """A command's exit status once its outputs are written: 0, or 2 with one line naming the seeds that have no run
    (their process died each time, see :data:`comocavs_sumo.evaluation.runner.RUNS_PER_SEED`)."""
    from comocavs_sumo.evaluation.runner import without_runs

    line = without_runs(results)
    if line is None:
        return 0
    print(f"comocavs: error: {line}", file=sys.stderr)
    return 2
