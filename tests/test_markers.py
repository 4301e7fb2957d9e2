"""The ``sumo`` marker is honest: a test without it cannot start SUMO (see conftest.sumo_only_where_marked)."""

from __future__ import annotations

import pytest

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.sim.cosim import CoSimulation


def test_a_test_without_the_sumo_marker_cannot_start_sumo(track):
    sim = CoSimulation(ScenarioConfig(n_cavs=1, n_slow=0), track=track)
    try:
        with pytest.raises(AssertionError, match=r"not marked @pytest\.mark\.sumo"):
            sim.reset(0)
    finally:
        sim.close()
