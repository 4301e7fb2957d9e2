"""CDGMP's shipped stacks: which gates run when no ``--checkpoint`` is given.

A gate's metadata names its experts and the shield settings it was trained with, so a stack only has to name the
gates. ``taught`` is the gates and experts taught by the preview teacher (``comocavs imitate --preset
preview_teacher --seeds 0-2``): one ``seed<S>/`` folder per training seed, all of them one variant. ``v1`` is the
PPO-trained gate of ``training/checkpoints/gate_<backbone>_t<threshold>/`` with its experts. Nothing here imports
torch: the command line resolves the paths before it loads a policy.
"""

from __future__ import annotations

from pathlib import Path

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.paths import CHECKPOINT_DIR
from comocavs_sumo.learning.seeds import MODEL_FILE, gate_dir, policy_files, seed_children, variant_paths

STACKS = ("taught", "v1")
DEFAULT_STACK = "taught"
"""The stack CDGMP runs with when none is named."""
TAUGHT_DIR = "imitation"
"""Where the ``taught`` stack's seeds lie, under the checkpoints folder."""
TAUGHT_NO_SHIELD_DIR = "imitation_no_shield"
"""Where the seeds of the stack taught to drive without the shield lie (``imitate --preset no_shield``; the tables'
shield-off family of this project, not a stack ``cdgmp`` runs by default)."""
DEFAULT_BACKBONE = "transformer"
DEFAULT_THRESHOLD = 1.0


def check_stack(stack: str) -> str:
    if stack not in STACKS:
        raise ComocavsError(f"stack {stack!r} is not a CDGMP stack; allowed: {', '.join(STACKS)}")
    return stack


def named_stack(stack: str | None) -> str:
    """``stack``, checked, or the default one for None (no stack named)."""
    return check_stack(stack or DEFAULT_STACK)


def stack_gates(
    stack: str | None, backbone: str | None, threshold: float = DEFAULT_THRESHOLD, root: Path = CHECKPOINT_DIR
) -> list[Path]:
    """The gate files ``stack`` (None: the default one) runs at ``backbone`` and ``threshold``: one (``v1``), or one
    per training seed (``taught``)."""
    stack = named_stack(stack)
    name = gate_dir(backbone or DEFAULT_BACKBONE, threshold)
    if stack == "v1":
        return [Path(root) / name / MODEL_FILE]
    taught = Path(root) / TAUGHT_DIR
    try:
        return policy_files(variant_paths(taught, name))
    except ComocavsError:
        raise ComocavsError(
            f"the taught stack has no {name} in {taught}/seed<S>/; allowed: the gates it ships "
            f"({', '.join(taught_gates(root)) or 'none'}), or --stack v1"
        ) from None


def taught_gates(root: Path = CHECKPOINT_DIR) -> list[str]:
    """The gate folders the ``taught`` stack ships (those of its first training seed)."""
    seeds = seed_children(Path(root) / TAUGHT_DIR)
    return sorted(p.name for p in seeds[0].glob("gate_*") if (p / MODEL_FILE).is_file()) if seeds else []
