"""The classical driver on the real simulation: it overtakes slow traffic without colliding."""

from __future__ import annotations

import numpy as np
import pytest

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.evaluation.runner import evaluate

pytestmark = pytest.mark.sumo  # every test here runs SUMO


def test_rule_driver_default_scenario_is_collision_free_and_fast():
    (result,) = evaluate("rule", ScenarioConfig(), [1], steps=600, progress=False).per_seed
    assert result.collisions == 0
    assert result.lane_changes > 0  # it overtakes the slow vehicles
    assert result.mean_speed > 0.6  # well above the 0.2-0.4 m/s slow traffic


def test_keeps_lane_centre_on_curves(make_cosim):
    from comocavs_sumo.control.rule import RuleController

    sim = make_cosim(n_cavs=2, n_slow=0)
    snap = sim.reset(0)
    driver = RuleController(sim.track, sim.cfg)
    driver.reset(snap)
    errors = []
    for _ in range(300):  # two laps at full speed
        cmd = driver.act(sim.snapshot)
        sim.step(cmd.speed, cmd.steering)
        errors.append(sim.snapshot.offset - sim.track.lane_centre_offset[cmd.target_lane])
    assert np.abs(np.array(errors[30:])).max() < 0.02  # margin to the solid line is 0.0215 m


def test_rule_behind_the_shield_is_capped_and_checked_by_it():
    """``rule-shield``: the same driver, its speed capped and its lane decisions checked by CDGMP's shield."""
    plain = evaluate("rule", ScenarioConfig(), [1], steps=600, progress=False).per_seed[0]
    shielded = evaluate("rule-shield", ScenarioConfig(), [1], steps=600, progress=False).per_seed[0]
    assert plain.shield_capped_by_safe_speed == 0 and plain.shield_vetoes == 0  # no shield, nothing reported
    assert shielded.shield_capped_by_safe_speed > 0 and shielded.shield_vetoes > 0
    assert shielded.cav_cav == shielded.cav_slow == 0
    assert shielded.mean_speed < plain.mean_speed  # the caps bind
