"""The learned controllers: one expert on every CAV, CDGMP (gate + experts) and the monolithic baseline.

Each loads its checkpoint by default from :mod:`comocavs_sumo.learning.checkpoints`' paths and
takes the environment settings (observation, shield) from the checkpoint's metadata, so that it
drives as it was trained.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import ClassVar

import numpy as np

from comocavs_sumo.base.config import ScenarioConfig, from_dict
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.lanes import current_lanes
from comocavs_sumo.control.base import Commands, Controller, ControllerOptions
from comocavs_sumo.control.shield import SafetyShield
from comocavs_sumo.envs.actions import action_to_commands
from comocavs_sumo.envs.gate_env import GateEnvConfig
from comocavs_sumo.envs.monolithic_env import MonolithicEnvConfig, shielded_speed
from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND
from comocavs_sumo.envs.observations import GateObservationBuilder, MonolithicObservationBuilder
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.learning.checkpoints import (
    GATE_KIND,
    MONOLITHIC_KIND,
    check_contract,
    expert_checkpoint,
    load_policy,
    monolithic_checkpoint,
    read_metadata,
)
from comocavs_sumo.learning.inference import deterministic_actions
from comocavs_sumo.learning.policies import ExpertDriver, ExpertPolicy
from comocavs_sumo.learning.stacks import named_stack, stack_gates
from comocavs_sumo.sim.snapshot import Snapshot


class ExpertController(Controller):
    """``expert --lane L [--checkpoint PATH]``: every CAV follows the lane-L expert."""

    name = "expert"
    accepts = frozenset({"lane", "checkpoint", "allow_mismatch"})
    scenario_defaults: ClassVar[dict[str, int]] = {"n_slow": 0}

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None) -> None:
        super().__init__(track, cfg, options)
        if self.options.lane is None:
            raise ComocavsError("controller 'expert' needs --lane 0 or --lane 1 (the expert's target lane)")
        lane = int(self.options.lane)
        path = self.options.checkpoint or expert_checkpoint(lane)
        self.policy = ExpertPolicy(Path(path), lane, track, cfg, self.options.allow_mismatch)
        self.contract_mismatches = [f"{Path(path).parent.name} {m}" for m in self.policy.contract_mismatches]
        self.target = np.full(cfg.n_cavs, lane, dtype=int)

    def reset(self, snapshot: Snapshot) -> None:
        pass

    def act(self, snapshot: Snapshot) -> Commands:
        speed, steering = self.policy.commands(snapshot, self.target)
        return Commands(speed=speed, steering=steering, target_lane=self.target.copy())


def _env_settings(path: Path, meta: dict, cls: type, what: str):
    """The env config recorded in a checkpoint's metadata (its scenario aside: the run's own applies)."""
    try:
        return from_dict(cls, {k: v for k, v in meta["config"]["env"].items() if k != "scenario"})
    except (KeyError, TypeError):
        raise ComocavsError(f"checkpoint metadata of {path} has no {what} env settings") from None


def _experts_word(folder: object, seed: int | None) -> str:
    return str(folder) if seed is None else f"{folder} seed {seed}"


def _word(value: object) -> str:
    """A setting as the YAML writes it (true/false for booleans, null for none)."""
    if value is None:
        return "null"
    return str(value).lower() if isinstance(value, bool) else str(value)


class CdgmpController(Controller):
    """``cdgmp [--backbone B] [--checkpoint PATH | --stack P]``: the gate picks every CAV's target lane at every
    step; that lane's expert drives. Without a checkpoint, the stack's gate runs (its first training seed's).

    The safety shield is on or off as the gate was trained (``env.shield`` in its metadata); ``--lane-check`` picks
    its lane-change rule, ``--announced-lanes`` whether it reads the CAVs' announced lanes, ``--edge-guard`` its edge
    guard's look-ahead, and ``--experts`` other lane experts (each recorded in the results).
    """

    name = "cdgmp"
    accepts = frozenset(
        {
            "backbone",
            "checkpoint",
            "stack",
            "allow_mismatch",
            "lane_check",
            "announced_lanes",
            "experts",
            "edge_guard",
        }
    )

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None) -> None:
        super().__init__(track, cfg, options)
        self.stack = named_stack(self.options.stack) if self.options.checkpoint is None else self.options.stack
        path = Path(self.options.checkpoint or stack_gates(self.stack, self.options.backbone)[0])
        meta = read_metadata(path, GATE_KIND)
        if self.options.backbone is not None and meta.get("backbone") != self.options.backbone:
            raise ComocavsError(
                f"checkpoint {path} is a {meta.get('backbone')!r} gate; --backbone asked for {self.options.backbone!r}"
            )
        allow = self.options.allow_mismatch
        gate_mismatches = check_contract(path, meta, cfg, allow)
        env_cfg = self._with_overrides(_env_settings(path, meta, GateEnvConfig, "gate"))
        self.gate_backbone = meta.get("backbone")
        self.observer = GateObservationBuilder(track, cfg, env_cfg.observation)
        self.gate = load_policy(path, GATE_KIND, self.observer.size, schema=env_cfg.observation.schema().to_dict())
        self.driver = ExpertDriver.for_gate(env_cfg, track, cfg, allow)
        self.contract_mismatches = [f"gate {m}" for m in gate_mismatches] + [
            f"expert_lane{e.lane} {m}" for e in self.driver.experts for m in e.contract_mismatches
        ]
        self.target_lane = np.zeros(cfg.n_cavs, dtype=int)

    def _with_overrides(self, env_cfg: GateEnvConfig) -> GateEnvConfig:
        """The gate's training settings with the options that change them (each recorded in ``overrides``)."""
        o = self.options
        requested: dict[str, object] = {}
        if o.lane_check is not None:
            requested["lane_change_check"] = o.lane_check
        if o.announced_lanes is not None:
            requested["announced_lanes"] = o.announced_lanes
        if o.edge_guard is not None:
            requested["edge_horizon"] = o.edge_guard or None  # 0 turns the guard off (null in the YAML)
        shield_changes = {name: value for name, value in requested.items() if value != getattr(env_cfg.shield, name)}
        for name, value in shield_changes.items():
            trained = getattr(env_cfg.shield, name)
            self.overrides.append(f"shield.{name} = {_word(value)} (trained with {_word(trained)})")
        if shield_changes:
            env_cfg = dataclasses.replace(env_cfg, shield=dataclasses.replace(env_cfg.shield, **shield_changes))
        if o.experts is not None and (
            Path(o.experts).resolve() != env_cfg.experts_path().resolve() or o.experts_seed != env_cfg.experts_seed
        ):
            given, trained = (
                _experts_word(o.experts, o.experts_seed),
                _experts_word(env_cfg.experts_dir, env_cfg.experts_seed),
            )
            self.overrides.append(f"experts_dir = {given} (trained with {trained})")
            env_cfg = dataclasses.replace(
                env_cfg, experts_dir=str(Path(o.experts).resolve()), experts_seed=o.experts_seed
            )
        return env_cfg

    @property
    def backbone(self) -> str | None:
        return self.gate_backbone

    def reset(self, snapshot: Snapshot) -> None:
        self.target_lane = current_lanes(snapshot)

    def on_respawn(self, cav_indices: np.ndarray, snapshot: Snapshot) -> None:
        self.target_lane[cav_indices] = current_lanes(snapshot)[cav_indices]

    def act(self, snapshot: Snapshot) -> Commands:
        obs = np.clip(self.observer.build(snapshot, self.target_lane), -OBSERVATION_BOUND, OBSERVATION_BOUND)
        decisions = deterministic_actions(self.gate, obs)
        self.target_lane, speed, steering = self.driver.drive(
            snapshot, self.target_lane, np.asarray(decisions, dtype=int).reshape(-1)
        )
        return Commands(
            speed=speed, steering=steering, target_lane=self.target_lane.copy(), shield=self.driver.last_report
        )


class MonolithicController(Controller):
    """``monolithic [--checkpoint PATH]``: no gate, no experts; the reported target lane is the lane a CAV is in.

    The shield's speed cap is on or off as the policy was trained (``env.shield`` in its metadata).
    """

    name = "monolithic"
    accepts = frozenset({"checkpoint", "allow_mismatch"})

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, options: ControllerOptions | None = None) -> None:
        super().__init__(track, cfg, options)
        path = Path(self.options.checkpoint or monolithic_checkpoint())
        meta = read_metadata(path, MONOLITHIC_KIND)
        self.contract_mismatches = [
            f"monolithic {m}" for m in check_contract(path, meta, cfg, self.options.allow_mismatch)
        ]
        env_cfg = _env_settings(path, meta, MonolithicEnvConfig, "monolithic")
        self.observer = MonolithicObservationBuilder(track, cfg, env_cfg.expert_observation, env_cfg.gate_observation)
        self.policy = load_policy(path, MONOLITHIC_KIND, self.observer.size, schema=env_cfg.schema().to_dict())
        self.shield = SafetyShield(track, cfg, env_cfg.shield)

    def reset(self, snapshot: Snapshot) -> None:
        pass

    def act(self, snapshot: Snapshot) -> Commands:
        obs = np.clip(self.observer.build(snapshot), -OBSERVATION_BOUND, OBSERVATION_BOUND)
        speed, steering = action_to_commands(deterministic_actions(self.policy, obs), self.cfg.cav)
        return Commands(
            speed=shielded_speed(self.shield, snapshot, speed, steering),
            steering=steering,
            target_lane=current_lanes(snapshot),
        )
