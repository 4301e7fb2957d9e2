"""Shared fixtures. SUMO tests use the real libsumo; libsumo allows one simulation per process,
so every fixture closes its simulation before the next test starts one."""

from __future__ import annotations

import pytest

from comocavs_sumo.base.config import ScenarioConfig, SumoParams
from comocavs_sumo.base.paths import MAP_PATH
from comocavs_sumo.geometry.track import load_track
from comocavs_sumo.sim.cosim import CoSimulation


@pytest.fixture(scope="session")
def track():
    return load_track(MAP_PATH)


@pytest.fixture
def make_cosim():
    """Factory for a CoSimulation that is always closed after the test."""
    sims: list[CoSimulation] = []

    def factory(**overrides) -> CoSimulation:
        sumo = overrides.pop("sumo", SumoParams())
        sim = CoSimulation(ScenarioConfig(sumo=sumo, **overrides))
        sims.append(sim)
        return sim

    yield factory
    for sim in sims:
        sim.close()
