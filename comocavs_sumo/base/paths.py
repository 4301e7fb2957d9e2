"""Where the project's files live (repository layout; the package is installed in editable mode)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
SUMO_NET_DIR = Path(os.environ.get("COMOCAVS_SUMO_NET_DIR", REPO_ROOT / "sumo_net"))
MAP_PATH = SUMO_NET_DIR / "source" / "cpm.xml"
TRAINING_CONFIG_DIR = REPO_ROOT / "training" / "configs"
SCENARIO_DIR = TRAINING_CONFIG_DIR / "scenarios"
LC2013_TUNED_PATH = TRAINING_CONFIG_DIR / "lc2013_tuned.yaml"
"""LC2013's parameters found by ``comocavs tune-lc2013``, which ``sumo-lc2013-tuned`` drives with."""
"""The named scenarios of the suite (``--scenario NAME`` reads ``NAME.yaml`` here)."""
"""The training YAMLs (``expert.yaml``, ``gate.yaml``, ``monolithic.yaml``) and their presets."""
NET_BASENAME = "cpm_ring"
