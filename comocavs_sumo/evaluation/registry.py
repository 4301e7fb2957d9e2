"""Controllers by name, each a ``"module:Class"`` entry point (as ``gymnasium.register`` does).

A name costs nothing until it is used: the command line checks names without importing torch
or SB3, and :func:`controller_class` imports a controller's module only when it is asked for.
Three kinds of name run:

- the project's own controllers (:data:`CONTROLLERS`);
- a controller another installed package registers as an entry point of the group
  :data:`ENTRY_POINT_GROUP` (``[project.entry-points."comocavs_sumo.controllers"]`` in its
  ``pyproject.toml``, ``my-controller = "my_package.module:MyController"``);
- ``module:Class`` itself, importable from the Python path or the current folder.

Each is a subclass of :class:`~comocavs_sumo.control.base.Controller`; ``evaluate``, ``compare``,
``suite``, ``simulate`` and ``render`` run it, and its results carry the name it was given by.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import sys
from importlib.metadata import entry_points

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
"""The project's controllers: name -> entry point."""

ENTRY_POINT_GROUP = "comocavs_sumo.controllers"
"""The entry point group through which installed packages offer controllers by name."""

_SPEC = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*")
"""``module:Class``: a dotted module path and a class name."""


def installed_controllers() -> dict[str, str]:
    """Controllers of installed packages (entry points of :data:`ENTRY_POINT_GROUP`): name -> entry point. A name
    the project's own controllers use stays theirs."""
    return {name: value for name, value, _ in _installed()}


def _installed() -> list[tuple[str, str, str]]:
    """(name, entry point, the package that offers it) of every installed controller, by name."""
    found = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in CONTROLLERS:
            package = f"{ep.dist.name} {ep.dist.version}" if ep.dist is not None else "?"
            found.append((ep.name, ep.value, package))
    return sorted(found)


def controller_listing() -> list[tuple[str, str, str]]:
    """(name, entry point, where it comes from) of every controller that runs by name: the project's, then the
    installed ones (``comocavs controllers``)."""
    return [(name, CONTROLLERS[name], "comocavs-sumo") for name in sorted(CONTROLLERS)] + _installed()


def controller_names() -> list[str]:
    """Every controller name that runs without a ``module:Class``: the project's, then the installed ones."""
    return sorted(CONTROLLERS) + sorted(installed_controllers())


def controller_entry_point(name: str) -> str:
    """The ``module:Class`` that ``name`` stands for; a name that is none of the three kinds is a ComocavsError
    listing what is allowed (nothing is imported)."""
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    installed = installed_controllers()
    if name in installed:
        return installed[name]
    if _SPEC.fullmatch(name):
        return name
    raise ComocavsError(
        f"unknown controller {name!r}; allowed: {', '.join(controller_names())}, or module:Class (your own "
        "Controller subclass)"
    )


def controller_class(name: str) -> type[Controller]:
    """The class that ``name`` stands for, its module imported; a bad name, a module that does not import or an
    attribute that is not a concrete Controller subclass is a ComocavsError saying which."""
    entry_point = controller_entry_point(name)
    module_name, _, attr = entry_point.partition(":")
    if not _SPEC.fullmatch(entry_point):
        raise ComocavsError(f"controller {name!r} is registered as {entry_point!r}; allowed: module:Class")
    if entry_point == name and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())  # `module:Class` from the current folder, as `python -m` finds modules
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name is not None and (module_name == e.name or module_name.startswith(e.name + ".")):
            raise ComocavsError(
                f"controller {name!r}: no module named {e.name!r} (on the Python path or in the current folder)"
            ) from None
        raise ComocavsError(f"controller {name!r}: importing {module_name} failed: {_one_line(e)}") from None
    except Exception as e:  # the controller's own module: its error in one line
        raise ComocavsError(f"controller {name!r}: importing {module_name} failed: {_one_line(e)}") from None
    cls = getattr(module, attr, None)
    if cls is None:
        raise ComocavsError(f"controller {name!r}: module {module_name} has no {attr!r}")
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ComocavsError(
            f"controller {name!r}: {entry_point} is not a subclass of comocavs_sumo.control.base.Controller"
        )
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        raise ComocavsError(f"controller {name!r}: {entry_point} does not define {missing}")
    if name in CONTROLLERS and cls.name != name:
        raise ComocavsError(f"controller entry point {entry_point} is named {cls.name!r}, registered as {name!r}")
    return cls


def _one_line(error: Exception) -> str:
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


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
