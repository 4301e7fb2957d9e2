"""Shared fixtures. SUMO tests use the real libsumo; libsumo allows one simulation per process,
so every fixture closes its simulation before the next test starts one.

Tests that run SUMO carry the ``sumo`` marker, so that ``pytest -m "not sumo"`` runs the rest
alone in seconds; a test without the marker that starts a simulation fails (see
:func:`sumo_only_where_marked`), so the marker cannot silently go stale.
"""

from __future__ import annotations

import signal

import libsumo
import pytest

from comocavs_sumo.base.config import ScenarioConfig, SumoParams
from comocavs_sumo.base.paths import MAP_PATH
from comocavs_sumo.geometry.track import load_track
from comocavs_sumo.sim.cosim import CoSimulation
from comocavs_sumo.sim.sumo_sim import SumoSimulation

# A shell starts a background job with SIGINT ignored, and an ignored signal stays ignored in every child: the tests
# that send SIGINT to a command (as Ctrl-C would) need it caught there, wherever pytest was started.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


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


@pytest.fixture(autouse=True)
def sumo_only_where_marked(request, monkeypatch):
    """Refuse to start SUMO in a test that is not marked ``sumo``."""
    if request.node.get_closest_marker("sumo") is not None:
        return

    def refuse(*_args, **_kwargs):
        raise AssertionError(f"{request.node.nodeid} starts SUMO but is not marked @pytest.mark.sumo")

    monkeypatch.setattr(libsumo.simulation, "start", refuse)
    monkeypatch.setattr(libsumo.simulation, "load", refuse)
    monkeypatch.setattr(SumoSimulation, "_launch", refuse)  # a SUMO or sumo-gui process over TraCI
