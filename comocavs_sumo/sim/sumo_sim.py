"""The one place that talks to SUMO, and the one boundary between lab and SUMO units.

Everything passed in and returned is in lab metres, seconds, radians (math convention) and
box-centre positions; SUMO's scaled metres, compass degrees and front-bumper positions never
leave this module.

Two backends speak the same API (:class:`SumoBackend`): libsumo, SUMO inside this process (the
default and fastest), and TraCI, a SUMO or sumo-gui process driven over a loopback socket (the
only way to watch a run, and any number of them per process). libsumo holds ONE simulation per
process, so a process-wide guard refuses a second live libsumo :class:`SumoSimulation`. Both
give the same numbers: TraCI carries SUMO's doubles unchanged.
"""

from __future__ import annotations

import math
import os
import subprocess
import tempfile
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import libsumo
import numpy as np
import sumolib
import traci
from numba import njit

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.display import gui_display
from comocavs_sumo.base.errors import ConfigError, SimulationError
from comocavs_sumo.base.lanes import NO_LANE, paper_to_sumo_lane, sumo_to_paper_lane
from comocavs_sumo.base.units import from_sumo_length, heading_to_sumo_angle, sumo_angle_to_heading, to_sumo_length
from comocavs_sumo.sim.registration import LaneRegistration
from comocavs_sumo.sim.sumo_net import (
    CAV_TYPE,
    EDGE_IDS,
    SLOW_TYPE,
    SUMO_APIS,
    SUMO_DRIVEN_CAV_TYPES,
    TARGET_LANE_PARAM,
    NetFiles,
    sumo_binary,
)

GUI_WINDOW = (1000, 900)
"""sumo-gui's window (pixels): room for the whole ring at the view settings' zoom."""
TARGET_LANE_COLOURS = {0: (0, 114, 178, 255), 1: (230, 159, 0, 255)}
"""RGBA of a CAV in sumo-gui by its target lane (lane 0 blue, lane 1 orange; slow vehicles keep their vType's
grey)."""
TRACI_CONNECT_TIMEOUT_S = 60.0
"""How long a SUMO process may take to open its TraCI port (sumo-gui loads fonts and the view first)."""
FCD_PRECISION = 6
"""Decimals of SUMO's floating-car data (SUMO metres): 1 um in the lab, so the file agrees with the trace."""


@dataclass(frozen=True)
class SumoBackend:
    """How SUMO runs: ``api`` "libsumo" (in this process, fastest) or "traci" (a SUMO process over a loopback
    socket). ``gui`` runs sumo-gui (TraCI only), waiting ``delay_ms`` between steps so that a person can watch."""

    api: str = "libsumo"
    gui: bool = False
    delay_ms: float = 0.0

    def __post_init__(self) -> None:
        if self.api not in SUMO_APIS:
            raise ConfigError(f"unknown SUMO backend {self.api!r}; allowed: {', '.join(SUMO_APIS)}")
        if self.gui and self.api != "traci":
            raise ConfigError("sumo-gui is driven over TraCI; a GUI run needs the 'traci' backend, not 'libsumo'")
        if not (self.delay_ms >= 0 and math.isfinite(self.delay_ms)):
            raise ConfigError(f"delay = {self.delay_ms} ms is out of range; allowed: a number >= 0")

    @classmethod
    def sumo_gui(cls, delay_ms: float = 0.0) -> SumoBackend:
        return cls("traci", gui=True, delay_ms=delay_ms)


LIBSUMO = SumoBackend()

_ACTIVE: SumoSimulation | None = None
"""The live simulation of this process, if any."""


def libsumo_in_use() -> bool:
    """Whether a libsumo simulation is live in this process (a second one would be refused)."""
    return _ACTIVE is not None


PARTIAL_LANES_MAX_DT = 0.2
"""s: the longest time step at which moved CAVs are registered in every lane their box reaches (``sumo.partial_lanes``).
With SUMO's shadow-lane bookkeeping on, SUMO crashed (a segfault in its step) with moved CAVs at time steps of 0.3 s
and longer (cdgmp, the default scenario, seeds 0-5, 600 steps), with or without the forced re-insertions; at 0.25 s
and below it did not, nor at 0.1 s in every run of the suite. Longer steps run without it, as before."""
MOVE_KEEP_ROUTE = 2
"""moveToXY keepRoute: exact x/y (incl. lateral offset and off-road), any edge of the net."""
_C = libsumo.constants
_TRACI_ERRORS = (
    traci.connection.TraCIException,
    libsumo.TraCIException,
    traci.connection.FatalTraCIError,
    OSError,
)
"""What a SUMO call may raise: a refused command, over TraCI or in libsumo (libsumo puts its class in
``traci.exceptions`` when it is imported, while TraCI's connection raises the class it was imported with), or a
lost SUMO process."""
_VARS = (_C.VAR_POSITION, _C.VAR_ANGLE, _C.VAR_SPEED, _C.VAR_LANE_INDEX, _C.VAR_ROAD_ID, _C.VAR_SPEED_LAT)


