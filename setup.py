"""The wheel carries the project's data as package data: ``comocavs_sumo/data/`` (see ``comocavs_sumo/base/paths.py``).

Everything else is in ``pyproject.toml``. A clone reads the repository's own folders, so an editable install copies
nothing.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
DATA_FOLDERS = ("sumo_net", "training/configs")
"""Copied whole: the SUMO net and its source map, the training configs, presets, scenarios and sweep grids."""
POLICY_FILES = ("model.zip", "model.json")
"""Of every shipped policy under ``training/checkpoints`` (not its TensorBoard logs, curves or checkpoints), but the
training-seed variants of ``seeds/`` (measured in the reports; no default uses them)."""
SKIPPED = ("__pycache__", "*.pyc", ".*")


class BuildPyWithData(build_py):
    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        data = Path(self.build_lib) / "comocavs_sumo" / "data"
        shutil.rmtree(data, ignore_errors=True)
        for folder in DATA_FOLDERS:
            shutil.copytree(ROOT / folder, data / folder, ignore=shutil.ignore_patterns(*SKIPPED))
        checkpoints = ROOT / "training" / "checkpoints"
        for name in POLICY_FILES:
            for path in sorted(checkpoints.rglob(name)):
                if path.relative_to(checkpoints).parts[0] == "seeds":
                    continue
                target = data / "training" / "checkpoints" / path.relative_to(checkpoints)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(path, target)


setup(cmdclass={"build_py": BuildPyWithData})
