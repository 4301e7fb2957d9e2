"""SUMO's own lane-change models as baselines: SUMO drives the CAVs, the controller only reports.

The CAVs are SUMO vehicles of the same size and speed limit as the bicycle-model CAVs
(``ScenarioConfig.sumo_driver`` sets the car-following and lateral speeds), on the same traffic:
the same seed places every vehicle at the same start, and collisions are counted by the same code.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig, SumoDriverParams, from_dict, load_yaml, validate_scenario
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.lanes import LEFT_LANE, RIGHT_LANE, lane_from_offset
from comocavs_sumo.base.paths import LC2013_TUNED_PATH
from comocavs_sumo.control.base import Commands, Controller
from comocavs_sumo.sim.snapshot import Snapshot

MOVING_ACROSS_SPEED = 0.02
"""Lateral speed (m/s) above which a SUMO-driven CAV counts as heading for the lane on that side."""


class SumoLaneChangeController(Controller):
    """Reports what SUMO's lane-change model does; the target lane is the side a CAV moves towards."""

    def reset(self, snapshot: Snapshot) -> None:
        pass

    def act(self, snapshot: Snapshot) -> Commands:
        n = snapshot.n_cavs
        lateral = snapshot.lateral_speed[:n]
        here = lane_from_offset(snapshot.offset[:n])
        target = np.where(
            lateral > MOVING_ACROSS_SPEED, LEFT_LANE, np.where(lateral < -MOVING_ACROSS_SPEED, RIGHT_LANE, here)
        )
        return Commands(speed=snapshot.speed[:n].copy(), steering=np.zeros(n), target_lane=target)


class Lc2013Controller(SumoLaneChangeController):
    """SUMO's default lane-change model (lane changes take ``sumo_driver.lane_change_duration``)."""

    name = "sumo-lc2013"
    sumo_lane_change_model = "LC2013"


class Sl2015Controller(SumoLaneChangeController):
    """SUMO's sublane lane-change model (needs the sublane model; see ``sumo_driver``)."""

    name = "sumo-sl2015"
    sumo_lane_change_model = "SL2015"


TUNED_KEYS = ("tau", "min_gap", "lc_speed_gain", "lc_assertive", "lc_cooperative", "lc_speed_gain_lookahead")
"""The ``sumo_driver`` keys the LC2013 search tunes (``comocavs tune-lc2013``)."""


def tuned_driver(base: SumoDriverParams, path: Path = LC2013_TUNED_PATH) -> SumoDriverParams:
    """``base`` with the tuned LC2013 parameters of ``path`` (its ``sumo_driver`` mapping, of :data:`TUNED_KEYS`)."""
    if not Path(path).is_file():
        raise ConfigError(f"no tuned LC2013 parameters at {path}; run `comocavs tune-lc2013` to find them")
    values = load_yaml(path).get("sumo_driver")
    if not isinstance(values, dict) or not set(values) <= set(TUNED_KEYS):
        raise ConfigError(f"{path} must hold a mapping sumo_driver of the keys {', '.join(TUNED_KEYS)}")
    from_dict(SumoDriverParams, values, prefix="sumo_driver.")  # the types
    return dataclasses.replace(base, **{k: float(v) for k, v in values.items()})


class Lc2013TunedController(Lc2013Controller):
    """LC2013 with the parameters ``comocavs tune-lc2013`` found (``training/configs/lc2013_tuned.yaml``): car
    following (``tau``, ``min_gap``) and lane changing (``lcSpeedGain``, ``lcAssertive``, ...), one set for every
    scenario."""

    name = "sumo-lc2013-tuned"

    def simulation_config(self, cfg: ScenarioConfig) -> ScenarioConfig:
        tuned = cfg.replace(sumo_driver=tuned_driver(cfg.sumo_driver))
        validate_scenario(tuned)
        return tuned
