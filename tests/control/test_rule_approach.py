"""The rule driver's optional approach angle that shrinks at low speed (pure math on hand-built snapshots)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from snapshots import random_snapshot, rule_motions

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.control.rule import RuleDriverParams


def test_a_slower_approach_changes_only_the_steering_of_slow_cavs_far_from_their_lane(track):
    cfg = ScenarioConfig(n_cavs=12, n_slow=3)
    rng = np.random.default_rng(4)
    plain, slowed = RuleDriverParams(), RuleDriverParams(approach_full_speed=0.8, approach_floor=0.5)
    changed = 0
    for _ in range(20):
        snap = random_snapshot(track, cfg, rng)
        target = rng.integers(0, 2, cfg.n_cavs)
        (speed_a, steer_a), (speed_b, steer_b) = rule_motions(track, cfg, snap, target, plain, slowed)
        assert np.array_equal(speed_a, speed_b)  # the car following is untouched
        fast = snap.speed[: cfg.n_cavs] >= 0.8
        assert np.array_equal(steer_a[fast], steer_b[fast])  # at full speed the angle is the rule driver's
        changed += int(np.sum(steer_a[~fast] != steer_b[~fast]))
    assert changed > 0


def test_the_approach_settings_are_checked():
    with pytest.raises(ConfigError, match="approach_full_speed = 0 is out of range"):
        RuleDriverParams(approach_full_speed=0)
    with pytest.raises(ConfigError, match=r"approach_floor = 1\.5 is out of range"):
        dataclasses.replace(RuleDriverParams(), approach_floor=1.5)
