"""The one way commands write their result files: atomically, and saying so."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from comocavs_sumo.base.io import write_json_atomic, write_text_atomic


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