_RAW_FIELDS = 6
"""Per vehicle in :meth:`SumoSimulation.read_raw`: front x, front y, angle, speed, SUMO lane index (-1: junction or off
road), lateral speed."""


@njit(cache=True)
def readback_into(
    raw: np.ndarray,
    half_length: np.ndarray,
    xy: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    lane: np.ndarray,
    lateral: np.ndarray,
) -> None:
    """Compiled conversion of SUMO's raw states (see ``_RAW_FIELDS``) to lab units and box centres (also called by
    the snapshot kernel)."""
    for i in range(raw.shape[0]):
        h = sumo_angle_to_heading(raw[i, 2])
        heading[i] = h
        xy[i, 0] = from_sumo_length(raw[i, 0]) - half_length[i] * math.cos(h)
        xy[i, 1] = from_sumo_length(raw[i, 1]) - half_length[i] * math.sin(h)
        speed[i] = from_sumo_length(raw[i, 3])
        lane[i] = NO_LANE if raw[i, 4] < 0 else sumo_to_paper_lane(int(raw[i, 4]))
        lateral[i] = from_sumo_length(raw[i, 5])


@dataclass(slots=True)
class VehicleReadback:
    """States SUMO reports for a list of vehicles (lab units, box centres)."""

    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    sumo_paper_lane: np.ndarray
    """Paper lane of the SUMO lane the vehicle is on, NO_LANE when off the road or on a junction."""
    lateral_speed: np.ndarray
    """Speed across the lane, + towards the left (0 for vehicles that SUMO does not move sideways)."""


def convert_readback(raw: np.ndarray, half_length: np.ndarray) -> VehicleReadback:
    """:func:`readback_into` into new arrays."""
    n = len(raw)
    out = VehicleReadback(np.empty((n, 2)), np.empty(n), np.empty(n), np.empty(n, dtype=np.int64), np.empty(n))
    readback_into(raw, half_length, out.xy, out.heading, out.speed, out.sumo_paper_lane, out.lateral_speed)
    return out


