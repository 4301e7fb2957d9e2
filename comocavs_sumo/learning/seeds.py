"""Training seeds: a policy trained with several seeds is one folder with a ``seed<S>/`` folder per seed.

``train-expert``, ``train-gate`` and ``train-monolithic`` write that layout with ``--seeds``; ``evaluate`` and
``compare`` take such a folder (or several checkpoints) as one variant, whose runs are every (training seed,
evaluation seed) pair. Experts trained with several seeds are an experts folder whose lane folders are folders of
seeds (``expert_lane<L>/seed<S>/``). Nothing here imports torch: the command line resolves the paths before it
loads a policy.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from pathlib import Path

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.lanes import N_LANES
from comocavs_sumo.control.base import ControllerOptions

SEED_DIR = "seed{seed}"
"""One training seed's output folder inside a folder of seeds."""
MODEL_FILE = "model.zip"
_SEED_DIR_PATTERN = re.compile(r"seed(\d+)")


def expert_dir(lane: int) -> str:
    """Folder name of the lane-``lane`` expert (under an experts folder: ``training/checkpoints`` or a run's)."""
    return f"expert_lane{lane}"


GATE_FAMILY, PAPER_GATE_FAMILY = "gate", "paper"
"""Folder prefixes of the shipped gates: the project's own (``gate_``: shield, ``fast`` preset) and the paper's
setting (``paper_``: its hyper-parameters and rewards, shield off)."""


def gate_dir(backbone: str, safety_threshold: float, family: str = GATE_FAMILY) -> str:
    """Folder name of a gate: its family (:data:`GATE_FAMILY` or :data:`PAPER_GATE_FAMILY`), backbone and
    safety threshold."""
    return f"{family}_{backbone}_t{safety_threshold:g}"


def seed_dir(out: Path, seed: int) -> Path:
    """Where the policy of training seed ``seed`` goes in the folder of seeds ``out``."""
    return Path(out) / SEED_DIR.format(seed=seed)


def seed_folders(folder: Path) -> list[Path]:
    """The ``seed<S>/`` folders of ``folder`` that hold a trained policy, by seed."""
    return [child for child in seed_children(Path(folder)) if (child / MODEL_FILE).is_file()]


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


def variant_paths(root: Path, name: str) -> list[Path]:
    """The policies named ``name`` (a run folder's name, e.g. ``gate_transformer_t1``) in ``root``, as one variant:
    ``root/name`` (a run folder or a folder of seeds, what ``train-gate --seeds`` writes), else every
    ``root/seed<S>/name`` (what ``imitate --seeds`` writes: each seed's gate beside its own experts)."""
    direct = Path(root) / name
    if direct.exists():
        return [direct]
    seeds = [folder / name for folder in seed_children(Path(root)) if (folder / name / MODEL_FILE).is_file()]
    if not seeds:
        raise ComocavsError(
            f"no {name} in {root}: allowed: {root}/{name}/ (a run folder or a folder of seed<S>/ folders) or "
            f"{root}/seed<S>/{name}/"
        )
    return seeds


def seed_children(folder: Path) -> list[Path]:
    """The ``seed<S>/`` folders in ``folder``, by seed (seed2 before seed10)."""
    children = folder.iterdir() if folder.is_dir() else ()
    found = [(seed_of(child), child) for child in children if child.is_dir() and seed_of(child) is not None]
    return [path for _, path in sorted(found)]


def seed_of(folder: Path) -> int | None:
    """The training seed of a ``seed<S>/`` folder (None for any other folder)."""
    match = _SEED_DIR_PATTERN.fullmatch(Path(folder).name)
    return int(match.group(1)) if match else None


def expert_seeds(root: Path) -> list[int]:
    """The training seeds of the experts folder ``root`` (the same in both lanes); [] when each of its lane folders
    holds one expert."""
    per_lane = [[seed_of(f) for f in seed_folders(Path(root) / expert_dir(lane))] for lane in range(N_LANES)]
    if per_lane[0] != per_lane[1]:
        found = ", ".join(f"{expert_dir(lane)}: {_seed_list(seeds)}" for lane, seeds in enumerate(per_lane))
        raise ComocavsError(f"the experts in {root} have other training seeds per lane ({found}); allowed: the same")
    return per_lane[0]  # type: ignore[return-value]


def _seed_list(seeds: Sequence[int | None]) -> str:
    return " ".join(map(str, seeds)) or "none"


def policy_variants(options: ControllerOptions, checkpoints: Sequence[Path] | None) -> list[ControllerOptions]:
    """The options of each policy of one variant: one per gate file that ``checkpoints`` name (one without) and, when
    ``options.experts`` holds experts of several training seeds, one per experts seed. A gate and experts that both
    have several seeds pair by seed: gate seed S drives with experts seed S (as ``train-gate --seeds`` trains them)."""
    files: list[Path | None] = [None] if not checkpoints else list(policy_files(checkpoints))
    experts = [] if options.experts is None else expert_seeds(options.experts)
    if not experts:
        return [dataclasses.replace(options, checkpoint=f) for f in files]
    if len(files) == 1:
        return [dataclasses.replace(options, checkpoint=files[0], experts_seed=s) for s in experts]
    gate_seeds = [None if f is None else seed_of(f.parent) for f in files]
    if gate_seeds != experts:
        raise ComocavsError(
            f"--checkpoint names gates of training seeds {_seed_list(gate_seeds)} and --experts {options.experts} "
            f"experts of seeds {_seed_list(experts)}; allowed: several of one of them, or the same seeds in both "
            "(gate seed S then drives with experts seed S)"
        )
    return [dataclasses.replace(options, checkpoint=f, experts_seed=s) for f, s in zip(files, experts, strict=True)]
