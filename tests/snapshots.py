"""Hand-built snapshots for the kernel tests: vehicles placed by lane, arc length and small errors, no simulator."""

from __future__ import annotations

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.lanes import NO_LANE, lane_from_offset
from comocavs_sumo.control.rule import RuleController
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.collisions import box_corners
from comocavs_sumo.sim.snapshot import Snapshot


def random_snapshot(track: RingTrack, cfg: ScenarioConfig, rng: np.random.Generator, spread: float = 1.5) -> Snapshot:
    """``cfg.n_cavs`` CAVs and ``cfg.n_slow`` slow vehicles within ``spread`` m of arc length of each other, off
    their lane
    centres by up to 0.1 m and off the lane direction by up to 0.3 rad, so that neighbours, ties and road edges all
    occur."""
    n = cfg.n_cavs + cfg.n_slow
    lanes = rng.integers(0, 2, n)
    lane_s = rng.uniform(0.0, spread, n)
    xy, road = track.lane_pose(lanes, lane_s)
    normal = np.stack([-np.sin(road), np.cos(road)], axis=1)
    xy = xy + rng.uniform(-0.1, 0.1, n)[:, None] * normal
    heading = road + rng.uniform(-0.3, 0.3, n)
    proj = track.project(xy)
    lane = np.where(np.abs(proj.offset) > track.half_width, NO_LANE, lane_from_offset(proj.offset))
    s_on_lane = np.stack([track.lane_s(k, proj) for k in range(2)], axis=1)
    length = np.array([cfg.cav.length] * cfg.n_cavs + [cfg.slow.length] * cfg.n_slow)
    width = np.array([cfg.cav.width] * cfg.n_cavs + [cfg.slow.width] * cfg.n_slow)
    corners = box_corners(xy, heading, length, width)
    corner_offset = track.project(corners.reshape(-1, 2)).offset.reshape(n, 4)
    return Snapshot(
        step=1,
        time=cfg.dt,
        n_cavs=cfg.n_cavs,
        ids=tuple([f"cav{i}" for i in range(cfg.n_cavs)] + [f"slow{i}" for i in range(cfg.n_slow)]),
        xy=xy,
        heading=heading,
        speed=rng.uniform(0.0, cfg.cav.v_max, n),
        lane=lane.astype(np.int64),
        s=proj.s,
        offset=proj.offset,
        lane_s=s_on_lane[np.arange(n), np.where(lane == NO_LANE, lane_from_offset(proj.offset), lane)],
        s_on_lane=s_on_lane,
        road_heading=proj.heading,
        road_curvature=proj.curvature,
        lateral_speed=np.zeros(n),
        length=length,
        width=width,
        corners=corners,
        steering=rng.uniform(-cfg.cav.steer_max, cfg.cav.steer_max, cfg.n_cavs),
        lateral_extent=np.stack([corner_offset.min(axis=1), corner_offset.max(axis=1)], axis=1),
    )


def rule_motions(track: RingTrack, cfg: ScenarioConfig, snap: Snapshot, target: np.ndarray, *params) -> list:
    """(speed, steering) of the rule driver with each of ``params`` (RuleDriverParams) towards ``target`` lanes."""
    out = []
    for p in params:
        driver = RuleController(track, cfg, params=p)
        driver.target_lane = target.copy()
        out.append(driver.motion(snap, driver.lane_gaps(snap)))
    return out
