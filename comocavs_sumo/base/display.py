"""The X display that sumo-gui opens its window on: the user's, or a virtual one (Xvfb) on a machine without one.

A run with ``--gui`` on a desktop shows the window there. Without a display (a server, CI), a
private Xvfb screen is started for the run, so screenshots and the GUI's numbers still work; it
takes no TCP connections and stops with the run.
"""

from __future__ import annotations

import os
import select
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager

from comocavs_sumo.base.errors import ComocavsError

VIRTUAL_SCREEN = "1280x1024x24"
"""Size and depth of the virtual screen (room for sumo-gui's window)."""
XVFB_START_TIMEOUT_S = 15.0


def display_available() -> str | None:
    """Why sumo-gui could not open a window here, or None when it can (a display is set, or Xvfb is installed)."""
    if os.environ.get("DISPLAY") or shutil.which("Xvfb"):
        return None
    return "DISPLAY is not set and Xvfb is not installed (apt-get install xvfb)"


def check_display() -> None:
    """A one-line error when sumo-gui could not open a window here."""
    reason = display_available()
    if reason is not None:
        raise ComocavsError(f"sumo-gui needs a display: {reason}; or run it on a desktop")


@contextmanager
def gui_display() -> Iterator[str]:
    """The display name for sumo-gui: $DISPLAY when set, else a private Xvfb screen kept for the block."""
    current = os.environ.get("DISPLAY")
    if current:
        yield current
        return
    check_display()
    read_end, write_end = os.pipe()
    try:
        # -displayfd: Xvfb picks a free display number and writes it to the pipe once it accepts clients.
        xvfb = subprocess.Popen(
            [shutil.which("Xvfb") or "Xvfb", "-displayfd", str(write_end), "-screen", "0", VIRTUAL_SCREEN,
             "-nolisten", "tcp"],
            pass_fds=(write_end,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
    finally:
        os.close(write_end)
    try:
        with os.fdopen(read_end, "rb") as pipe:
            ready, _, _ = select.select([pipe], [], [], XVFB_START_TIMEOUT_S)
            number = pipe.readline().decode().strip() if ready else ""
        if not number.isdigit():
            raise ComocavsError(f"Xvfb did not start a virtual display within {XVFB_START_TIMEOUT_S:.0f} s")
        yield f":{number}"
    finally:
        xvfb.terminate()
        try:
            xvfb.wait(timeout=5)
        except subprocess.TimeoutExpired:
            xvfb.kill()
            xvfb.wait()
