"""Atomic file writes: results are never left half-written."""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import time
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


_PROCESS_START = time.time()
"""About when this process started: temp files of this project's writers older than this are leftovers of a process
that was killed (``kill -9``, power loss) before it could remove them."""

_TEMP_CHARS = "[a-z0-9_]{8}"
"""What :mod:`tempfile` puts in the middle of a temp name."""

_STAGES: list[list[tuple[Path, Path, Path | None]]] = []
"""The open :func:`outputs_land_together` blocks, innermost last: the (temp file, output, temp folder) of each write
that lands at its end."""


class OutputError(ComocavsError):
    """An output could not be written (a full disk, no permission, a read-only file system); ``cause`` says why."""

    def __init__(self, message: str, cause: str = "") -> None:
        super().__init__(message, cause)  # both in args: the error pickles whole from a worker process
        self.cause = cause

    def __str__(self) -> str:
        return str(self.args[0])


def _is_temp_of(entry: Path, path: Path) -> bool:
    """Whether ``entry`` is a temp file or folder of this project's writes of ``path``: ``.NAME.<8>.tmp.EXT`` (a file),
    ``.NAME.<8>/`` holding nothing but ``path``'s name (``keep_name``), ``.NAME.parts-<8>/`` (a trace's parts)."""
    stem, suffix = re.escape(path.stem), re.escape(path.suffix)
    if re.fullmatch(rf"\.{stem}\.{_TEMP_CHARS}\.tmp{suffix}", entry.name):
        return entry.is_file() and not entry.is_symlink()
    if entry.is_symlink() or not entry.is_dir():
        return False
    if re.fullmatch(rf"\.{stem}\.parts-{_TEMP_CHARS}", entry.name):
        return True
    return bool(re.fullmatch(rf"\.{stem}\.{_TEMP_CHARS}", entry.name)) and {e.name for e in entry.iterdir()} <= {
        path.name
    }


def remove_stale_temps(path: Path) -> list[Path]:
    """Remove the temp files and folders that writes of ``path`` by killed processes left beside it (older than this
    process), and say which."""
    path = Path(path)
    stale = []
    for entry in path.parent.iterdir() if path.parent.is_dir() else ():
        try:
            if entry.name.startswith(f".{path.stem}.") and _is_temp_of(entry, path):
                if entry.lstat().st_mtime < _PROCESS_START:
                    shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
                    stale.append(entry)
        except OSError:  # gone meanwhile, or not ours to remove: leave it
            continue
    return stale


@contextmanager
def outputs_land_together() -> Iterator[None]:
    """Every :func:`atomic_path` write inside the block lands at its end, all together; on any error or stop signal
    none does (each one's temp file is removed). A run's trace, JSON and pictures then never disagree."""
    pending: list[tuple[Path, Path, Path | None]] = []
    _STAGES.append(pending)
    try:
        yield
    except BaseException:
        for tmp, _, folder in pending:
            _discard(tmp, folder)
        raise
    finally:
        _STAGES.remove(pending)
    for tmp, final, folder in pending:
        os.replace(tmp, final)
        if folder is not None:
            folder.rmdir()


def _discard(tmp: Path, folder: Path | None) -> None:
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)
    else:
        tmp.unlink(missing_ok=True)


@contextmanager
def atomic_path(path: Path, *, keep_name: bool = False) -> Iterator[Path]:
    """Yield a temp path beside ``path`` (same suffix, so writers that go by it still work); rename it into place on
    success (at the end of the enclosing :func:`outputs_land_together`, if any). With ``keep_name`` the temp file has
    ``path``'s own name, in a hidden folder beside it (for writers that record their file name inside the file, as
    SUMO does in its outputs' headers).

    On any error the temp file is removed and ``path`` is left as it was; an ``OSError`` (a full disk, no permission)
    becomes one :class:`OutputError` naming ``path``. Temp files that killed writers of ``path`` left are removed
    first.
    """
    path = check_output_path(path)
    remove_stale_temps(path)
    folder: Path | None = None
    try:
        if keep_name:
            folder = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.stem}."))
            tmp_path = folder / path.name
        else:
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
            os.close(fd)
            tmp_path = Path(tmp)
    except OSError as exc:
        raise cannot_write(path, exc) from exc
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o644)
        if _STAGES:
            _STAGES[-1].append((tmp_path, path, folder))
            return
        os.replace(tmp_path, path)
        if folder is not None:
            folder.rmdir()
    except OSError as exc:
        _discard(tmp_path, folder)
        raise cannot_write(path, exc) from exc
    except BaseException:
        _discard(tmp_path, folder)
        raise


def cannot_write(path: Path, exc: OSError | OutputError) -> OutputError:
    """The one error of an output that could not be written, naming it and the cause."""
    cause = exc.cause if isinstance(exc, OutputError) else f"{exc.strerror or exc} (errno {exc.errno})"
    unwritten = "; no output of this run was written" if _STAGES else ""
    return OutputError(f"cannot write {path}: {cause}{unwritten}", cause)


def parts_folder(path: Path | None) -> tempfile.TemporaryDirectory[str]:
    """A temp folder for the parts that are merged into ``path`` (beside it, so a leftover is found and removed by
    the next write of ``path``; in the system's temp folder without one)."""
    if path is None:
        return tempfile.TemporaryDirectory(prefix="comocavs-parts-")
    return tempfile.TemporaryDirectory(dir=Path(path).parent, prefix=f".{Path(path).stem}.parts-")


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
