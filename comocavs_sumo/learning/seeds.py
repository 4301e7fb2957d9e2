"""Training seeds: a policy trained with several seeds is one folder with a ``seed<S>/`` folder per seed.

``train-expert``, ``train-gate`` and ``train-monolithic`` write that layout with ``--seeds``; ``evaluate`` and
``compare`` take such a folder (or several checkpoints) as one variant, whose runs are every (training seed,
evaluation seed) pair. Nothing here imports torch: the command line resolves the paths before it loads a policy.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

from comocavs_sumo.base.errors import ComocavsError

SEED_DIR = "seed{seed}"
"""One training seed's output folder inside a folder of seeds."""
MODEL_FILE = "model.zip"
_SEED_DIR_PATTERN = re.compile(r"seed(\d+)")


def seed_dir(out: Path, seed: int) -> Path:
    """Where the policy of training seed ``seed`` goes in the folder of seeds ``out``."""
    return Path(out) / SEED_DIR.format(seed=seed)


def seed_folders(folder: Path) -> list[Path]:
    """The ``seed<S>/`` folders of ``folder`` that hold a trained policy, by seed."""
    found = []
    for child in Path(folder).iterdir() if Path(folder).is_dir() else ():
        match = _SEED_DIR_PATTERN.fullmatch(child.name)
        if match and (child / MODEL_FILE).is_file():
            found.append((int(match.group(1)), child))
    return [path for _, path in sorted(found)]


def policy_files(paths: Sequence[Path]) -> list[Path]:
    """The policy files that ``paths`` name: a ``.zip`` itself, a run's folder its ``model.zip``, a folder of seeds
    every seed's. Every path must name at least one, and none twice."""
    files: list[Path] = []
    for path in map(Path, paths):
        if path.is_file():
            files.append(path)
        elif (path / MODEL_FILE).is_file():
            files.append(path / MODEL_FILE)
        elif seed_folders(path):
            files += [folder / MODEL_FILE for folder in seed_folders(path)]
        else:
            raise ComocavsError(
                f"no policy at {path}: allowed: a {MODEL_FILE}, a folder with one, or a folder of seed<S>/ folders "
                "with one each"
            )
    resolved = [f.resolve() for f in files]
    if len(set(resolved)) != len(resolved):
        raise ComocavsError(f"--checkpoint names a policy twice: {' '.join(map(str, paths))}")
    return files
