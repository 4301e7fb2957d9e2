"""Stop signals (SIGINT, SIGTERM) as an exception that unwinds cleanly, and a way for long work to stop at a safe point.

A scheduler's preemption, ``kill`` and Ctrl-C all mean "stop": the command line makes both signals raise
:class:`Stopped`, so that every ``finally`` and ``with`` on the way out runs (worker processes and SUMO instances are
stopped, temp files removed) and the command ends with one line and 128 + the signal's number. Training defers the
first signal to its next iteration boundary with :func:`deferred_stop`, saves a checkpoint there and says so; a
second signal stops at once.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType

from comocavs_sumo.base.io import write_text_atomic

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Stopped(BaseException):
    """A stop signal arrived (a BaseException, like KeyboardInterrupt: ``except Exception`` does not swallow it)."""

    def __init__(self, signum: int, note: str = "") -> None:
        super().__init__(signum, note)
        self.signum = signum
        self.note = note
        """What was kept (e.g. the checkpoint a training saved), for the one line the command line prints."""

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_status(self) -> int:
        return 128 + self.signum

    def __str__(self) -> str:
        return f"stopped by {self.name}" + (f"; {self.note}" if self.note else "")


def _raise(signum: int, _frame: FrameType | None) -> None:
    raise Stopped(signum)


def _caught() -> list[int]:
    """The stop signals this process does not ignore (a shell starts background jobs with SIGINT ignored: so be it)."""
    return [signum for signum in STOP_SIGNALS if signal.getsignal(signum) is not signal.SIG_IGN]


def raise_on_stop_signals() -> None:
    """Make SIGINT and SIGTERM raise :class:`Stopped` in this (the main) thread."""
    for signum in _caught():
        signal.signal(signum, _raise)


class StopFlag:
    """Set by the first stop signal inside :func:`deferred_stop`: the work checks it at its safe points."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __bool__(self) -> bool:
        return self.signum is not None


class StopFile(StopFlag):
    """A stop that another process asks for by writing a file holding the signal's number: how a sweep's driver,
    stopped by a signal, asks its Ray trials (other processes, maybe other machines on a shared file system) to stop
    at their next iteration boundary. Reads the file at most every ``every`` seconds."""

    def __init__(self, path: Path, every: float = 0.5) -> None:
        super().__init__()
        self.path, self.every = Path(path), every
        self._next_look = 0.0

    def __bool__(self) -> bool:
        if self.signum is None and time.monotonic() >= self._next_look:
            self._next_look = time.monotonic() + self.every
            try:
                self.signum = int(self.path.read_text())
            except FileNotFoundError:
                pass
        return self.signum is not None

    def request(self, signum: int) -> None:
        """Ask every reader of the file to stop (``signum``: the signal the asker got)."""
        write_text_atomic(self.path, str(signum))

    def withdraw(self) -> None:
        self.path.unlink(missing_ok=True)


@contextmanager
def deferred_stop() -> Iterator[StopFlag]:
    """Inside the block the first stop signal only sets the yielded flag; a second one raises :class:`Stopped` at once.
    Outside the main thread (a Ray trial, a test's thread) signals cannot be caught: the flag stays unset."""
    flag = StopFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def defer(signum: int, _frame: FrameType | None) -> None:
        if flag:
            raise Stopped(signum)
        flag.signum = signum

    previous = {signum: signal.signal(signum, defer) for signum in _caught()}
    try:
        yield flag
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
