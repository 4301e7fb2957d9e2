"""Where the project's files live: the SUMO net, the map, the configs and the shipped policies.

In a clone (an editable install, ``make setup``) they are the repository's own folders, which the training and
tuning commands write. An installed wheel carries a copy of them as package data, ``comocavs_sumo/data/`` (the same
layout: ``sumo_net/``, ``training/configs/``, ``training/checkpoints/<policy>/model.{zip,json}``; built by
``setup.py``), read through :mod:`importlib.resources`. Every default path resolves from here, never from the
working directory; ``COMOCAVS_SUMO_NET_DIR`` and explicit paths still override.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parents[2]
"""The repository, when the package runs from a clone (see :data:`IN_SOURCE_TREE`)."""
IN_SOURCE_TREE = (SOURCE_ROOT / "pyproject.toml").is_file() and (SOURCE_ROOT / "sumo_net").is_dir()
PACKAGE_DATA_DIR = "data"
"""The folder of the package (``comocavs_sumo/data``) that holds the data in an installed wheel."""


def _package_data() -> Path:
    data = resources.files("comocavs_sumo") / PACKAGE_DATA_DIR
    if not isinstance(data, Path):  # SUMO reads real files: a package in a zip file cannot serve them
        raise RuntimeError(f"comocavs_sumo's data ({data}) is not a folder on disk; install the wheel unzipped")
    return data


DATA_ROOT = SOURCE_ROOT if IN_SOURCE_TREE else _package_data()
"""The root of the project's data: the repository in a clone, the package's ``data/`` folder in a wheel. A relative
path in a config (``experts_dir: training/checkpoints``) is read from here."""
SUMO_NET_DIR = Path(os.environ.get("COMOCAVS_SUMO_NET_DIR", DATA_ROOT / "sumo_net"))
MAP_PATH = SUMO_NET_DIR / "source" / "cpm.xml"
TRAINING_CONFIG_DIR = DATA_ROOT / "training" / "configs"
"""The training YAMLs (``expert.yaml``, ``gate.yaml``, ``monolithic.yaml``) and their presets."""
SCENARIO_DIR = TRAINING_CONFIG_DIR / "scenarios"
"""The named scenarios of the suite (``--scenario NAME`` reads ``NAME.yaml`` here)."""
LC2013_TUNED_PATH = TRAINING_CONFIG_DIR / "lc2013_tuned.yaml"
"""LC2013's parameters found by ``comocavs tune-lc2013``, which ``sumo-lc2013-tuned`` drives with."""
CHECKPOINT_DIR = DATA_ROOT / "training" / "checkpoints"
"""Where trained policies ship (and where the learned controllers look for them by default)."""
TRAINED_OUT_DIR = CHECKPOINT_DIR if IN_SOURCE_TREE else Path("training") / "checkpoints"
"""Where a training command writes by default: beside the shipped policies in a clone, under the working directory
with an installed wheel (whose package folder is no place for a user's runs)."""
NET_BASENAME = "cpm_ring"


def portable_path(path: Path) -> str:
    """A folder as a config records it: from the repository root when inside it (as the shipped configs do, so that
    a shipped policy's metadata holds in any clone), else absolute."""
    resolved = Path(path).resolve()
    return str(resolved.relative_to(DATA_ROOT)) if resolved.is_relative_to(DATA_ROOT) else str(resolved)
