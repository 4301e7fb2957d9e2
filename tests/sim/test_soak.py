"""A short version of scripts/soak.py: no vehicle lost or duplicated, SUMO's clock consistent."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytestmark = pytest.mark.sumo  # every test here runs SUMO

SOAK = Path(__file__).resolve().parents[2] / "scripts" / "soak.py"


def test_short_soak_keeps_every_vehicle_and_the_clock():
    spec = importlib.util.spec_from_file_location("soak", SOAK)
    soak = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(soak)
    result = soak.soak(steps=600, check_every=50)
    assert result["problems"] == []
    assert result["checks"] == 12 and result["episodes_terminated"] > 0  # random actions: many re-spawns
