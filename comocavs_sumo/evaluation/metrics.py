"""What one seed's run measured, step by step: collisions by kind, speed, lane changes, gaps, hesitations, lane
tracking."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from comocavs_sumo.base.config import VehicleParams
from comocavs_sumo.base.lanes import LEFT_LANE, NO_LANE, RIGHT_LANE
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.control.base import ShieldReport
from comocavs_sumo.sim.collisions import CollisionEvents
from comocavs_sumo.sim.snapshot import Snapshot

HESITATION_WINDOW = 3
"""A lane decision reverted within this many steps counts as a hesitation."""
REACHED_TOLERANCE = 0.02
"""A CAV has reached its target lane once its centre stays within this distance (m) of the lane's centre line."""
REACH_DEADLINE_S = 3.0
"""``reach_rate`` counts lane changes completed within this time (s)."""
REGIMES = ("changing_lanes", "shield_capped", "following", "free_road")
"""Where a CAV's time goes, one regime per CAV and step, the first that applies: away from its target lane's centre
line (CHANGING_TOLERANCE), its speed lowered by the safety shield, a leader in its lane within FOLLOWING_TIME_S at
full speed, else free road."""
CHANGING_TOLERANCE = 0.03
"""m from the target lane's centre line (the shield's ``lane_change_tolerance``)."""
FOLLOWING_TIME_S = 1.0
"""A CAV follows a leader whose bumper is nearer than this many seconds at ``cav.v_max``."""


def same_lane_front_gaps(snap: Snapshot, lane_lengths: np.ndarray) -> np.ndarray:
    """Per CAV, the bumper-to-bumper gap (m) to the nearest vehicle ahead in its lane (``inf`` when none)."""
    n = snap.n_cavs
    half = 0.5 * snap.length
    out = np.full(n, np.inf)
    others = np.arange(snap.n_vehicles)
    for lane in (LEFT_LANE, RIGHT_LANE):
        members = snap.lane == lane
        cavs = np.flatnonzero(members[:n])
        if len(cavs) == 0 or members.sum() < 2:
            continue
        s = snap.s_on_lane[:, lane]
        ahead = np.mod(s[None, members] - s[cavs, None], lane_lengths[lane])
        gap = ahead - half[cavs, None] - half[None, members]
        gap[others[members][None, :] == cavs[:, None]] = np.inf
        out[cavs] = gap.min(axis=1)
    return out


@dataclass
class SeedResult:
    """What one seed's run measured (lab units)."""

    seed: int
    """The scenario seed: it fixes every vehicle's start, lane and speed."""
    steps: int
    """Simulation steps of the run."""
    collisions: int = 0
    """Total onsets: cav_cav + cav_slow + road_departures."""
    cav_cav: int = 0
    """Onsets of overlap between two CAVs' boxes (heading-aware separating-axis test), once per pair and contact."""
    cav_slow: int = 0
    """Onsets of overlap between a CAV's box and a slow vehicle's."""
    road_departures: int = 0
    """Onsets of a CAV corner beyond the road's solid boundary."""
    mean_speed: float = 0.0
    """Mean CAV speed over all steps and CAVs (m/s)."""
    background_speed: float | None = None
    """Mean speed of the SUMO-driven slow vehicles over all steps (m/s): what the CAVs cost the traffic they share
    the ring with; None without slow vehicles."""
    slow_into_cav: int = 0
    """CAV-slow onsets with the slow vehicle behind the CAV (it ran into the CAV)."""
    lane_changes: int = 0
    """Times a CAV's box centre crossed from one lane into the other (re-spawns excluded)."""
    min_gap: float | None = None
    """Smallest same-lane bumper-to-bumper gap from a CAV to its leader (m); None if never measurable."""
    hesitations: int = 0
    """Lane decisions reverted within HESITATION_WINDOW steps."""
    respawns: int = 0
    """CAVs put back at a free place after a collision or a road departure."""
    lateral_rms: float | None = None
    """RMS distance (m) from the target lane's centre line once a CAV has reached it; None if none did."""
    lane_reach_s: float | None = None
    """Mean time (s) from a start on the other lane until the CAV stays within REACHED_TOLERANCE of the target
    centre line."""
    reach_rate: float | None = None
    """Share of starts on the other lane that reach the target lane within REACH_DEADLINE_S; None if there were none."""
    decide_ms: float = 0.0
    """Mean wall time of the controller's decision per step, for all CAVs together."""
    wall_s: float = 0.0
    """Wall time of the run's episode (s)."""
    steps_per_s: float = 0.0
    """Simulation steps per second of wall time, decisions and metrics included."""
    reset_ms: float = 0.0
    """Wall time of the scenario's reset (ms)."""
    regime_share: dict[str, float] = field(default_factory=dict)
    """Share of CAV time in each of :data:`REGIMES`."""
    regime_speed: dict[str, float | None] = field(default_factory=dict)
    """Mean CAV speed (m/s) in each regime; None where a regime never occurred."""
    shield_capped_by_safe_speed: float = 0.0
    """Share of CAV time in which the shield's safe speed lowered the policy's speed."""
    shield_capped_by_lane_change_speed: float = 0.0
    """Share of CAV time in which the shield's lane-change speed cap lowered it."""
    shield_capped_by_edge_guard: float = 0.0
    """Share of CAV time in which the shield's edge guard lowered it."""
    shield_vetoes: int = 0
    """Gate decisions to change lanes that the shield's lane-change check kept from taking effect."""
    shield_steering_replaced: float = 0.0
    """Share of CAV time in which the shield's steering preview replaced the steering command."""
    steering_beyond_limit: float = 0.0
    """Share of CAV steps whose turn needs more steering than ``cav.steer_max`` (see :func:`steering_from_poses`)."""
    steering_rate_beyond_limit: float = 0.0
    """Share of CAV steps whose steering changes faster than ``cav.steer_rate_limit`` allows."""
    sumo_unregistrable: float = 0.0
    """Share of CAV steps in which a moved CAV's box reached into the other lane where SUMO's rule cannot register it
    (SUMO then keeps the shadow lane it had; see ``sumo.partial_lanes``)."""
    policy: str | None = None
    """The policy file this run drove with, where a variant is several (one per training seed); a run is one
    (policy, seed) pair. Left out of the JSON where there is one."""


