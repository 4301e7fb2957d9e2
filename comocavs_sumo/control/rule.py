"""A classical reference driver: Stanley-type lane tracking, IDM car following, threshold lane changes.

Vectorised over all CAVs; gaps as in :mod:`comocavs_sumo.control.gaps`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig, from_dict, load_preset_data
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.base.lanes import LEFT_LANE, NO_LANE, RIGHT_LANE
from comocavs_sumo.base.paths import TRAINING_CONFIG_DIR
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.control.base import Commands, Controller, ControllerOptions, ShieldReport
from comocavs_sumo.control.gaps import LaneGaps, lane_gaps
from comocavs_sumo.control.shield import SafetyShield, ShieldParams, curve_steering, edge_safe_steering
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.bicycle import KinematicBicycle
from comocavs_sumo.sim.snapshot import Snapshot


@dataclass(frozen=True)
class RuleDriverParams:
    """Tuning of the rule-based driver (lab metres and seconds)."""

    desired_speed: float = 1.0
    idm_accel: float = 1.5
    idm_decel: float = 2.0
    idm_headway: float = 0.5
    idm_min_gap: float = 0.10
    lateral_gain: float = 6.0
    """Stanley gain on the distance to the target lane centre (1/s)."""
    soft_speed: float = 0.3
    """Keeps the Stanley term finite at low speed (m/s)."""
    heading_gain: float = 1.0
    max_approach_angle: float = 0.2
    """Largest angle (rad) to the lane direction while moving across to the target lane."""
    approach_full_speed: float | None = None
    """Below this speed (m/s) the largest approach angle shrinks with the speed, to ``approach_floor`` of it at rest;
    None keeps it constant (the ``rule`` baseline). At low speed the Stanley term stays at its largest angle until
    close to the target lane's centre and the CAV overshoots it: changing lanes outwards in a bend, over the road's
    edge (measured: most of the rule driver's road departures in crawling_blockers and dense)."""
    approach_floor: float = 0.5
    heading_gain_speed: float | None = None
    """Below this speed (m/s) the heading gain grows as 1/speed (up to ``max_heading_gain_factor`` times), so that the
    heading settles within the same road length at any speed; None keeps it constant (the ``rule`` baseline). At a
    constant gain the heading turns back per metre driven no faster at 0.2 m/s than at 1 m/s, where the 10 Hz steps
    bound the gain, and a slow lane change over-runs the lane's centre by more than the 2 cm between box and edge."""
    max_heading_gain_factor: float = 4.0
    edge_preview_steps: int = 0
    """With > 0, each steering command is previewed this many steps against the road's edges and replaced by the
    closest reachable one that keeps the box on the road where it would not
    (:func:`~comocavs_sumo.control.shield.edge_safe_steering`, speeding up at ``idm_accel`` in the preview); 0 turns
    it off (the ``rule`` baseline)."""
    edge_margin: float = 0.003
    """Distance (m) the previewed corners keep from the edges."""
    turn_back_curvature: float | None = None
    """Path curvature (1/m) the driver keeps in hand to turn back onto the target lane: the approach angle stays below
    sqrt(2 x this x the distance to the lane's centre), the angle from which that curvature brings the CAV onto the
    centre line with its heading along the lane. The bound is in road length, not time, so it holds at any speed;
    None leaves the angle to ``max_approach_angle`` (and ``approach_full_speed``) alone (the ``rule`` baseline)."""
    change_threshold: float = 1.2
    """Consider changing lanes when a slower leader is closer than this (m)."""
    lane_speed_horizon: float | None = None
    """With a value (s), a lane change must promise speed, not only room: each lane is worth
    min(desired speed, its leader's speed + (gap - min_front_gap) / this horizon), the speed that closes the gap to
    the leader over the horizon, and the other lane must be worth ``min_speed_gain`` more. None compares the gaps
    (the ``rule`` baseline): there a CAV changes lanes for a longer gap behind a slower leader."""
    min_speed_gain: float = 0.05
    min_front_gap: float = 0.6
    """The other lane needs at least this much free road ahead (m), and more than the current lane."""
    min_rear_gap: float = 0.25
    min_rear_time_gap: float = 0.6
    """The other lane needs min_rear_gap + closing speed x this time behind (m)."""
    hold_steps: int = 20
    """After a lane decision, keep it at least this many steps."""
    occupancy_margin: float = 0.01
    """A vehicle occupies a lane once its box reaches this far (m) over the lane line."""

    def __post_init__(self) -> None:
        if self.approach_full_speed is not None and not self.approach_full_speed > 0:
            raise ConfigError(
                f"teacher.approach_full_speed = {self.approach_full_speed} is out of range; allowed: > 0 m/s, or null"
            )
        if not 0.0 < self.approach_floor <= 1.0:
            raise ConfigError(f"teacher.approach_floor = {self.approach_floor} is out of range; allowed: 0 < f <= 1")
        for name, unit in (("heading_gain_speed", "m/s"), ("turn_back_curvature", "1/m"), ("lane_speed_horizon", "s")):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ConfigError(f"teacher.{name} = {value} is out of range; allowed: > 0 {unit}, or null (off)")
        if not self.max_heading_gain_factor >= 1.0:
            raise ConfigError(
                f"teacher.max_heading_gain_factor = {self.max_heading_gain_factor} is out of range; allowed: >= 1"
            )
        if not (isinstance(self.edge_preview_steps, int) and 0 <= self.edge_preview_steps <= 50):
            raise ConfigError(
                f"teacher.edge_preview_steps = {self.edge_preview_steps!r} is out of range; allowed: an integer 0 to "
                "50 (0: off)"
            )
        if not self.edge_margin >= 0:
            raise ConfigError(f"teacher.edge_margin = {self.edge_margin} is out of range; allowed: >= 0 m")


class RuleController(Controller):
    """The ``rule`` baseline."""

    name = "rule"
    accepts = frozenset({"lane"})
    """``--lane L`` keeps every CAV on lane L (a pure lane tracker, to compare with the lane-L expert)."""

    def __init__(
        self,
        track: RingTrack,
        cfg: ScenarioConfig,
        options: ControllerOptions | None = None,
        params: RuleDriverParams | None = None,
    ) -> None:
        super().__init__(track, cfg, options)
        self.p = params or RuleDriverParams()
        self.bicycle = KinematicBicycle(cfg.cav, cfg.dt)
        self.target_lane = np.zeros(cfg.n_cavs, dtype=int)
        self.hold = np.zeros(cfg.n_cavs, dtype=int)

    def reset(self, snapshot: Snapshot) -> None:
        lane = snapshot.lane[: snapshot.n_cavs]
        self.target_lane = np.where(
            lane == NO_LANE, np.where(snapshot.offset[: snapshot.n_cavs] >= 0, LEFT_LANE, RIGHT_LANE), lane
        )
        if self.options.lane is not None:
            self.target_lane[:] = self.options.lane
        self.hold = np.zeros(snapshot.n_cavs, dtype=int)

    def on_respawn(self, cav_indices: np.ndarray, snapshot: Snapshot) -> None:
        self.target_lane[cav_indices] = snapshot.lane[cav_indices] if self.options.lane is None else self.options.lane
        self.hold[cav_indices] = 0

    def lane_gaps(self, snap: Snapshot) -> LaneGaps:
        return lane_gaps(snap, self.track, self.p.occupancy_margin, self.p.desired_speed)

    def choose_lanes(self, snap: Snapshot, gaps: LaneGaps) -> None:
        """Update ``target_lane`` (and the hold counters) with this step's lane decisions; public so that a learner
        can be taught them (:mod:`comocavs_sumo.learning.imitation`)."""
        p = self.p
        n = snap.n_cavs
        rows = np.arange(n)
        v = snap.speed[:n]
        cur, other = self.target_lane, 1 - self.target_lane
        blocked = (gaps.front_gap[rows, cur] < p.change_threshold) & (
            gaps.front_speed[rows, cur] < p.desired_speed - 0.05
        )
        if p.lane_speed_horizon is None:
            better = gaps.front_gap[rows, other] > gaps.front_gap[rows, cur] + 0.1
        else:
            worth = np.minimum(
                gaps.front_speed + np.maximum(gaps.front_gap - p.min_front_gap, 0.0) / p.lane_speed_horizon,
                p.desired_speed,
            )
            better = worth[rows, other] > worth[rows, cur] + p.min_speed_gain
        front_ok = (gaps.front_gap[rows, other] > p.min_front_gap) & better
        closing = np.maximum(gaps.rear_speed[rows, other] - v, 0.0)
        rear_ok = gaps.rear_gap[rows, other] > p.min_rear_gap + closing * p.min_rear_time_gap
        change = blocked & front_ok & rear_ok & (self.hold <= 0)
        self.target_lane = np.where(change, other, cur)
        self.hold = np.where(change, p.hold_steps, self.hold - 1)

    def act(self, snap: Snapshot) -> Commands:
        gaps = self.lane_gaps(snap)
        if self.options.lane is None:
            self.choose_lanes(snap, gaps)
        speed, steering = self.motion(snap, gaps)
        return Commands(speed=speed, steering=steering, target_lane=self.target_lane.copy())

    def motion(self, snap: Snapshot, gaps: LaneGaps) -> tuple[np.ndarray, np.ndarray]:
        """Speed (IDM) and steering (Stanley) commands towards the current target lanes."""
        p = self.p
        n = snap.n_cavs
        rows = np.arange(n)
        v = snap.speed[:n]
        # IDM against the closest leader in the lanes the CAV is in or moving to.
        own = np.where(snap.lane[:n] == NO_LANE, self.target_lane, snap.lane[:n])
        lead_gap = np.minimum(gaps.front_gap[rows, own], gaps.front_gap[rows, self.target_lane])
        use_target = gaps.front_gap[rows, self.target_lane] <= gaps.front_gap[rows, own]
        lead_speed = np.where(use_target, gaps.front_speed[rows, self.target_lane], gaps.front_speed[rows, own])
        dv = v - lead_speed
        s_star = p.idm_min_gap + np.maximum(
            v * p.idm_headway + v * dv / (2.0 * np.sqrt(p.idm_accel * p.idm_decel)), 0.0
        )
        gap = np.maximum(lead_gap, 1e-3)
        accel = p.idm_accel * (1.0 - (v / p.desired_speed) ** 4 - (s_star / gap) ** 2)
        accel = np.maximum(accel, -p.idm_decel * 4.0)
        speed = np.clip(v + accel * self.cfg.dt, self.cfg.cav.v_min, min(p.desired_speed, self.cfg.cav.v_max))
        # Stanley-type tracking of the target lane centre, with heading and curvature previewed
        # half a step ahead (the command holds for the whole step).
        lane_offset = self.track.lane_centre_offset[self.target_lane]
        error = snap.offset[:n] - lane_offset
        s_preview = snap.s[:n] + 0.5 * v * self.cfg.dt
        kappa_road = self.track.centre.curvature_at_s(s_preview)
        road_heading = self.track.centre.heading_at_s(s_preview)
        cav = self.cfg.cav
        beta_ff, feed_forward = curve_steering(kappa_road, lane_offset, cav)
        largest = p.max_approach_angle
        if p.approach_full_speed is not None:
            share = p.approach_floor + (1.0 - p.approach_floor) * v / p.approach_full_speed
            largest = p.max_approach_angle * np.clip(share, p.approach_floor, 1.0)
        if p.turn_back_curvature is not None:
            # The distance to the centre line left after this step, at today's heading to the road.
            drift = v * self.cfg.dt * np.sin(wrap_angle(snap.heading[:n] - snap.road_heading[:n]))
            left = np.maximum(np.sign(error) * (error + drift), 0.0)
            largest = np.minimum(largest, np.sqrt(2.0 * p.turn_back_curvature * left))
        approach = np.clip(np.arctan(p.lateral_gain * error / (v + p.soft_speed)), -largest, largest)
        # At the centre of gravity the velocity points along heading + slip angle: aim the course, not the body.
        heading_error = wrap_angle(road_heading - approach - beta_ff - snap.heading[:n])
        gain = p.heading_gain
        if p.heading_gain_speed is not None:
            # The faster of today's and the commanded speed: the command holds while the CAV speeds up.
            v_step = np.maximum(np.maximum(v, speed), 1e-3)
            gain = p.heading_gain * np.clip(p.heading_gain_speed / v_step, 1.0, p.max_heading_gain_factor)
        steering = feed_forward + gain * heading_error
        if p.edge_preview_steps > 0:
            steering = edge_safe_steering(
                self.track,
                self.bicycle,
                snap,
                speed,
                steering,
                p.edge_preview_steps,
                p.edge_margin,
                p.idm_accel,
                min(p.desired_speed, self.cfg.cav.v_max),
            )
        return speed, steering


class ShieldedRuleController(RuleController):
    """The ``rule-shield`` baseline: the rule driver behind the safety shield CDGMP drives with (its default
    :class:`ShieldParams`, as the shipped gates were trained). It tells what the shield adds to a driver that needs
    no training, apart from what the learned parts add: the shield checks the rule driver's lane decisions (a vetoed
    one may be taken again at the next step) and caps its speed."""

    name = "rule-shield"

    def __init__(
        self,
        track: RingTrack,
        cfg: ScenarioConfig,
        options: ControllerOptions | None = None,
        params: RuleDriverParams | None = None,
        shield: ShieldParams | None = None,
    ) -> None:
        super().__init__(track, cfg, options, params)
        self.shield = SafetyShield(track, cfg, shield or ShieldParams())

    def act(self, snap: Snapshot) -> Commands:
        current = self.target_lane.copy()
        gaps = self.lane_gaps(snap)
        shield_gaps = self.shield.gaps(snap, current)
        chosen = current
        if self.options.lane is None:
            self.choose_lanes(snap, gaps)
            chosen = self.target_lane
            self.target_lane = self.shield.lanes(snap, shield_gaps, current, chosen)
            self.hold = np.where(self.target_lane != chosen, 0, self.hold)  # vetoed: free to try again
        speed, steering = self.motion(snap, gaps)
        caps = self.shield.capped_speed(snap, shield_gaps, self.target_lane, speed, steering)
        previewed = self.shield.steering(snap, caps.speed, steering)
        report = ShieldReport(
            caps.by_safe_speed,
            caps.by_lane_change,
            caps.by_edge,
            vetoed=self.target_lane != chosen,
            steering_replaced=previewed != steering,
        )
        return Commands(speed=caps.speed, steering=previewed, target_lane=self.target_lane.copy(), shield=report)


TEACHER_CONFIG = TRAINING_CONFIG_DIR / "imitation.yaml"
"""The imitation config whose presets hold the teachers (``comocavs imitate``)."""
DEFAULT_TEACHER_PRESET = "preview_teacher"
"""The preset that taught the default CDGMP stack."""


def teacher_settings(preset: str, path: Path = TEACHER_CONFIG) -> tuple[RuleDriverParams, ShieldParams]:
    """The teacher's settings and the shield of an imitation preset, as ``comocavs imitate --preset`` reads them."""
    data = load_preset_data(path, preset)
    return (
        from_dict(RuleDriverParams, data.get("teacher"), prefix="teacher."),
        from_dict(ShieldParams, data.get("shield"), prefix="shield."),
    )


class TeacherRuleController(ShieldedRuleController):
    """The ``rule-teacher`` baseline: the teacher a taught CDGMP stack imitated, driving every CAV alone, as it does in
    round 0 of ``comocavs imitate`` (the ``rule`` driver with an imitation preset's teacher settings, behind that
    preset's shield). A learned stack that drives no better than this has learnt nothing its teacher did not know."""

    name = "rule-teacher"
    accepts = frozenset({"teacher_preset"})
    """``--teacher-preset NAME``: the imitation preset whose teacher drives (default ``preview_teacher``)."""

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None) -> None:
        options = options or ControllerOptions()
        preset = options.teacher_preset or DEFAULT_TEACHER_PRESET
        super().__init__(track, cfg, options, *teacher_settings(preset))
        if preset != DEFAULT_TEACHER_PRESET:
            self.overrides.append(f"teacher preset {preset}")
