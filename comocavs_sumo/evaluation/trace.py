"""Per-vehicle, per-step CSV traces: enough to recompute every evaluation metric independently.

One row per vehicle per step, lab metres, radians, paper lane numbers. ``x, y`` is the centre of
the vehicle's box; each step's rows show the state in which that step's collisions were
detected (before any re-spawn). The file appears only when the run completes (atomic rename).
"""

from __future__ import annotations

import csv
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import atomic_path
from comocavs_sumo.sim.snapshot import Snapshot

TRACE_COLUMNS = ("seed", "step", "time", "veh_id", "kind", "x", "y", "heading", "speed", "lane", "target_lane")
CAV_KIND, SLOW_KIND = "cav", "slow"


class TraceWriter:
    """Context manager that streams rows to a temp file and renames it into place on a clean exit."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._stack = ExitStack()
        self._fh: TextIO | None = None
        self._kinds: tuple[str, ...] = ()

    def __enter__(self) -> TraceWriter:
        tmp = self._stack.enter_context(atomic_path(self.path))
        self._fh = self._stack.enter_context(open(tmp, "w", newline=""))
        self._fh.write(",".join(TRACE_COLUMNS) + "\n")
        return self

    def __exit__(self, *exc: object) -> bool | None:
        return self._stack.__exit__(*exc)

    def write_step(self, seed: int, snap: Snapshot, target_lane: np.ndarray) -> None:
        """Rows of every vehicle in ``snap``; slow vehicles' target lane is the lane they keep."""
        if len(self._kinds) != snap.n_vehicles:
            self._kinds = tuple(CAV_KIND if i < snap.n_cavs else SLOW_KIND for i in range(snap.n_vehicles))
        target = np.concatenate([np.asarray(target_lane, dtype=int), snap.lane[snap.n_cavs :]])
        head = f"{seed},{snap.step},{snap.time:.4f},"
        x, y, h, v = snap.xy[:, 0].tolist(), snap.xy[:, 1].tolist(), snap.heading.tolist(), snap.speed.tolist()
        lane, tgt = snap.lane.tolist(), target.tolist()
        self._fh.write(
            "".join(
                f"{head}{vid},{kind},{x[i]!r},{y[i]!r},{h[i]!r},{v[i]!r},{lane[i]},{tgt[i]}\n"
                for i, (vid, kind) in enumerate(zip(snap.ids, self._kinds, strict=True))
            )
        )


@dataclass(frozen=True)
class Trace:
    """A trace read back as columns (numpy arrays, one entry per row)."""

    seed: np.ndarray
    step: np.ndarray
    time: np.ndarray
    veh_id: np.ndarray
    kind: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    lane: np.ndarray
    target_lane: np.ndarray

    @property
    def is_cav(self) -> np.ndarray:
        return self.kind == CAV_KIND

    def select(self, mask: np.ndarray) -> Trace:
        return Trace(**{name: getattr(self, name)[mask] for name in TRACE_COLUMNS})


def read_trace(path: Path) -> Trace:
    """Read a trace CSV; a missing file or foreign columns are a ComocavsError."""
    path = Path(path)
    if not path.is_file():
        raise ComocavsError(f"trace file not found: {path}")
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or tuple(header) != TRACE_COLUMNS:
            raise ComocavsError(f"{path} is not a comocavs trace: expected the columns {','.join(TRACE_COLUMNS)}")
        rows = list(reader)
    cols = list(zip(*rows, strict=True)) if rows else [()] * len(TRACE_COLUMNS)
    ints, floats = {"seed", "step", "lane", "target_lane"}, {"time", "x", "y", "heading", "speed"}
    try:
        data = {
            name: np.array(col, dtype=int if name in ints else float if name in floats else str)
            for name, col in zip(TRACE_COLUMNS, cols, strict=True)
        }
    except ValueError as exc:
        raise ComocavsError(f"{path} has a malformed row: {exc}") from None
    return Trace(**data)


def merge_traces(parts: list[Path], out: Path) -> None:
    """Concatenate per-seed trace files (same header) into ``out``, atomically, in the given order."""
    with atomic_path(out) as tmp, open(tmp, "w", newline="") as dst:
        dst.write(",".join(TRACE_COLUMNS) + "\n")
        for part in parts:
            with open(part, newline="") as src:
                next(src)
                for line in src:
                    dst.write(line)
