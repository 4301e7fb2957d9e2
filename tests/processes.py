"""What processes are still running: the tests of stop signals and copies check that nothing was left behind."""

from __future__ import annotations

from pathlib import Path


def running_in_group(pgid: int) -> list[str]:
    """The command lines of the running processes of process group ``pgid`` (a run started in a session of its own);
    zombies have ended and are not listed."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit():
                state, _, group = (entry / "stat").read_text().rsplit(")", 1)[1].split()[:3]
                if int(group) == pgid and state != "Z":
                    found.append((entry / "cmdline").read_bytes().replace(b"\0", b" ").decode())
        except OSError:
            continue
    return found