class SumoSimulation:
    """A SUMO simulation of the ring net with the scenario's step length and collision options, on ``backend``.

    ``cav_type`` is the vType the CAVs are inserted with: ``CAV_TYPE`` for CAVs placed by
    :meth:`move` every step, or one of ``SUMO_DRIVEN_CAV_TYPES`` for CAVs that SUMO drives itself.
    """

    def __init__(
        self,
        files: NetFiles,
        cfg: ScenarioConfig,
        cav_type: str = CAV_TYPE,
        backend: SumoBackend = LIBSUMO,
        instant_lane_changes: bool = False,
        rerouters: bool = True,
    ) -> None:
        files.check()
        allowed = (CAV_TYPE, *SUMO_DRIVEN_CAV_TYPES.values())
        if cav_type not in allowed:
            raise SimulationError(f"unknown CAV vType {cav_type!r}; allowed: {', '.join(allowed)}")
        if backend.gui and not files.view.is_file():
            raise SimulationError(f"sumo-gui view settings missing: {files.view}; run `comocavs build-net` first")
        self.files = files
        self.cfg = cfg
        self.cav_type = cav_type
        self.backend = backend
        self.instant_lane_changes = instant_lane_changes
        """SUMO's drivers change lanes in one step (SUMO's default), not over ``sumo_driver.lane_change_duration``
        (the LC2013 twins of :mod:`~comocavs_sumo.sim.lane_choice`, which are placed anew every step)."""
        self.rerouters = rerouters
        """Whether the net's rerouters keep every vehicle looping: on every edge a vehicle enters, its route becomes
        that edge and the next. Without them (the twins), :meth:`place_on_lanes` gives each vehicle that route."""
        self._placed_edge: dict[str, str] = {}
        """The edge each vehicle was last put on by :meth:`place_on_lanes` (its route starts there)."""
        self._route_off: set[str] = set()
        """Placed vehicles whose route was changed to reach a place (given the looping route at the next edge)."""
        self._api: Any = libsumo if backend.api == "libsumo" else None
        """libsumo itself, or the TraCI connection of the SUMO process (both have .vehicle, .simulation, ...)."""
        self._process: subprocess.Popen | None = None
        self._resources = ExitStack()
        """What a TraCI run holds until close: the SUMO process's error log and, for sumo-gui, its display."""
        self._shown_lanes: dict[str, int] = {}
        self._running = False
        self._lengths: dict[str, float] = {}
        self._subscribed: list[str] = []
        self._resubscribe: list[str] = []
        """Re-inserted vehicles whose subscription is renewed after the next step."""
        self._half_cache: dict[tuple[str, ...], np.ndarray] = {}
        self._straddling: set[str] = set()
        """Moved vehicles whose box reached into both lanes at the last move (their registration is refreshed)."""
        self._registered: set[str] = set()
        """Straddling CAVs that SUMO has in both lanes since the last move (re-inserted with the width for it)."""
        self._widened: list[str] = []
        """Moved vehicles given another width for this step's re-insertion (given back their own after the step)."""
        self._match_radius = float(to_sumo_length(cfg.sumo.move_match_radius))

    # -- lifecycle -------------------------------------------------------------------------
    def _args(self, seed: int, fcd: Path | None) -> list[str]:
        inputs = ["-c", str(self.files.sumocfg)]
        if not self.rerouters:
            inputs = ["-n", str(self.files.net), "-r", str(self.files.routes)]  # the config without the additional
        args = [
            *inputs,
            "--step-length",
            repr(self.cfg.dt),
            "--seed",
            str(seed),
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--duration-log.disable",
            "true",
            "--time-to-teleport",
            "-1",
            "--collision.action",
            "warn" if self.cfg.sumo.sumo_collision_check else "none",
            "--collision.mingap-factor",
            "0",
            "--collision.check-junctions",
            "true",
            "--default.speeddev",
            "0",
        ]
        resolution = self.lateral_resolution
        if resolution is not None:
            args += ["--lateral-resolution", f"{to_sumo_length(resolution):.4f}"]
        lc2013_changes = self.cav_type == SUMO_DRIVEN_CAV_TYPES["LC2013"] and not self.instant_lane_changes
        if lc2013_changes or (self.registers_partial_lanes and resolution is None):
            # LC2013's lane changes take this long; for moved CAVs it turns on the bookkeeping of shadow lanes that
            # a sublane resolution would turn on too, without switching SUMO's drivers to SL2015.
            args += ["--lanechange.duration", repr(self.cfg.sumo_driver.lane_change_duration)]
        if fcd is not None:
            args += ["--fcd-output", str(fcd), "--precision", str(FCD_PRECISION)]
        if self.backend.gui:
            args += ["--gui-settings-file", str(self.files.view), "--start", "true", "--quit-on-end", "true"]
            args += ["--delay", repr(float(self.backend.delay_ms)), "--window-size", ",".join(map(str, GUI_WINDOW))]
        return args

    @property
    def registers_partial_lanes(self) -> bool:
        """Whether moved CAVs are registered in every lane their box reaches into (``sumo.partial_lanes``, at time
        steps up to ``PARTIAL_LANES_MAX_DT``; see :meth:`move`)."""
        return self.cav_type == CAV_TYPE and self.cfg.sumo.partial_lanes and self.cfg.dt <= PARTIAL_LANES_MAX_DT

    @property
    def lateral_resolution(self) -> float | None:
        """Sublane resolution in use (lab m), or None when the sublane model is off. SL2015 always needs one; LC2013
        never runs with one (SUMO: "not compatible with sublane simulation"), so the LC2013 baseline runs without
        (evaluations record the resolution used)."""
        resolution = self.cfg.sumo.lateral_resolution
        if self.cav_type == SUMO_DRIVEN_CAV_TYPES["LC2013"]:
            return None
        if resolution is None and self.cav_type == SUMO_DRIVEN_CAV_TYPES["SL2015"]:
            resolution = self.cfg.sumo_driver.sl2015_lateral_resolution
        return resolution

    def start(self, seed: int, fcd: Path | None = None) -> None:
        """Start (or reload, which is much cheaper) the simulation with an empty ring at time 0; with ``fcd``, SUMO
        writes its floating-car data of this run there (complete once the next start or :meth:`close` ends it)."""
        global _ACTIVE
        args = self._args(seed, None if fcd is None else Path(fcd))
        if self.backend.api == "libsumo":
            if _ACTIVE is not None and _ACTIVE is not self:
                raise SimulationError(
                    "a libsumo simulation is already running in this process; libsumo supports one per process: "
                    "close it first, run each simulation in its own process (e.g. SB3 SubprocVecEnv), or use the "
                    "TraCI backend"
                )
            try:
                if self._running:
                    libsumo.simulation.load(args)
                else:
                    libsumo.simulation.start(["sumo", *args])
            except libsumo.TraCIException as exc:
                raise SimulationError(f"SUMO could not start with {self.files.sumocfg}: {exc}") from None
            _ACTIVE = self
        elif self._running:
            try:
                self._api.load(args)
            except _TRACI_ERRORS as exc:
                self._lost(exc)
        else:
            self._api = self._launch(args)
        self._running = True
        self._shown_lanes = {}
        if self.backend.gui:
            self._frame_ring()
        self._lengths = {}
        self._half_cache = {}
        self._subscribed = []
        self._resubscribe = []
        self._straddling = set()
        self._registered = set()
        self._widened = []
        self._placed_edge = {}
        self._route_off = set()
        self._apply_vtypes()

    def _apply_vtypes(self) -> None:
        """Set the run's vehicle parameters on the net's vTypes (the files hold the defaults)."""
        c, s = self.cfg.cav, self.cfg.slow
        vt = self._api.vehicletype
        L = to_sumo_length
        vt.setLength(CAV_TYPE, L(c.length))
        vt.setWidth(CAV_TYPE, L(c.width))
        vt.setMaxSpeed(CAV_TYPE, L(2.0 * c.v_max))
        vt.setLength(SLOW_TYPE, L(s.length))
        vt.setWidth(SLOW_TYPE, L(s.width))
        vt.setMaxSpeed(SLOW_TYPE, L(s.speed_max))  # SUMO refuses a departure faster than its vType's maxSpeed
        vt.setMinGap(SLOW_TYPE, L(s.min_gap))
        vt.setAccel(SLOW_TYPE, L(s.accel))
        vt.setDecel(SLOW_TYPE, L(s.decel))
        vt.setEmergencyDecel(SLOW_TYPE, L(s.emergency_decel))
        vt.setTau(SLOW_TYPE, s.tau)
        if self.cav_type != CAV_TYPE:
            d = self.cfg.sumo_driver
            vt.setLength(self.cav_type, L(c.length))
            vt.setWidth(self.cav_type, L(c.width))
            vt.setMaxSpeed(self.cav_type, L(c.v_max))
            vt.setMinGap(self.cav_type, L(d.min_gap))
            vt.setAccel(self.cav_type, L(d.accel))
            vt.setDecel(self.cav_type, L(d.decel))
            vt.setEmergencyDecel(self.cav_type, L(d.emergency_decel))
            vt.setTau(self.cav_type, d.tau)
            vt.setMaxSpeedLat(self.cav_type, L(d.max_speed_lat))

    def _launch(self, args: list[str]) -> Any:
        """Start a SUMO (or sumo-gui) process on a free loopback port and connect to it over TraCI.

        SUMO has no option for the address it listens on: until this client connects it listens on every
        interface, then it serves this one connection and listens no more.
        """
        env = dict(os.environ)
        if self.backend.gui:
            env["DISPLAY"] = self._resources.enter_context(gui_display())
        log = self._resources.enter_context(tempfile.TemporaryFile())
        port = sumolib.miscutils.getFreeSocketPort()
        binary = sumo_binary("sumo-gui" if self.backend.gui else "sumo")
        process = subprocess.Popen(
            [binary, *args, "--remote-port", str(port)], stdout=subprocess.DEVNULL, stderr=log, env=env
        )
        self._process = process
        deadline = time.monotonic() + TRACI_CONNECT_TIMEOUT_S
        while True:
            try:
                return traci.connection.Connection("localhost", port, process, None, False)
            except OSError:
                if process.poll() is not None:
                    log.seek(0)
                    lines = [ln for ln in log.read().decode(errors="replace").splitlines() if ln.strip()]
                    self.close()
                    reason = lines[-1] if lines else f"exit code {process.returncode}"
                    raise SimulationError(
                        f"{Path(binary).name} could not start with {self.files.sumocfg}: {reason}"
                    ) from None
                if time.monotonic() > deadline:
                    self.close()
                    raise SimulationError(
                        f"{Path(binary).name} did not open its TraCI port within {TRACI_CONNECT_TIMEOUT_S:.0f} s"
                    ) from None
                time.sleep(0.02)

    def _lost(self, exc: BaseException) -> None:
        """A TraCI call failed: SUMO's process is gone (a closed sumo-gui window) or refused the command."""
        window = "the sumo-gui window was closed, or " if self.backend.gui else ""
        self.close()
        raise SimulationError(f"lost the SUMO process ({window}SUMO stopped): {exc}") from None

    def close(self) -> None:
        global _ACTIVE
        if self._running and self.backend.api == "libsumo":
            libsumo.simulation.close()
        elif self._api is not None and self.backend.api == "traci":
            try:
                self._api.close()
            except _TRACI_ERRORS:
                pass  # the process is gone already
            self._api = None
        if self._process is not None:
            if self._process.poll() is None:
                try:
                    self._process.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self._process.kill()
                    self._process.wait()
            self._process = None
        self._resources.close()
        self._running = False
        if _ACTIVE is self:
            _ACTIVE = None

    @property
    def running(self) -> bool:
        return self._running

    @property
    def time(self) -> float:
        return self._api.simulation.getTime()

    # -- vehicles ----------------------------------------------------------------------------
    def _road_position(self, xy: np.ndarray) -> tuple[str, float, int]:
        x, y = to_sumo_length(xy)
        edge, pos, lane_index = self._api.simulation.convertRoad(float(x), float(y), False, "passenger")
        return edge, pos, lane_index

    def _route_from(self, edge: str) -> str:
        """A route that starts on ``edge`` (the rerouters keep every vehicle looping afterwards)."""
        route_id = f"ring_from_{edge}"
        if route_id not in self._api.route.getIDList():
            i = EDGE_IDS.index(edge)
            self._api.route.add(route_id, [EDGE_IDS[i], EDGE_IDS[1 - i]])
        return route_id

    def front_on_junction(self, centre_xy: np.ndarray, heading: float, length: float) -> bool:
        """Whether a vehicle's front bumper would be on a junction's internal lane (SUMO cannot insert there)."""
        front = centre_xy + 0.5 * length * np.array([np.cos(heading), np.sin(heading)])
        return self._road_position(front)[0] not in EDGE_IDS

    def _add_driven(
        self, vid: str, type_id: str, length: float, lane: int, centre_xy: np.ndarray, heading: float, speed: float
    ) -> None:
        """Insert a vehicle that SUMO drives, in paper lane ``lane`` with its box centre at ``centre_xy``."""
        front = centre_xy + 0.5 * length * np.array([np.cos(heading), np.sin(heading)])
        edge, pos, _ = self._road_position(front)
        if edge not in EDGE_IDS:
            raise SimulationError(f"vehicle {vid} would start with its front on junction {edge}; choose another place")
        self._api.vehicle.add(
            vid,
            self._route_from(edge),
            typeID=type_id,
            depart="now",
            departLane=str(int(paper_to_sumo_lane(lane))),
            departPos=f"{pos:.4f}",
            departSpeed=f"{to_sumo_length(speed):.4f}",
        )
        self._lengths[vid] = length
        self._half_cache = {}
        # SUMO would delay the insertion while its car-following finds the gap to a neighbour unsafe;
        # placing the vehicle inserts it at exactly this pose on the next step, and SUMO drives it from then on.
        self.move([vid], centre_xy.reshape(1, 2), np.array([heading]), np.array([speed]))

    def add_slow(
        self, vid: str, lane: int, centre_xy: np.ndarray, heading: float, speed: float, max_speed: float
    ) -> None:
        """Insert a slow background vehicle that keeps its lane (lane-change mode 0) and ``max_speed``."""
        self._add_driven(vid, SLOW_TYPE, self.cfg.slow.length, lane, centre_xy, heading, speed)
        self._api.vehicle.setMaxSpeed(vid, to_sumo_length(max_speed))
        self._api.vehicle.setLaneChangeMode(vid, 0)

    def add_cav(self, vid: str) -> None:
        """Insert a CAV that :meth:`move` places exactly (speed and lane-change logic of SUMO off)."""
        if self.cav_type != CAV_TYPE:
            raise SimulationError(
                f"add_cav is for moved CAVs; this simulation's CAVs are driven by SUMO ({self.cav_type}): use "
                "add_sumo_cav"
            )
        self.add_moved(vid, CAV_TYPE)

    def add_moved(self, vid: str, type_id: str) -> None:
        """Insert a vehicle of ``type_id`` (``CAV_TYPE`` or ``SLOW_TYPE``) that :meth:`move` places exactly every
        step, SUMO's own speed and lane-change logic off: the bicycle-model CAVs, and every vehicle of a replay."""
        lengths = {CAV_TYPE: self.cfg.cav.length, SLOW_TYPE: self.cfg.slow.length}
        if type_id not in lengths:
            raise SimulationError(f"unknown vType {type_id!r} for a moved vehicle; allowed: {', '.join(lengths)}")
        self._api.vehicle.add(vid, self._route_from(EDGE_IDS[0]), typeID=type_id, depart="now")
        self._api.vehicle.setSpeedMode(vid, 0)
        self._api.vehicle.setLaneChangeMode(vid, 0)
        self._lengths[vid] = lengths[type_id]
        self._half_cache = {}

    def add_placed(self, vid: str, type_id: str) -> None:
        """Insert a vehicle of ``type_id`` (``SLOW_TYPE`` or this simulation's SUMO-driven CAV vType) that SUMO drives
        from wherever :meth:`place_on_lanes` puts it (nowhere until then): SUMO's own models stay on, except lane
        changes of slow vehicles, which keep their lanes."""
        lengths = {SLOW_TYPE: self.cfg.slow.length, self.cav_type: self.cfg.cav.length}
        if type_id not in lengths or type_id == CAV_TYPE:
            allowed = ", ".join(t for t in lengths if t != CAV_TYPE)
            raise SimulationError(f"unknown vType {type_id!r} for a placed vehicle; allowed: {allowed}")
        self._api.vehicle.add(vid, self._route_from(EDGE_IDS[0]), typeID=type_id, depart="now")
        if type_id == SLOW_TYPE:
            self._api.vehicle.setLaneChangeMode(vid, 0)
        else:
            self._set_lane_change_parameters(vid)
        self._lengths[vid] = lengths[type_id]
        self._half_cache = {}

    def add_sumo_cav(self, vid: str, lane: int, centre_xy: np.ndarray, heading: float, speed: float) -> None:
        """Insert a CAV that SUMO drives with its own car-following and lane-change model (the baselines), with the
        lane-change model's parameters that ``sumo_driver`` sets."""
        if self.cav_type == CAV_TYPE:
            raise SimulationError("add_sumo_cav needs a simulation started with a SUMO-driven CAV vType")
        self._add_driven(vid, self.cav_type, self.cfg.cav.length, lane, centre_xy, heading, speed)
        self._set_lane_change_parameters(vid)

    def _set_lane_change_parameters(self, vid: str) -> None:
        """The lane-change model's parameters ``sumo_driver`` sets, on a SUMO-driven CAV."""
        for name, value in self.cfg.sumo_driver.lane_change_parameters().items():
            self._api.vehicle.setParameter(vid, f"laneChangeModel.{name}", repr(float(value)))

    def reinsert_sumo_cav(self, vid: str, lane: int, centre_xy: np.ndarray, heading: float, speed: float) -> None:
        """Re-spawn a SUMO-driven CAV: remove it and insert it anew at this pose. moveToXY on a vehicle in the middle
        of a continuous lane change leaves SUMO's lane-change state behind, and SUMO crashed (a segfault) two steps
        later (LC2013, 16 CAVs and 8 slow vehicles, seed 4; see SUMO issue #7496)."""
        self.remove(vid)
        self.add_sumo_cav(vid, lane, centre_xy, heading, speed)
        if vid in self._subscribed:
            self._resubscribe.append(vid)  # once inserted, at the next step: subscribing before segfaults libsumo

    def remove(self, vid: str) -> None:
        self._api.vehicle.remove(vid)
        self._lengths.pop(vid, None)
        self._straddling.discard(vid)
        self._registered.discard(vid)
        self._placed_edge.pop(vid, None)
        self._route_off.discard(vid)
        self._shown_lanes.pop(vid, None)  # a re-inserted vehicle starts with its vType's colour
        self._half_cache = {}

    def _half_lengths(self, ids: list[str]) -> np.ndarray:
        """Half vehicle lengths of ``ids`` (cached per id list: this runs every step)."""
        key = tuple(ids)
        half = self._half_cache.get(key)
        if half is None:
            half = self._half_cache[key] = np.array([self._lengths[v] for v in ids]) / 2.0
        return half

    def move(
        self,
        ids: list[str],
        xy: np.ndarray,
        heading: np.ndarray,
        speed: np.ndarray,
        registration: LaneRegistration | None = None,
    ) -> None:
        """Place vehicles (box centres, lab units) for the next step with moveToXY, telling SUMO their speed.

        With ``registration`` (of these poses) and ``sumo.partial_lanes``, SUMO also registers each vehicle in every
        lane its turned box reaches into. SUMO updates a moved vehicle's shadow lane only when a move re-inserts it
        on another lane (``Influencer::postProcessRemoteControl``; SUMO issue #7496); a move along its lane keeps
        the shadow lane it had, which then stays behind after the vehicle has left that lane. So for every vehicle
        whose box starts or stops reaching into both lanes, SUMO is made to re-insert it at this pose (unless
        SUMO's rule cannot express the answer there, see ``LaneRegistration.registrable``): ``moveTo`` puts it on
        the other lane of its edge at once, and the step's moveToXY then re-inserts it on its own lane, where SUMO
        computes the shadow lane afresh, with the width given for that (see
        :class:`~comocavs_sumo.sim.registration.LaneRegistration`; every straddling step gets that width, for the
        re-insertions SUMO makes itself). Not while SUMO has it in both lanes already: for the step's planning the
        hop leaves it on the other lane only, unseen by the followers in its own lane.
        """
        half = self._half_lengths(ids)
        fx = to_sumo_length(xy[:, 0] + half * np.cos(heading)).tolist()
        fy = to_sumo_length(xy[:, 1] + half * np.sin(heading)).tolist()
        angle = heading_to_sumo_angle(heading).tolist()
        v = to_sumo_length(speed).tolist()
        move, prev = self._api.vehicle.moveToXY, self._api.vehicle.setPreviousSpeed
        radius = self._match_radius
        try:
            for i, vid in enumerate(ids):
                move(vid, "", -1, fx[i], fy[i], angle[i], MOVE_KEEP_ROUTE, radius)
                prev(vid, v[i])
            if registration is not None and self.registers_partial_lanes:
                self._refresh_registration(ids, registration)
        except _TRACI_ERRORS as exc:
            self._lost(exc)

    def place_on_lanes(self, ids: list[str], front_xy: np.ndarray, lanes: np.ndarray, speed: np.ndarray) -> None:
        """Put vehicles that SUMO drives with their front bumpers at ``front_xy`` (lab points on the centre lines of
        paper lanes ``lanes``), driving at ``speed``, for SUMO's own models to go on from there in the next step.

        ``vehicle.moveTo`` does that; moveToXY would take each vehicle out of SUMO's lane-change model for the step
        (SUMO evaluates no lane change of a remote-controlled vehicle). Each vehicle's route is kept as the rerouters
        keep a driven one's (the edge it is on and the next; LC2013 looks ahead along it), set when a vehicle is put
        on another edge, in a simulation without rerouters (``rerouters=False``: moveTo's re-insertions do not
        always trigger them). moveTo goes only to lanes of the route, searched from where the vehicle is, then from
        the route's start; a place on a junction needs the edge after it on the route too, and where that is
        missing (a vehicle put back behind a junction it had passed), the route becomes the ring from there."""
        x, y = to_sumo_length(front_xy[:, 0]).tolist(), to_sumo_length(front_xy[:, 1]).tolist()
        sumo_lane = paper_to_sumo_lane(np.asarray(lanes, dtype=int)).tolist()
        v = to_sumo_length(speed).tolist()
        api = self._api
        try:
            for i, vid in enumerate(ids):
                edge, pos, _ = api.simulation.convertRoad(x[i], y[i], False, "passenger")
                lane_id = f"{edge}_{sumo_lane[i]}"
                try:
                    api.vehicle.moveTo(vid, lane_id, pos)
                except _TRACI_ERRORS:
                    here = EDGE_IDS.index(api.vehicle.getRoute(vid)[api.vehicle.getRouteIndex(vid)])
                    api.vehicle.setRoute(vid, [EDGE_IDS[here], EDGE_IDS[1 - here], EDGE_IDS[here]])
                    self._route_off.add(vid)
                    api.vehicle.moveTo(vid, lane_id, pos)
                if edge in EDGE_IDS and (edge != self._placed_edge.get(vid) or vid in self._route_off):
                    api.vehicle.setRoute(vid, [edge, EDGE_IDS[1 - EDGE_IDS.index(edge)]])
                    self._placed_edge[vid] = edge
                    self._route_off.discard(vid)
                api.vehicle.setPreviousSpeed(vid, v[i])
        except _TRACI_ERRORS as exc:
            self._lost(exc)

    def hold_speeds(self, ids: list[str], speed: np.ndarray) -> None:
        """Have SUMO keep these vehicles at ``speed`` through the next step (unless they must brake)."""
        try:
            for vid, value in zip(ids, to_sumo_length(speed).tolist(), strict=True):
                self._api.vehicle.setSpeed(vid, value)
        except _TRACI_ERRORS as exc:
            self._lost(exc)

    def _refresh_registration(self, ids: list[str], reg: LaneRegistration) -> None:
        """Have SUMO re-insert (and so re-register) every vehicle of ``ids`` that straddles the lane line now or did
        at the last move (see :meth:`move`)."""
        v = self._api.vehicle
        both, registrable = reg.both_lanes.tolist(), reg.registrable.tolist()
        for i, vid in enumerate(ids):
            if not (both[i] or vid in self._straddling):
                continue
            if both[i]:
                self._straddling.add(vid)
            else:
                self._straddling.discard(vid)
            registered = vid in self._registered
            self._registered.discard(vid)
            if not registrable[i]:
                continue  # SUMO's rule cannot say "both" here: keep the shadow lane SUMO has (from the crossing)
            lane_id = v.getLaneID(vid)
            if lane_id == "" or lane_id[0] == ":":
                continue  # off the road or on a junction: SUMO re-inserts it when it is back on an edge
            v.setWidth(vid, float(to_sumo_length(reg.sumo_width[i])))
            self._widened.append(vid)
            if both[i]:
                self._registered.add(vid)
                if registered:
                    # SUMO has it in both lanes already, and any re-insertion of this move (its front crossing the
                    # line, the next edge) gets the width just set. A hop now would take it out of its own lane
                    # for the step's planMove, where that lane's followers would plan without it.
                    continue
            edge = lane_id.rsplit("_", 1)[0]
            hop = f"{edge}_{1 - int(paper_to_sumo_lane(int(reg.front_lane[i])))}"
            v.moveTo(vid, hop, v.getLanePosition(vid))

    def step(self) -> None:
        try:
            self._api.simulationStep()
            if self._widened:
                width = float(to_sumo_length(self.cfg.cav.width))
                for vid in self._widened:
                    self._api.vehicle.setWidth(vid, width)
                self._widened = []
        except _TRACI_ERRORS as exc:
            self._lost(exc)
        if self._resubscribe:
            for vid in self._resubscribe:
                self._api.vehicle.subscribe(vid, _VARS)
            self._resubscribe = []

    def subscription_results(self) -> dict[str, dict[int, Any]]:
        """SUMO's subscription results of every subscribed vehicle (the bench's bare loop reads them as the step path
        does)."""
        return self._api.vehicle.getAllSubscriptionResults()

    def subscribe(self, ids: list[str]) -> None:
        """Subscribe once to the state variables read back each step."""
        for vid in ids:
            self._api.vehicle.subscribe(vid, _VARS)
        self._subscribed = list(ids)

    def read_raw(self, ids: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """States of ``ids`` after the last step from the subscriptions, in SUMO's units (rows of
        ``_RAW_FIELDS``), and their half lengths.

        :func:`readback_into` (in a kernel) or :func:`convert_readback` converts them.
        """
        results = self._api.vehicle.getAllSubscriptionResults()
        P, A, S, LI, R, LS = _VARS
        values: list[float] = []
        for vid in ids:
            r = results.get(vid)
            if r is None:
                raise SimulationError(f"vehicle {vid} is not in the SUMO simulation (lost or never inserted)")
            road = r[R]
            values += (*r[P], r[A], r[S], -1 if road == "" or road[0] == ":" else r[LI], r[LS])
        return np.array(values).reshape(len(ids), _RAW_FIELDS), self._half_lengths(ids)

    def read_unsubscribed(self, ids: list[str]) -> VehicleReadback:
        """SUMO's states of ``ids`` now with plain getters, converted (slower; for checks outside the step path)."""
        v = self._api.vehicle
        xy = np.array([v.getPosition(i) for i in ids], dtype=float).reshape(-1, 2)
        heading = sumo_angle_to_heading(np.array([v.getAngle(i) for i in ids]))
        speed = from_sumo_length(np.array([v.getSpeed(i) for i in ids]))
        lane = np.array(
            [-1 if v.getRoadID(i).startswith(":") or v.getRoadID(i) == "" else v.getLaneIndex(i) for i in ids],
            dtype=int,
        )
        half = np.array([self._lengths[i] for i in ids]) / 2.0
        centre = from_sumo_length(xy) - half[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        lateral = from_sumo_length(np.array([v.getLateralSpeed(i) for i in ids], dtype=float))
        return VehicleReadback(centre, heading, speed, np.where(lane >= 0, sumo_to_paper_lane(lane), NO_LANE), lateral)

    def lane_ids(self, ids: list[str]) -> list[str]:
        """SUMO's lane ids of ``ids`` (plain getters; for checks outside the step path)."""
        return [self._api.vehicle.getLaneID(vid) for vid in ids]

    def pending_ids(self) -> list[str]:
        """Vehicles added but not (yet) inserted into the network."""
        return list(self._api.simulation.getPendingVehicles())

    def vehicle_ids(self) -> list[str]:
        return list(self._api.vehicle.getIDList())

    def collisions(self) -> list[tuple[str, str]]:
        """Pairs SUMO reports in contact this step (with collision.action warn: every step of a contact)."""
        return [(c.collider, c.victim) for c in self._api.simulation.getCollisions()]

    # -- sumo-gui ------------------------------------------------------------------------------
    def show_target_lanes(self, ids: list[str], lanes: np.ndarray) -> None:
        """Colour each CAV in sumo-gui by its target lane and set its ``target_lane`` parameter (the view settings
        write it beside the car); only changes are sent. Nothing to do without a GUI."""
        if not self.backend.gui:
            return
        shown = self._shown_lanes
        for vid, lane in zip(ids, np.asarray(lanes).tolist(), strict=True):
            lane = int(lane)
            if shown.get(vid) != lane:
                try:
                    if lane in TARGET_LANE_COLOURS:
                        self._api.vehicle.setColor(vid, TARGET_LANE_COLOURS[lane])
                    self._api.vehicle.setParameter(vid, TARGET_LANE_PARAM, str(lane))
                except _TRACI_ERRORS as exc:
                    self._lost(exc)
                shown[vid] = lane

    def _frame_ring(self) -> None:
        """Fit the whole ring into sumo-gui's view with a small margin (the window's size decides the zoom)."""
        (x0, y0), (x1, y1) = self._api.simulation.getNetBoundary()
        margin = 0.08 * max(x1 - x0, y1 - y0)
        try:
            self._api.gui.setBoundary("View #0", x0 - margin, y0 - margin, x1 + margin, y1 + margin)
        except _TRACI_ERRORS as exc:
            self._lost(exc)

    def screenshot(self, path: Path) -> None:
        """Have sumo-gui save its view to ``path`` (PNG) at the end of the next :meth:`step`."""
        if not self.backend.gui:
            raise SimulationError("a screenshot needs a sumo-gui simulation (SumoBackend.sumo_gui())")
        try:
            self._api.gui.screenshot("View #0", str(path))
        except _TRACI_ERRORS as exc:
            self._lost(exc)
