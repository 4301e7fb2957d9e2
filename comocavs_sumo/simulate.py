"""Run a controller on the co-simulation headless and summarise what happened."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.controllers import make_controller
from comocavs_sumo.cosim import CoSimulation
from comocavs_sumo.lanes import NO_LANE
from comocavs_sumo.paths import MAP_PATH, SUMO_NET_DIR


@dataclass
class RunSummary:
    """What one headless run measured (lab units)."""

    controller: str
    seed: int
    steps: int
    n_cavs: int
    n_slow: int
    cav_cav: int = 0
    cav_slow: int = 0
    road_departures: int = 0
    lane_changes: int = 0
    mean_cav_speed: float = 0.0
    wall_s: float = 0.0
    reset_ms: float = 0.0
    sumo_contact_steps: int = 0
    """Steps on which SUMO's own collision check reported a contact (cross-check only)."""
    collisions_by_step: list[int] = field(default_factory=list, repr=False)

    @property
    def collisions(self) -> int:
        return self.cav_cav + self.cav_slow + self.road_departures

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_s if self.wall_s > 0 else float("nan")

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("collisions_by_step")
        d["collisions"] = self.collisions
        d["steps_per_s"] = self.steps_per_s
        return d

    def table(self) -> str:
        rows = [
            ("controller", self.controller),
            ("seed / steps", f"{self.seed} / {self.steps}"),
            ("CAVs / slow vehicles", f"{self.n_cavs} / {self.n_slow}"),
            ("collisions (onsets)", f"{self.collisions}  = CAV-CAV {self.cav_cav} + CAV-slow {self.cav_slow} + road departures {self.road_departures}"),
            ("mean CAV speed", f"{self.mean_cav_speed:.3f} m/s"),
            ("lane changes", f"{self.lane_changes}"),
            ("wall time", f"{self.wall_s:.2f} s  ({self.steps_per_s:.0f} steps/s)"),
            ("reset", f"{self.reset_ms:.1f} ms"),
        ]
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def run_simulation(
    controller_name: str,
    cfg: ScenarioConfig,
    steps: int,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    progress: bool = True,
) -> RunSummary:
    """Drive every CAV with ``controller_name`` for ``steps`` steps; colliding CAVs are re-spawned."""
    sim = CoSimulation(cfg, net_dir=net_dir, map_path=map_path)
    try:
        controller = make_controller(controller_name, sim.track, cfg)
        snap = sim.reset(cfg.seed)
        controller.reset(snap)
        summary = RunSummary(controller_name, cfg.seed, steps, cfg.n_cavs, cfg.n_slow, reset_ms=sim.last_reset_s * 1e3)
        speed_sum = 0.0
        prev_lane = snap.lane[: cfg.n_cavs].copy()
        t0 = time.perf_counter()
        for _ in tqdm(range(steps), desc=f"simulate {controller_name}", unit="step", disable=not progress, leave=False):
            commands = controller.act(snap)
            result = sim.step(commands.speed, commands.steering)
            snap, events = result.snapshot, result.events
            summary.cav_cav += len(events.cav_cav)
            summary.cav_slow += len(events.cav_slow)
            summary.road_departures += len(events.road_departures)
            summary.collisions_by_step.append(events.total)
            summary.sumo_contact_steps += bool(sim.sumo_contacts())
            lane = snap.lane[: cfg.n_cavs]
            summary.lane_changes += int(np.sum((lane != prev_lane) & (lane != NO_LANE) & (prev_lane != NO_LANE)))
            speed_sum += float(snap.speed[: cfg.n_cavs].mean()) if cfg.n_cavs else 0.0
            respawned = events.involved_cavs()
            if len(respawned):
                snap = sim.respawn(respawned)
                controller.on_respawn(respawned, snap)
            prev_lane = snap.lane[: cfg.n_cavs].copy()
        summary.wall_s = time.perf_counter() - t0
        summary.mean_cav_speed = speed_sum / steps
        return summary
    finally:
        sim.close()