STEERING_TOLERANCE = 1e-6
"""rad: what the steering recomputed from the poses may exceed a limit by (rounding) and still count as within it."""
STEERING_MIN_SPEED = 0.01
"""m/s: below this a step's turn is too small to tell the steering (SUMO reports headings to about 1e-6 rad)."""


def steering_from_poses(heading_change: np.ndarray, speed: np.ndarray, vehicle: VehicleParams, dt: float) -> np.ndarray:
    """The steering angle that turns each CAV by ``heading_change`` in a step of ``dt`` at ``speed`` (the speed
    after the step): the kinematic bicycle model of the moved CAVs inverted (its heading turns at v sin(beta) / lr),
    applied the same way to every controller's poses. inf where no steering turns it that far; nan below
    ``STEERING_MIN_SPEED`` (no turn tells the steering)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        sin_beta = heading_change * vehicle.lr / (speed * dt)
        beta = np.arcsin(np.clip(sin_beta, -1.0, 1.0))
        delta = np.arctan(np.tan(beta) / (vehicle.lr / (vehicle.lf + vehicle.lr)))
        delta = np.where(np.abs(sin_beta) > 1.0, np.copysign(np.inf, sin_beta), delta)
    return np.where(speed > STEERING_MIN_SPEED, delta, np.nan)


TIMING_FIELDS = ("decide_ms", "wall_s", "steps_per_s", "reset_ms")
"""SeedResult fields that are timings (excluded when comparing runs for determinism)."""


class EpisodeMetrics:
    """Accumulates a SeedResult step by step."""

    def __init__(
        self,
        seed: int,
        steps: int,
        snap: Snapshot,
        lane_lengths: np.ndarray,
        lane_centre_offset: np.ndarray,
        dt: float,
        ring_length: float,
        following_distance: float = np.inf,
        vehicle: VehicleParams | None = None,
    ) -> None:
        """``ring_length``: the centre line's length, to tell which of two vehicles in contact is behind; with
        ``vehicle``, the share of steps beyond its steering limits is measured."""
        self.dt = dt
        self.following_distance = following_distance
        self.regime_steps = np.zeros(len(REGIMES))
        self.regime_speed_sum = np.zeros(len(REGIMES))
        self.capped_counts = np.zeros(3)
        self.steering_replaced = 0
        self.result = SeedResult(seed, steps)
        self.lane_lengths = lane_lengths
        n = snap.n_cavs
        self.n = n
        self.prev_lane = snap.lane[:n].copy()
        self.prev_target = np.full(n, NO_LANE)
        self.change_step = np.full(n, -(10**9))
        self.change_from = np.full(n, NO_LANE)
        self.speed_sum = 0.0
        self.background_speed_sum = 0.0
        self.ring_length = ring_length
        self.has_background = snap.n_vehicles > snap.n_cavs
        self.vehicle = vehicle
        self.prev_heading = snap.heading[: snap.n_cavs].copy()
        self.prev_steering = np.full(snap.n_cavs, np.nan)
        """The steering recomputed at the last step (nan: unknown, e.g. after a re-spawn)."""
        self.beyond_counts = np.zeros(2)
        self.min_gap = np.inf
        self.lane_centre_offset = lane_centre_offset
        self.deviation: list[np.ndarray] = []
        self.targets: list[np.ndarray] = []
        self.lanes: list[np.ndarray] = []
        self.breaks: list[np.ndarray] = []
        """Per step: which CAVs were re-spawned after it (their life ends there)."""

    def update(
        self,
        step: int,
        snap: Snapshot,
        events: CollisionEvents,
        target_lane: np.ndarray,
        shield: ShieldReport | None = None,
    ) -> None:
        r, n = self.result, self.n
        target = np.asarray(target_lane, dtype=int)
        deviation = snap.offset[:n] - self.lane_centre_offset[target]
        self.deviation.append(deviation)
        front_gaps = same_lane_front_gaps(snap, self.lane_lengths)  # once per step: regimes and the minimum gap
        self._book_regimes(snap, deviation, shield, front_gaps)
        self.targets.append(target.copy())
        self.lanes.append(snap.lane[:n].copy())
        self.breaks.append(np.zeros(n, dtype=bool))
        r.cav_cav += len(events.cav_cav)
        r.cav_slow += len(events.cav_slow)
        self._book_steering(snap)
        for i, j in events.cav_slow:  # the slow vehicle is behind when the CAV is less than half a lap ahead of it
            r.slow_into_cav += int(np.mod(snap.s[i] - snap.s[j], self.ring_length) < 0.5 * self.ring_length)
        r.road_departures += len(events.road_departures)
        lane = snap.lane[:n]
        r.lane_changes += int(np.sum((lane != self.prev_lane) & (lane != NO_LANE) & (self.prev_lane != NO_LANE)))
        self.prev_lane = lane.copy()
        if n:
            self.speed_sum += float(snap.speed[:n].mean())
        if self.has_background:
            self.background_speed_sum += float(snap.speed[n:].mean())
        if len(front_gaps):
            self.min_gap = min(self.min_gap, float(front_gaps.min()))
        changed = (target_lane != self.prev_target) & (self.prev_target != NO_LANE)
        reverted = changed & (target_lane == self.change_from) & (step - self.change_step <= HESITATION_WINDOW)
        r.hesitations += int(reverted.sum())
        self.change_from = np.where(changed, self.prev_target, self.change_from)
        self.change_step = np.where(changed, step, self.change_step)
        self.prev_target = np.asarray(target_lane).copy()

    def _book_regimes(
        self, snap: Snapshot, deviation: np.ndarray, shield: ShieldReport | None, front_gaps: np.ndarray
    ) -> None:
        n = self.n
        if n == 0:
            return
        capped = np.zeros(n, dtype=bool)
        if shield is not None:
            rules = (shield.capped_by_safe_speed, shield.capped_by_lane_change_speed, shield.capped_by_edge_guard)
            capped = np.logical_or.reduce(rules)
            self.capped_counts += [rule.sum() for rule in rules]
            self.result.shield_vetoes += int(shield.vetoed.sum())
            self.steering_replaced += int(shield.steering_replaced.sum())
        following = front_gaps < self.following_distance
        # The first regime of REGIMES that applies; free road (the last) when none does.
        regime = np.select([np.abs(deviation) > CHANGING_TOLERANCE, capped, following], [0, 1, 2], default=3)
        self.regime_steps += np.bincount(regime, minlength=len(REGIMES))
        self.regime_speed_sum += np.bincount(regime, weights=snap.speed[:n], minlength=len(REGIMES))

    def _book_steering(self, snap: Snapshot) -> None:
        """Count the steps whose turn is beyond the vehicle's steering or steering-rate limit."""
        n, v = self.n, self.vehicle
        if v is None or n == 0:
            return
        heading = snap.heading[:n]
        delta = steering_from_poses(wrap_angle(heading - self.prev_heading), snap.speed[:n], v, self.dt)
        self.beyond_counts[0] += np.sum(np.abs(delta) > v.steer_max + STEERING_TOLERANCE)
        if v.steer_rate_limit is not None:
            rate_step = v.steer_rate_limit * self.dt + STEERING_TOLERANCE
            with np.errstate(invalid="ignore"):
                self.beyond_counts[1] += np.sum(np.abs(delta - self.prev_steering) > rate_step)
        self.prev_heading = heading.copy()
        self.prev_steering = delta  # nan where it could not be told: the next step's rate is not checked there

    def on_respawn(self, cav_indices: np.ndarray, snap: Snapshot) -> None:
        """A re-spawn is neither a lane change nor a lane decision, nor a turn."""
        self.prev_heading[cav_indices] = snap.heading[cav_indices]
        self.prev_steering[cav_indices] = np.nan
        self.result.respawns += len(cav_indices)
        if self.breaks:
            self.breaks[-1][cav_indices] = True
        self.prev_lane[cav_indices] = snap.lane[cav_indices]
        self.prev_target[cav_indices] = NO_LANE
        self.change_from[cav_indices] = NO_LANE

    def _tracking(self) -> tuple[float | None, float | None, float | None]:
        """Lane-reaching and lane-keeping figures over every CAV life segment with one target lane."""
        if not self.deviation or self.n == 0:
            return None, None, None
        dev, target, lane, breaks = (np.array(x) for x in (self.deviation, self.targets, self.lanes, self.breaks))
        settled: list[np.ndarray] = []
        reach_times: list[float] = []
        reached_in_time = attempts = 0
        steps = len(dev)
        for i in range(self.n):
            cut = np.flatnonzero(breaks[:-1, i] | (target[1:, i] != target[:-1, i])) + 1
            for a, b in zip(np.r_[0, cut], np.r_[cut, steps], strict=True):
                far = np.flatnonzero(np.abs(dev[a:b, i]) >= REACHED_TOLERANCE)
                reach = 0 if len(far) == 0 else far[-1] + 1  # first index from which the CAV stays close
                reached = reach < b - a
                if reached:
                    settled.append(dev[a + reach : b, i])
                if lane[a, i] != target[a, i]:  # a start on the other lane
                    t_reach = reach * self.dt
                    if reached:
                        reach_times.append(t_reach)
                    if reached or (b - a) * self.dt >= REACH_DEADLINE_S:
                        attempts += 1
                        reached_in_time += int(reached and t_reach <= REACH_DEADLINE_S)
        rms = float(np.sqrt(np.mean(np.concatenate(settled) ** 2))) if settled else None
        return (
            rms,
            (float(np.mean(reach_times)) if reach_times else None),
            (reached_in_time / attempts if attempts else None),
        )

    def finish(self, wall_s: float, decide_s: float, reset_s: float) -> SeedResult:
        r = self.result
        r.collisions = r.cav_cav + r.cav_slow + r.road_departures
        r.mean_speed = self.speed_sum / r.steps
        r.background_speed = self.background_speed_sum / r.steps if self.has_background else None
        r.min_gap = None if not np.isfinite(self.min_gap) else self.min_gap
        r.lateral_rms, r.lane_reach_s, r.reach_rate = self._tracking()
        r.wall_s = wall_s
        r.steps_per_s = r.steps / wall_s if wall_s > 0 else float("nan")
        r.decide_ms = 1e3 * decide_s / r.steps
        r.reset_ms = 1e3 * reset_s
        cav_steps = max(float(self.regime_steps.sum()), 1.0)
        r.regime_share = {name: float(k) / cav_steps for name, k in zip(REGIMES, self.regime_steps, strict=True)}
        r.regime_speed = {
            name: (float(v / k) if k else None)
            for name, k, v in zip(REGIMES, self.regime_steps, self.regime_speed_sum, strict=True)
        }
        r.shield_capped_by_safe_speed, r.shield_capped_by_lane_change_speed, r.shield_capped_by_edge_guard = (
            float(c / cav_steps) for c in self.capped_counts
        )
        r.shield_steering_replaced = float(self.steering_replaced / cav_steps)
        r.steering_beyond_limit, r.steering_rate_beyond_limit = (float(c / cav_steps) for c in self.beyond_counts)
        return r
