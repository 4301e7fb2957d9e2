"""Controllers by name, each registered as a ``"module:Class"`` entry point (as ``gymnasium.register`` does).

A name costs nothing until it is used: the command line lists the names without importing
torch or SB3, and :func:`controller_class` imports a controller's module only when it is asked for.
A new controller is one subclass of :class:`~comocavs_sumo.control.base.Controller` plus one
line here; ``evaluate``, ``compare``, ``render`` and ``tables`` then offer it.
"""

from __future__ import annotations

import importlib

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.control.base import Controller, ControllerOptions
from comocavs_sumo.geometry.track import RingTrack

CONTROLLERS: dict[str, str] = {
    "rule": "comocavs_sumo.control.rule:RuleController",
    "rule-shield": "comocavs_sumo.control.rule:ShieldedRuleController",
    "rule-teacher": "comocavs_sumo.control.rule:TeacherRuleController",
    "rule-lc2013": "comocavs_sumo.control.sumo_lane_change:RuleLc2013Controller",
    "sumo-lc2013": "comocavs_sumo.control.sumo_lane_change:Lc2013Controller",
    "sumo-lc2013-tuned": "comocavs_sumo.control.sumo_lane_change:Lc2013TunedController",
    "sumo-sl2015": "comocavs_sumo.control.sumo_lane_change:Sl2015Controller",
    "expert": "comocavs_sumo.learning.controllers:ExpertController",
    "cdgmp": "comocavs_sumo.learning.controllers:CdgmpController",
    "monolithic": "comocavs_sumo.learning.controllers:MonolithicController",
}
"""Controller name -> entry point."""


def controller_class(name: str) -> type[Controller]:
    """The class registered as ``name``; an unknown name is a ComocavsError listing the known ones."""
    try:
        entry_point = CONTROLLERS[name]
    except KeyError:
        raise ComocavsError(f"unknown controller {name!r}; allowed: {', '.join(sorted(CONTROLLERS))}") from None
    module, _, attr = entry_point.partition(":")
    cls = getattr(importlib.import_module(module), attr)
    if cls.name != name:
        raise ComocavsError(f"controller entry point {entry_point} is named {cls.name!r}, registered as {name!r}")
    return cls


def make_controller(
    name: str, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None
) -> Controller:
    """Build controller ``name``; options it does not use are an error naming them."""
    cls = controller_class(name)
    options = options or ControllerOptions()
    unused = [f"--{opt.replace('_', '-')}" for opt in options.given() if opt not in cls.accepts]
    if unused:
        accepted = ", ".join("--" + a.replace("_", "-") for a in sorted(cls.accepts)) or "no options"
        raise ComocavsError(f"controller {name!r} takes no {', '.join(unused)}; it accepts: {accepted}")
    return cls(track, cfg, options)
