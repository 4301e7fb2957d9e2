"""Every preset of the shipped training YAMLs loads into its validated config: a typo or a value out of range in a
preset nobody has run lately is caught here, not at the start of someone's training."""

from __future__ import annotations

import pytest
import yaml

from comocavs_sumo.base.paths import TRAINING_CONFIG_DIR
from comocavs_sumo.learning.imitation import gate_training_config, load_imitation_config
from comocavs_sumo.learning.kinds import load_config

KINDS = ("expert", "gate", "monolithic")


def _presets(file: str) -> list[str]:
    return sorted(yaml.safe_load((TRAINING_CONFIG_DIR / file).read_text()).get("presets", {}))


@pytest.mark.parametrize(
    ("kind", "preset"), [(kind, p) for kind in KINDS for p in [None, *_presets(f"{kind}.yaml")]], ids=str
)
def test_every_training_preset_loads(kind, preset):
    cfg = load_config(kind, TRAINING_CONFIG_DIR / f"{kind}.yaml", preset)
    assert cfg.ppo.n_iters > 0


@pytest.mark.parametrize("preset", [None, *_presets("imitation.yaml")], ids=str)
def test_every_imitation_preset_loads_with_the_gate_it_teaches(preset, tmp_path):
    cfg = load_imitation_config(TRAINING_CONFIG_DIR / "imitation.yaml", preset)
    gate = gate_training_config(cfg, tmp_path)
    assert gate.env.observation.neighbours >= 1
