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
from comocavs_sumo.base.errors import ComocavsError, ConfigError
from comocavs_sumo.base.lanes import LEFT_LANE, RIGHT_LANE, lane_from_offset
from comocavs_sumo.base.paths import LC2013_TUNED_PATH
from comocavs_sumo.control.base import Commands, Controller, ControllerOptions
from comocavs_sumo.control.gaps import LaneGaps
from comocavs_sumo.control.rule import RuleController, RuleDriverParams
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.lane_choice import Lc2013LaneChoice
from comocavs_sumo.sim.snapshot import Snapshot
from comocavs_sumo.sim.sumo_net import NetFiles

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


class RuleLc2013Controller(RuleController):
    """The ``rule-lc2013`` baseline: SUMO's LC2013 chooses the lanes (with ``sumo_driver``'s parameters, as for
    ``sumo-lc2013``), the ``rule`` driver's tracker and car following move the CAVs through the bicycle model. Beside
    ``sumo-lc2013`` (LC2013's choices, SUMO's motion) and ``rule`` (the rule's choices, this motion), it tells the
    quality of the lane decisions apart from the quality of the motion.

    LC2013's choice comes from a second SUMO in which every vehicle has a SUMO-driven twin
    (:class:`~comocavs_sumo.sim.lane_choice.Lc2013LaneChoice`). A CAV takes it up as the ``rule`` driver takes its own
    decisions: a new target lane is held for ``hold_steps`` before another one is taken."""

    name = "rule-lc2013"
    accepts: frozenset[str] = frozenset()

    def __init__(
        self,
        track: RingTrack,
        cfg: ScenarioConfig,
        options: ControllerOptions | None = None,
        params: RuleDriverParams | None = None,
    ) -> None:
        super().__init__(track, cfg, options, params)
        self._net: NetFiles | None = None
        self._lane_choice: Lc2013LaneChoice | None = None

    def use_net(self, files: NetFiles) -> None:
        self._net = files

    def reset(self, snapshot: Snapshot) -> None:
        if self._net is None:
            raise ComocavsError(f"{self.name} runs a SUMO of its own: tell it the net first (Controller.use_net)")
        super().reset(snapshot)
        if self._lane_choice is None:
            self._lane_choice = Lc2013LaneChoice(self._net, self.cfg, self.track)
        self._lane_choice.start(snapshot, self.target_lane)

    def choose_lanes(self, snap: Snapshot, gaps: LaneGaps) -> None:
        assert self._lane_choice is not None, "reset() starts the lane choice"
        chosen = self._lane_choice.choose(snap, self.target_lane)
        change = (chosen != self.target_lane) & (self.hold <= 0)
        self.target_lane = np.where(change, chosen, self.target_lane)
        self.hold = np.where(change, self.p.hold_steps, self.hold - 1)

    def close(self) -> None:
        if self._lane_choice is not None:
            self._lane_choice.close()
            self._lane_choice = None
