"""SUMO's LC2013 lane choice for CAVs that SUMO does not drive: a second SUMO with a driven twin of every vehicle.

SUMO evaluates no lane-change model for a vehicle moved with moveToXY (libsumo's getLaneChangeState reports no wish
for one, in 4,800 queries measured), so the bicycle-model CAVs cannot ask SUMO where LC2013 would go. A second SUMO
can: it runs over TraCI (libsumo holds the one simulation of this process), on the same net, with a twin of every
vehicle of the co-simulation. Before each of its steps, every twin is put where its vehicle is (``vehicle.moveTo``,
which leaves it under SUMO's own models), at its speed: the CAVs' twins (LC2013, with ``sumo_driver``'s parameters,
as the ``sumo-lc2013`` baseline's CAVs) on the lanes their CAVs are heading for, the slow vehicles on their lanes at
their speeds. SUMO then moves the twins one step with its car following and, where LC2013 wants and may, changes a
twin's lane at once (instant lane changes: a twin is placed anew every step, and moving a vehicle in the middle of a
continuous lane change crashed SUMO); the lane each CAV twin ends the step on is LC2013's choice.

The twins' SUMO counts no collisions (its vehicles overlap wherever the co-simulation's do); LC2013's own state (its
wish to gain speed, built up over steps; its lane-change bookkeeping) lives on from step to step, as it does for a
vehicle SUMO drives.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.lanes import NO_LANE, lane_from_offset, sumo_to_paper_lane
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.snapshot import Snapshot
from comocavs_sumo.sim.sumo_net import SLOW_TYPE, SUMO_DRIVEN_CAV_TYPES, NetFiles
from comocavs_sumo.sim.sumo_sim import SumoBackend, SumoSimulation

TWIN_SEED = 0
"""SUMO's seed in the twins' simulation (nothing random is left in it: no speed deviation, LC2013's sigma 0)."""


class Lc2013LaneChoice:
    """The lanes SUMO's LC2013 would choose for the CAVs of a co-simulation (see the module docstring)."""

    def __init__(self, files: NetFiles, cfg: ScenarioConfig, track: RingTrack) -> None:
        twin_cfg = cfg.replace(sumo=dataclasses.replace(cfg.sumo, sumo_collision_check=False))
        self.sumo = SumoSimulation(
            files,
            twin_cfg,
            SUMO_DRIVEN_CAV_TYPES["LC2013"],
            SumoBackend("traci"),
            instant_lane_changes=True,
            rerouters=False,
        )
        self.track = track
        self._ids: list[str] = []
        self._cav_ids: list[str] = []
        self._resubscribe = False

    def start(self, snap: Snapshot, cav_lanes: np.ndarray) -> None:
        """Start (or restart) the twins' SUMO with a twin of every vehicle of ``snap``, the CAVs' twins on
        ``cav_lanes``."""
        self.sumo.start(TWIN_SEED)
        self._resubscribe = False
        n = snap.n_cavs
        self._ids = list(snap.ids)
        self._cav_ids = self._ids[:n]
        for vid in self._ids:
            self._add(vid)
        self._place(snap, cav_lanes)
        self.sumo.step()
        self.sumo.subscribe(self._cav_ids)

    def _add(self, vid: str) -> None:
        self.sumo.add_placed(vid, self.sumo.cav_type if vid in self._cav_ids else SLOW_TYPE)

    def choose(self, snap: Snapshot, cav_lanes: np.ndarray) -> np.ndarray:
        """Place every twin as ``snap`` has its vehicle, the CAVs' twins on ``cav_lanes``; after one step of the
        twins' SUMO, the paper lane each CAV's twin is on (``cav_lanes`` where it is on a junction's lane)."""
        self._place(snap, cav_lanes)
        self.sumo.step()
        if self._resubscribe:
            self.sumo.subscribe(self._cav_ids)  # once the new twins are in (a vehicle not in yet takes none)
            self._resubscribe = False
        missing = set(self._ids) - set(self.sumo.vehicle_ids())
        if missing:
            # SUMO removed a twin (none should reach its route's end, see SumoSimulation.place_on_lanes): a new one,
            # put in place at the next step; the CAVs keep their lanes for this one.
            for vid in sorted(missing):
                self._add(vid)
            self._resubscribe = bool(missing & set(self._cav_ids))
            return cav_lanes.copy()
        raw, _ = self.sumo.read_raw(self._cav_ids)
        index = raw[:, 4].astype(int)
        return np.where(index < 0, cav_lanes, sumo_to_paper_lane(np.maximum(index, 0)))

    def _place(self, snap: Snapshot, cav_lanes: np.ndarray) -> None:
        n = snap.n_cavs
        lanes = np.where(snap.lane == NO_LANE, lane_from_offset(snap.offset), snap.lane)
        lanes[:n] = cav_lanes
        forward = np.stack([np.cos(snap.heading), np.sin(snap.heading)], axis=1)
        front = snap.xy + 0.5 * snap.length[:, None] * forward
        front_on_lane, _ = self.track.lane_pose(lanes, self.track.lane_s(lanes, self.track.project(front)))
        self.sumo.place_on_lanes(self._ids, front_on_lane, lanes, snap.speed)
        self.sumo.hold_speeds(self._ids[n:], snap.speed[n:])

    def close(self) -> None:
        self.sumo.close()
