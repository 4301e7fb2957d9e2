"""The controller interface: one snapshot in, commands for all CAVs at once out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.snapshot import Snapshot
from comocavs_sumo.sim.sumo_net import NetFiles


@dataclass(frozen=True)
class Commands:
    """Per-CAV commands of one step (arrays of shape (n_cavs,))."""

    speed: np.ndarray
    """Speed command (m/s)."""
    steering: np.ndarray
    """Steering command (rad, + = left)."""
    target_lane: np.ndarray
    """Paper lane the CAV is heading for (0 left, 1 right)."""
    shield: ShieldReport | None = None
    """What the safety shield changed this step (controllers with a shield only)."""


@dataclass(frozen=True)
class ShieldReport:
    """Per CAV (arrays of shape (n_cavs,)): which of the shield's rules acted on this step's commands."""

    capped_by_safe_speed: np.ndarray
    """The safe speed behind a leader lowered the policy's speed."""
    capped_by_lane_change_speed: np.ndarray
    """The lane-change speed cap lowered it (while the CAV is away from its target lane's centre line)."""
    capped_by_edge_guard: np.ndarray
    """The edge guard lowered it (the box would otherwise cross a road edge soon)."""
    vetoed: np.ndarray
    """A gate decision to change the target lane was kept from taking effect."""
    steering_replaced: np.ndarray
    """The steering preview replaced the steering command (it would have taken the box off the road)."""


@dataclass(frozen=True)
class ControllerOptions:
    """Per-controller choices from the command line; each controller says which it accepts."""

    backbone: str | None = None
    """Gate feature extractor (learned controllers)."""
    checkpoint: Path | None = None
    """Policy file or directory (learned controllers)."""
    stack: str | None = None
    """CDGMP's shipped stack (``comocavs_sumo.learning.stacks``): the gates that run without ``checkpoint``, and
    the name recorded in the results; None: the default stack."""
    lane: int | None = None
    """Target lane of a single expert."""
    allow_mismatch: bool = False
    """Run a learned policy outside the time step and vehicle it was trained for (marked in the results)."""
    lane_check: str | None = None
    """The shield's lane-change rule for CDGMP (``ShieldParams.lane_change_check``) instead of the one the gate was
    trained with (marked in the results)."""
    announced_lanes: bool | None = None
    """Whether CDGMP's shield reads the CAVs' announced target lanes (``ShieldParams.announced_lanes``), instead of
    what the gate was trained with (marked in the results)."""
    experts: Path | None = None
    """The lane experts' folder CDGMP drives with, instead of the gate's training experts (marked in the results)."""
    experts_seed: int | None = None
    """Which training seed's experts of ``experts`` drive, when its lane folders are folders of seeds (set by
    :func:`comocavs_sumo.learning.seeds.policy_variants`, one variant's policy per seed)."""
    edge_guard: float | None = None
    """The look-ahead (s) of CDGMP's edge guard (``ShieldParams.edge_horizon``), 0 for none, instead of what the gate
    was trained with (marked in the results)."""
    teacher_preset: str | None = None
    """The imitation preset whose teacher ``rule-teacher`` is (``training/configs/imitation.yaml``)."""

    def given(self) -> list[str]:
        names = [
            name
            for name in (
                "backbone",
                "checkpoint",
                "stack",
                "lane",
                "lane_check",
                "announced_lanes",
                "experts",
                "edge_guard",
                "teacher_preset",
            )
            if getattr(self, name) is not None
        ]
        return names + (["allow_mismatch"] if self.allow_mismatch else [])


class Controller(ABC):
    """Drives every CAV of a co-simulation; subclasses hold per-episode state (e.g. lane decisions).

    A subclass outside the package runs by ``--controller module:Class``, or by a name its package registers as an
    entry point (:mod:`comocavs_sumo.evaluation.registry`); the project's own are in ``registry.CONTROLLERS``. The
    runner calls :meth:`reset` at the start of a run, :meth:`act` every step (its commands clipped to the vehicle's
    limits and moved by the bicycle model) and :meth:`on_respawn` after a CAV that collided is put back.
    """

    name: str = "controller"
    accepts: frozenset[str] = frozenset()
    """Which ControllerOptions fields this controller uses; giving any other is an error."""
    sumo_lane_change_model: str | None = None
    """When set ("LC2013" or "SL2015"), SUMO itself drives the CAVs and :meth:`act` only reports."""
    stack: str | None = None
    """The shipped stack a learned controller runs with (CDGMP's: ``comocavs_sumo.learning.stacks``), recorded in
    the results; None for the others."""
    scenario_defaults: ClassVar[dict[str, int]] = {}
    """Scenario values this controller is evaluated with unless the user sets them (e.g. experts: no slow vehicles)."""

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None) -> None:
        self.track = track
        self.cfg = cfg
        self.options = options or ControllerOptions()
        self.contract_mismatches: list[str] = []
        """Where a learned policy's training contract (time step, vehicle) differs from this run (allowed by
        ``--allow-mismatch``); empty otherwise."""
        self.overrides: list[str] = []
        """Settings of this run that differ from what a learned controller was trained with (e.g. the shield's
        lane-change rule), recorded in the results."""

    @abstractmethod
    def reset(self, snapshot: Snapshot) -> None:
        """Start a new episode from ``snapshot``."""

    @abstractmethod
    def act(self, snapshot: Snapshot) -> Commands:
        """Commands for all CAVs in ``snapshot`` at once."""

    def on_respawn(self, cav_indices: np.ndarray, snapshot: Snapshot) -> None:  # noqa: B027 (optional hook)
        """Forget per-CAV state of re-spawned CAVs (default: nothing to forget)."""

    @property
    def backbone(self) -> str | None:
        return self.options.backbone

    def use_net(self, files: NetFiles) -> None:  # noqa: B027 (optional hook)
        """The SUMO net the co-simulation runs on, told before the first episode (a controller that runs a SUMO of its
        own needs it; default: nothing to do)."""

    def close(self) -> None:  # noqa: B027 (optional hook)
        """Release what the controller holds beyond an episode, e.g. a SUMO of its own (default: nothing)."""

    def simulation_config(self, cfg: ScenarioConfig) -> ScenarioConfig:
        """The scenario the simulation runs with: ``cfg`` (a baseline with settings of its own changes them)."""
        return cfg
