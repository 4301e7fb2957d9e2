"""Controllers that drive the CAVs of a co-simulation, by name."""

from __future__ import annotations

from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.controllers.base import Commands, Controller
from comocavs_sumo.controllers.rule import RuleController, RuleDriverParams
from comocavs_sumo.errors import ComocavsError
from comocavs_sumo.track import RingTrack

CONTROLLERS: dict[str, type[Controller]] = {
    RuleController.name: RuleController,
}


def make_controller(name: str, track: RingTrack, cfg: ScenarioConfig) -> Controller:
    """The controller called ``name``; an unknown name is a ComocavsError listing the known ones."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ComocavsError(f"unknown controller {name!r}; allowed: {', '.join(sorted(CONTROLLERS))}") from None
    return cls(track, cfg)


__all__ = ["CONTROLLERS", "Commands", "Controller", "RuleController", "RuleDriverParams", "make_controller"]
