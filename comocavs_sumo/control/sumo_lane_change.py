"""SUMO's own lane-change models as baselines: SUMO drives the CAVs, the controller only reports.

The CAVs are SUMO vehicles of the same size and speed limit as the bicycle-model CAVs
(``ScenarioConfig.sumo_driver`` sets the car-following and lateral speeds), on the same traffic:
the same seed places every vehicle at the same start, and collisions are counted by the same code.
"""

from __future__ import annotations

import numpy as np

from comocavs_sumo.base.lanes import LEFT_LANE, RIGHT_LANE, lane_from_offset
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
