"""SUMO's floating-car data (FCD) of a run: where each seed's file goes.

SUMO writes the FCD itself (``--fcd-output``) in its own units: SUMO metres, ten per lab metre
(the net is built 10 times larger, see :mod:`comocavs_sumo.base.units`), front-bumper positions,
compass angles (degrees clockwise from north), seconds. Those are the units the net and SUMO's
tools use, so the file opens in sumolib and SUMO's plotting tools as it is. To compare with a
trace: lab centre = (x, y) / 10 - (length / 2) * (cos psi, sin psi), psi = radians(90 - angle).
The moved CAVs' positions and angles are exactly those of the trace; their ``speed`` is SUMO's
own reckoning of the placement.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import check_output_path


def fcd_paths(path: Path | None, seeds: Sequence[int]) -> dict[int, Path]:
    """Where each seed's floating-car data goes: ``path`` itself for one seed, ``STEM.seedS.xml`` beside it for
    several (SUMO writes one file per run). Checked before any run."""
    if path is None:
        return {}
    path = check_output_path(Path(path))
    if path.suffix.lower() != ".xml":
        raise ComocavsError(f"cannot write FCD to {path.name}: SUMO's FCD output is XML; allowed: a .xml file name")
    seeds = [int(s) for s in seeds]
    if len(seeds) == 1:
        return {seeds[0]: path}
    return {seed: path.with_name(f"{path.stem}.seed{seed}{path.suffix}") for seed in seeds}
