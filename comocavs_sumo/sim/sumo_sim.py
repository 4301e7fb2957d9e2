"""The one place that talks to libsumo, and the one boundary between lab and SUMO units.

Everything passed in and returned is in lab metres, seconds, radians (math convention) and
box-centre positions; SUMO's scaled metres, compass degrees and front-bumper positions never
leave this module. libsumo holds ONE simulation per process, so a process-wide guard refuses a
second live :class:`SumoSimulation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import libsumo
import numpy as np
from numba import njit

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import SimulationError
from comocavs_sumo.base.lanes import NO_LANE, paper_to_sumo_lane, sumo_to_paper_lane
from comocavs_sumo.base.units import from_sumo_length, heading_to_sumo_angle, sumo_angle_to_heading, to_sumo_length
from comocavs_sumo.sim.sumo_net import CAV_TYPE, EDGE_IDS, SLOW_TYPE, SUMO_DRIVEN_CAV_TYPES, NetFiles

_ACTIVE: SumoSimulation | None = None
"""The live simulation of this process, if any."""


def libsumo_in_use() -> bool:
    """Whether a libsumo simulation is live in this process (a second one would be refused)."""
    return _ACTIVE is not None


MOVE_KEEP_ROUTE = 2
"""moveToXY keepRoute: exact x/y (incl. lateral offset and off-road), any edge of the net."""
_C = libsumo.constants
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
    """A libsumo simulation of the ring net with the scenario's step length and collision options.

    ``cav_type`` is the vType the CAVs are inserted with: ``CAV_TYPE`` for CAVs placed by
    :meth:`move` every step, or one of ``SUMO_DRIVEN_CAV_TYPES`` for CAVs that SUMO drives itself.
    """

    def __init__(self, files: NetFiles, cfg: ScenarioConfig, cav_type: str = CAV_TYPE) -> None:
        files.check()
        allowed = (CAV_TYPE, *SUMO_DRIVEN_CAV_TYPES.values())
        if cav_type not in allowed:
            raise SimulationError(f"unknown CAV vType {cav_type!r}; allowed: {', '.join(allowed)}")
        self.files = files
        self.cfg = cfg
        self.cav_type = cav_type
        self._running = False
        self._lengths: dict[str, float] = {}
        self._subscribed: list[str] = []
        self._resubscribe: list[str] = []
        """Re-inserted vehicles whose subscription is renewed after the next step."""
        self._half_cache: dict[tuple[str, ...], np.ndarray] = {}
        self._match_radius = float(to_sumo_length(cfg.sumo.move_match_radius))

    # -- lifecycle -------------------------------------------------------------------------
    def _args(self, seed: int) -> list[str]:
        args = [
            "-c",
            str(self.files.sumocfg),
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
        if self.cav_type == SUMO_DRIVEN_CAV_TYPES["LC2013"]:
            args += ["--lanechange.duration", repr(self.cfg.sumo_driver.lane_change_duration)]
        return args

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

    def start(self, seed: int) -> None:
        """Start (or reload, which is much cheaper) the simulation with an empty ring at time 0."""
        global _ACTIVE
        if _ACTIVE is not None and _ACTIVE is not self:
            raise SimulationError(
                "a libsumo simulation is already running in this process; libsumo supports one per process: "
                "close it first, or run each simulation in its own process (e.g. SB3 SubprocVecEnv)"
            )
        try:
            if self._running:
                libsumo.simulation.load(self._args(seed))
            else:
                libsumo.simulation.start(["sumo", *self._args(seed)])
        except libsumo.TraCIException as exc:
            raise SimulationError(f"SUMO could not start with {self.files.sumocfg}: {exc}") from None
        self._running = True
        _ACTIVE = self
        self._lengths = {}
        self._half_cache = {}
        self._subscribed = []
        self._resubscribe = []
        self._apply_vtypes()

    def _apply_vtypes(self) -> None:
        """Set the run's vehicle parameters on the net's vTypes (the files hold the defaults)."""
        c, s = self.cfg.cav, self.cfg.slow
        vt = libsumo.vehicletype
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

    def close(self) -> None:
        global _ACTIVE
        if self._running:
            libsumo.simulation.close()
            self._running = False
        if _ACTIVE is self:
            _ACTIVE = None

    @property
    def running(self) -> bool:
        return self._running

    @property
    def time(self) -> float:
        return libsumo.simulation.getTime()

    # -- vehicles ----------------------------------------------------------------------------
    def _road_position(self, xy: np.ndarray) -> tuple[str, float, int]:
        x, y = to_sumo_length(xy)
        edge, pos, lane_index = libsumo.simulation.convertRoad(float(x), float(y), False, "passenger")
        return edge, pos, lane_index

    def _route_from(self, edge: str) -> str:
        """A route that starts on ``edge`` (the rerouters keep every vehicle looping afterwards)."""
        route_id = f"ring_from_{edge}"
        if route_id not in libsumo.route.getIDList():
            i = EDGE_IDS.index(edge)
            libsumo.route.add(route_id, [EDGE_IDS[i], EDGE_IDS[1 - i]])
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
        libsumo.vehicle.add(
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
        libsumo.vehicle.setMaxSpeed(vid, to_sumo_length(max_speed))
        libsumo.vehicle.setLaneChangeMode(vid, 0)

    def add_cav(self, vid: str) -> None:
        """Insert a CAV that :meth:`move` places exactly (speed and lane-change logic of SUMO off)."""
        if self.cav_type != CAV_TYPE:
            raise SimulationError(
                f"add_cav is for moved CAVs; this simulation's CAVs are driven by SUMO ({self.cav_type}): use "
                "add_sumo_cav"
            )
        libsumo.vehicle.add(vid, self._route_from(EDGE_IDS[0]), typeID=CAV_TYPE, depart="now")
        libsumo.vehicle.setSpeedMode(vid, 0)
        libsumo.vehicle.setLaneChangeMode(vid, 0)
        self._lengths[vid] = self.cfg.cav.length
        self._half_cache = {}

    def add_sumo_cav(self, vid: str, lane: int, centre_xy: np.ndarray, heading: float, speed: float) -> None:
        """Insert a CAV that SUMO drives with its own car-following and lane-change model (the baselines)."""
        if self.cav_type == CAV_TYPE:
            raise SimulationError("add_sumo_cav needs a simulation started with a SUMO-driven CAV vType")
        self._add_driven(vid, self.cav_type, self.cfg.cav.length, lane, centre_xy, heading, speed)

    def reinsert_sumo_cav(self, vid: str, lane: int, centre_xy: np.ndarray, heading: float, speed: float) -> None:
        """Re-spawn a SUMO-driven CAV: remove it and insert it anew at this pose. moveToXY on a vehicle in the middle
        of a continuous lane change leaves SUMO's lane-change state behind, and SUMO crashed (a segfault) two steps
        later (LC2013, 16 CAVs and 8 slow vehicles, seed 4; see SUMO issue #7496)."""
        self.remove(vid)
        self.add_sumo_cav(vid, lane, centre_xy, heading, speed)
        if vid in self._subscribed:
            self._resubscribe.append(vid)  # once inserted, at the next step: subscribing before segfaults libsumo

    def remove(self, vid: str) -> None:
        libsumo.vehicle.remove(vid)
        self._lengths.pop(vid, None)
        self._half_cache = {}

    def _half_lengths(self, ids: list[str]) -> np.ndarray:
        """Half vehicle lengths of ``ids`` (cached per id list: this runs every step)."""
        key = tuple(ids)
        half = self._half_cache.get(key)
        if half is None:
            half = self._half_cache[key] = np.array([self._lengths[v] for v in ids]) / 2.0
        return half

    def move(self, ids: list[str], xy: np.ndarray, heading: np.ndarray, speed: np.ndarray) -> None:
        """Place vehicles (box centres, lab units) for the next step with moveToXY, telling SUMO their speed."""
        half = self._half_lengths(ids)
        fx = to_sumo_length(xy[:, 0] + half * np.cos(heading)).tolist()
        fy = to_sumo_length(xy[:, 1] + half * np.sin(heading)).tolist()
        angle = heading_to_sumo_angle(heading).tolist()
        v = to_sumo_length(speed).tolist()
        move, prev = libsumo.vehicle.moveToXY, libsumo.vehicle.setPreviousSpeed
        radius = self._match_radius
        for i, vid in enumerate(ids):
            move(vid, "", -1, fx[i], fy[i], angle[i], MOVE_KEEP_ROUTE, radius)
            prev(vid, v[i])

    def step(self) -> None:
        libsumo.simulationStep()
        if self._resubscribe:
            for vid in self._resubscribe:
                libsumo.vehicle.subscribe(vid, _VARS)
            self._resubscribe = []

    subscription_results = staticmethod(libsumo.vehicle.getAllSubscriptionResults)
    """libsumo's subscription results of every subscribed vehicle (the bench's bare loop reads them as the step path
    does)."""

    def subscribe(self, ids: list[str]) -> None:
        """Subscribe once to the state variables read back each step."""
        for vid in ids:
            libsumo.vehicle.subscribe(vid, _VARS)
        self._subscribed = list(ids)

    def read_raw(self, ids: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """States of ``ids`` after the last step from the subscriptions, in SUMO's units (rows of
        ``_RAW_FIELDS``), and their half lengths.

        :func:`readback_into` (in a kernel) or :func:`convert_readback` converts them.
        """
        results = libsumo.vehicle.getAllSubscriptionResults()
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
        v = libsumo.vehicle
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
        return [libsumo.vehicle.getLaneID(vid) for vid in ids]

    def pending_ids(self) -> list[str]:
        """Vehicles added but not (yet) inserted into the network."""
        return list(libsumo.simulation.getPendingVehicles())

    def vehicle_ids(self) -> list[str]:
        return list(libsumo.vehicle.getIDList())

    def collisions(self) -> list[tuple[str, str]]:
        """Pairs SUMO reports in contact this step (with collision.action warn: every step of a contact)."""
        return [(c.collider, c.victim) for c in libsumo.simulation.getCollisions()]
