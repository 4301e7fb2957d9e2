"""Controllers that drive the CAVs of a co-simulation, by name."""

from __future__ import annotations

from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.controllers.base import Commands, Controller, ControllerOptions
from comocavs_sumo.controllers.cdgmp import CdgmpController
from comocavs_sumo.controllers.expert import ExpertController
from comocavs_sumo.controllers.monolithic import MonolithicController
from comocavs_sumo.controllers.rule import RuleController, RuleDriverParams
from comocavs_sumo.controllers.sumo_lane_change import Lc2013Controller, Sl2015Controller, SumoLaneChangeController
from comocavs_sumo.errors import ComocavsError
from comocavs_sumo.track import RingTrack

CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls
    for cls in (RuleController, Lc2013Controller, Sl2015Controller, ExpertController, CdgmpController, MonolithicController)
}


def controller_class(name: str) -> type[Controller]:
    """The class registered as ``name``; an unknown name is a ComocavsError listing the known ones."""
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise ComocavsError(f"unknown controller {name!r}; allowed: {', '.join(sorted(CONTROLLERS))}") from None


def make_controller(name: str, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None) -> Controller:
    """Build controller ``name``; options it does not use are an error naming them."""
    cls = controller_class(name)
    options = options or ControllerOptions()
    unused = [f"--{opt}" for opt in options.given() if opt not in cls.accepts]
    if unused:
        raise ComocavsError(f"controller {name!r} takes no {', '.join(unused)}; it accepts: {', '.join('--' + a for a in sorted(cls.accepts)) or 'no options'}")
    return cls(track, cfg, options)


__all__ = [
    "CONTROLLERS",
    "CdgmpController",
    "Commands",
    "Controller",
    "ControllerOptions",
    "ExpertController",
    "Lc2013Controller",
    "MonolithicController",
    "RuleController",
    "RuleDriverParams",
    "Sl2015Controller",
    "SumoLaneChangeController",
    "controller_class",
    "make_controller",
]
