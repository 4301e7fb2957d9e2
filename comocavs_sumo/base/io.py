"""Atomic file writes: results are never left half-written."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from comocavs_sumo.base.errors import ComocavsError


def check_output_path(path: Path) -> Path:
    """Fail early (before a long run) when ``path`` cannot be written: its folder must exist, and it must not be a
    folder."""
    path = Path(path)
    if not path.parent.is_dir():
        raise ComocavsError(f"output directory does not exist: {path.parent}")
    if path.is_dir():
        raise ComocavsError(f"output path is a directory, expected a file name: {path}")
    return path


@contextmanager
def atomic_path(path: Path, *, keep_name: bool = False) -> Iterator[Path]:
    """Yield a temp path beside ``path`` (same suffix, so writers that go by it still work); rename it into place on
    success. With ``keep_name`` the temp file has ``path``'s own name, in a hidden folder beside it (for writers that
    record their file name inside the file, as SUMO does in its outputs' headers).

    On any error the temp file is removed and ``path`` is left as it was.
    """
    path = check_output_path(path)
    if keep_name:
        with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.stem}.") as folder:
            tmp_path = Path(folder) / path.name
            yield tmp_path
            os.chmod(tmp_path, 0o644)
            os.replace(tmp_path, path)
        return
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o644)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temp file beside ``path``, then rename it into place."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temp file beside ``path``, then rename it into place."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json_atomic(path: Path, data: Any) -> None:
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=False) + "\n")
