"""Imitation of a teacher driver inside CDGMP's own loop (DAgger): a warm start for the lane experts and the gate.

The teacher is the ``rule`` driver (:class:`~comocavs_sumo.control.rule.RuleController`): its lane decisions teach
the gate, its speed and steering towards each CAV's target lane teach that lane's expert. Each round runs episodes
of CDGMP's loop as it drives in evaluation (the gate's decision, the shield's lane check, the target lane's expert,
the shield's speed cap) on traffic drawn from the scenario suite's ranges, on scenario seeds no evaluation uses. In
the first round the teacher drives every CAV; in round r the learned parts drive each CAV with probability
1 - ``teacher_share_decay`` ** r (DAgger's mixture), so that they meet the states their own mistakes lead to, and
the teacher labels every state either visits. After each round the experts and the gate are fitted to all data so
far: each expert's Gaussian mean to the teacher's action (mean squared error), the gate's logits to the teacher's
lane (cross-entropy).

The result is a CDGMP variant in the layout the evaluation reads: ``<out>/expert_lane<L>/model.zip`` and
``<out>/gate_<backbone>_t<threshold>/model.zip``, whose metadata names those experts and the shield they were taught
with (``evaluate --controller cdgmp --checkpoint <out>/gate_.../model.zip``). Each policy can start a PPO run
(``train-gate --init``, ``train-expert --init``). Every round's data is kept (``<out>/data/round<r>.npz``), so a
stopped run continues with ``resume``.

With ``experts_dir`` the experts stay as they are (those of an earlier run, say) and only the gate is taught, driving
them; such a run keeps its data, log and summary in the gate's folder, so that gates of several backbones can be
taught beside one run's experts, as the PPO gates all drive the same experts.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from tqdm import tqdm

from comocavs_sumo.base.config import ScenarioConfig, check_count, from_dict, load_training_config
from comocavs_sumo.base.errors import ComocavsError, ConfigError, SimulationError
from comocavs_sumo.base.io import atomic_path, write_text_atomic
from comocavs_sumo.base.lanes import N_LANES, current_lanes
from comocavs_sumo.base.paths import DATA_ROOT, MAP_PATH, SUMO_NET_DIR, portable_path
from comocavs_sumo.base.workers import MAX_WORKERS, stop_workers, worker_pool
from comocavs_sumo.control.rule import RuleController, RuleDriverParams
from comocavs_sumo.control.shield import SafetyShield, ShieldParams
from comocavs_sumo.envs.actions import commands_to_action
from comocavs_sumo.envs.multi_agent import OBSERVATION_BOUND
from comocavs_sumo.envs.observations import (
    ExpertObservationBuilder,
    ExpertObservationParams,
    GateObservationBuilder,
    GateObservationParams,
)
from comocavs_sumo.geometry.track import RingTrack, load_track
from comocavs_sumo.learning.checkpoints import (
    EXPERT_KIND,
    GATE_KIND,
    check_metadata,
    expert_checkpoint,
    gate_checkpoint,
    load_policy,
    read_metadata,
    save_checkpoint,
)
from comocavs_sumo.learning.inference import deterministic_actions
from comocavs_sumo.learning.kinds import policy_kind
from comocavs_sumo.learning.policies import ExpertPolicy
from comocavs_sumo.learning.training import (
    MAX_EPOCHS,
    MAX_FRAMES,
    ExpertTrainingConfig,
    GateTrainingConfig,
    check_training_seed,
)
from comocavs_sumo.sim.cosim import CoSimulation
from comocavs_sumo.sim.placement import check_capacity
from comocavs_sumo.sim.snapshot import Snapshot

TEACHER = "rule"
LOG_FILE = "imitation_log.csv"
SUMMARY_FILE = "IMITATION.md"
DATA_DIR = "data"


def _check_range(name: str, value: tuple, low: float) -> None:
    if not low <= value[0] <= value[1]:
        raise ConfigError(f"{name} = {list(value)} is out of range; allowed: [low, high], {low} <= low <= high")


@dataclass(frozen=True)
class DrawnTraffic:
    """Each episode's traffic, drawn from these ranges (by default the scenario suite's)."""

    n_cavs: tuple[int, int] = (4, 16)
    n_slow: tuple[int, int] = (0, 8)
    slow_speed: tuple[float, float] = (0.1, 0.6)
    """Two speeds drawn from [low, high] (m/s) become the episode's slow.speed_min and speed_max."""

    def __post_init__(self) -> None:
        _check_range("traffic.n_cavs", self.n_cavs, 1)
        _check_range("traffic.n_slow", self.n_slow, 0)
        _check_range("traffic.slow_speed", self.slow_speed, 0.01)

    def draw(self, base: ScenarioConfig, rng: np.random.Generator) -> ScenarioConfig:
        """``base`` with one draw of the traffic."""
        low, high = sorted(float(v) for v in rng.uniform(self.slow_speed[0], self.slow_speed[1], 2))
        return base.replace(
            n_cavs=int(rng.integers(self.n_cavs[0], self.n_cavs[1] + 1)),
            n_slow=int(rng.integers(self.n_slow[0], self.n_slow[1] + 1)),
            slow=dataclasses.replace(base.slow, speed_min=low, speed_max=high),
        )


@dataclass(frozen=True)
class FitParams:
    """The supervised fit after each round (Adam over minibatches of the data so far)."""

    epochs: int = 8
    batch_size: int = 512
    lr: float = 1.0e-3

    def __post_init__(self) -> None:
        check_count("fit.epochs", self.epochs, 1, MAX_EPOCHS, "passes over the data after each round")
        check_count("fit.batch_size", self.batch_size, 1, MAX_FRAMES)
        if not self.lr > 0:
            raise ConfigError(f"fit.lr = {self.lr} is out of range; allowed: > 0")


MAX_ROUNDS, MAX_EPISODES_PER_ROUND = 100, 1000
"""Bounds that keep every episode's scenario seed its own (see :meth:`ImitationConfig.scenario_seed`)."""
MAX_EPISODE_STEPS = 100_000


@dataclass(frozen=True)
class ImitationConfig:
    """``training/configs/imitation.yaml``: the rounds, the traffic, the fit, the shield, and the training configs
    whose observation settings and networks the experts and the gate take."""

    seed: int = 0
    rounds: int = 4
    """DAgger rounds; round 0 is the teacher's driving alone."""
    episodes_per_round: int = 8
    episode_steps: int = 1000
    teacher_share_decay: float = 0.5
    """The teacher drives each CAV of a round-r episode with probability decay ** r."""
    scenario_seed_base: int = 1_000_000
    """Episode k of round r of training seed s runs scenario seed base + 100,000 s + 1,000 r + k: no evaluation seed."""
    n_workers: int = 2
    """Processes running episodes (one SUMO each)."""
    traffic: DrawnTraffic = field(default_factory=DrawnTraffic)
    fit: FitParams = field(default_factory=FitParams)
    shield: ShieldParams = field(default_factory=ShieldParams)
    """The shield CDGMP drives with while it learns, and (recorded in the gate) in evaluation."""
    teacher: RuleDriverParams = field(default_factory=RuleDriverParams)
    """The teacher's settings (the ``rule`` baseline's by default)."""
    expert_config: str = "training/configs/expert.yaml"
    """The experts' observation settings and networks (relative paths are from the repository root)."""
    expert_preset: str | None = "tuned_starts"
    gate_config: str = "training/configs/gate.yaml"
    gate_preset: str | None = "fast"
    backbone: str = "transformer"
    safety_threshold: float = 1.0
    """Recorded in the gate (its folder name, and the gate env's risky-lane reward should PPO go on from it)."""
    experts_dir: str | None = None
    """Lane experts to keep as they are (a folder with ``expert_lane0/`` and ``expert_lane1/``, relative paths from
    the repository root): only the gate is taught, driving them, and the run lives in the gate's own folder, so
    that several gates can be taught beside one run's experts; None: the experts are taught too."""

    def __post_init__(self) -> None:
        seeds_why = "episode k of round r runs scenario seed base + 100,000 seed + 1,000 r + k"
        check_count("rounds", self.rounds, 1, MAX_ROUNDS, seeds_why)
        check_count("episodes_per_round", self.episodes_per_round, 1, MAX_EPISODES_PER_ROUND, seeds_why)
        check_count("episode_steps", self.episode_steps, 1, MAX_EPISODE_STEPS, "a round's data is held in memory")
        check_count("n_workers", self.n_workers, 1, MAX_WORKERS, "one SUMO process each")
        check_training_seed(self.seed)
        if not 0.0 <= self.teacher_share_decay < 1.0:
            raise ConfigError(f"teacher_share_decay = {self.teacher_share_decay} is out of range; allowed: 0 <= d < 1")
        check_count("scenario_seed_base", self.scenario_seed_base, 0)
        if self.safety_threshold <= 0:
            raise ConfigError(f"safety_threshold = {self.safety_threshold} is out of range; allowed: > 0 m")

    def teacher_share(self, round_index: int) -> float:
        return self.teacher_share_decay**round_index

    def scenario_seed(self, round_index: int, episode: int) -> int:
        return self.scenario_seed_base + 100_000 * self.seed + 1_000 * round_index + episode

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def load_imitation_config(path: Path | None, preset: str | None = None, **overrides: Any) -> ImitationConfig:
    """The YAML (and one of its presets), then top-level ``overrides`` that are not None (e.g. ``seed``)."""
    cfg = load_training_config(ImitationConfig, path, preset)
    changes = {k: v for k, v in overrides.items() if v is not None}
    return from_dict(ImitationConfig, {**cfg.to_dict(), **changes}) if changes else cfg


def _data_path(relative: str) -> Path:
    path = Path(relative)
    return path if path.is_absolute() else DATA_ROOT / path


def expert_training_config(cfg: ImitationConfig, lane: int) -> ExpertTrainingConfig:
    """The lane-``lane`` expert's training config (what its metadata records and a PPO run from it would use)."""
    base = load_training_config(ExpertTrainingConfig, _data_path(cfg.expert_config), cfg.expert_preset)
    return dataclasses.replace(base, env=base.env.replace(lane=lane), seed=cfg.seed)


def fixed_experts(cfg: ImitationConfig) -> tuple[Path, ...] | None:
    """The checkpoints of the experts a gate-only run keeps (None: the run teaches its own); a folder without both
    lanes' experts is a ComocavsError."""
    if cfg.experts_dir is None:
        return None
    paths = tuple(expert_checkpoint(lane, _data_path(cfg.experts_dir)) for lane in range(N_LANES))
    size = expert_training_config(cfg, 0).env.observation.schema().size
    for lane, path in enumerate(paths):  # a missing, foreign or other-observation file: one line
        if not path.is_file():
            raise ComocavsError(
                f"experts {cfg.experts_dir} have no {path.parent.name}/{path.name}; allowed: a folder with "
                "expert_lane0/ and expert_lane1/ (what imitate or train-expert writes)"
            )
        check_metadata(path, read_metadata(path, EXPERT_KIND), EXPERT_KIND, size, lane)
    return paths


def gate_training_config(cfg: ImitationConfig, experts_dir: Path) -> GateTrainingConfig:
    """The gate's training config: the gate YAML's with this run's backbone, threshold, shield and experts."""
    base = load_training_config(GateTrainingConfig, _data_path(cfg.gate_config), cfg.gate_preset)
    env = dataclasses.replace(
        base.env,
        safety_threshold=cfg.safety_threshold,
        shield=cfg.shield,
        experts_dir=portable_path(experts_dir),
        experts_seed=None,
    )
    return dataclasses.replace(base, env=env, backbone=cfg.backbone, seed=cfg.seed)


# --------------------------------------------------------------------------------------------------- the episodes


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode of a round, as a worker process runs it (picklable)."""

    scenario: ScenarioConfig
    seed: int
    steps: int
    teacher_share: float
    shield: ShieldParams
    teacher: RuleDriverParams
    expert_observation: ExpertObservationParams
    gate_observation: GateObservationParams
    experts: tuple[Path, ...] | None
    """The learned experts, in lane order (None: the teacher drives every CAV)."""
    gate: Path | None
    net_dir: Path = SUMO_NET_DIR
    map_path: Path = MAP_PATH


@dataclass
class EpisodeData:
    """What one episode taught (every CAV, every step) and how it went."""

    gate_obs: np.ndarray
    gate_label: np.ndarray
    """The teacher's lane decision."""
    gate_current: np.ndarray
    """The target lane before the decision (what a decision changes)."""
    expert_obs: np.ndarray
    expert_lane: np.ndarray
    """Whose expert's data a row is: the CAV's target lane."""
    expert_action: np.ndarray
    """The teacher's (speed, steering) as the experts' action in [-1, 1]^2."""
    cav_steps: int
    collisions: int
    road_departures: int
    speed_sum: float


class ImitationLoop:
    """CDGMP's loop with the teacher beside it: every step, the teacher's lane decision and motion for every CAV (the
    labels), and the commands of whoever drives each CAV this episode (teacher or learner) through the shield."""

    def __init__(self, track: RingTrack, cfg: ScenarioConfig, spec: EpisodeSpec) -> None:
        self.cfg = cfg
        self.teacher = RuleController(track, cfg, params=spec.teacher)
        self.shield = SafetyShield(track, cfg, spec.shield)
        self.gate_observer = GateObservationBuilder(track, cfg, spec.gate_observation)
        self.expert_observer = ExpertObservationBuilder(track, cfg, spec.expert_observation)
        self.gate = (
            None
            if spec.gate is None
            else load_policy(
                spec.gate, GATE_KIND, self.gate_observer.size, schema=spec.gate_observation.schema().to_dict()
            )
        )
        self.experts = (
            None
            if spec.experts is None
            else [ExpertPolicy(path, lane, track, cfg) for lane, path in enumerate(spec.experts)]
        )
        rng = np.random.default_rng(spec.seed)
        self.taught = rng.random(cfg.n_cavs) < spec.teacher_share
        """The CAVs the teacher drives (the others: the learned parts, once there are any)."""
        if self.gate is None or self.experts is None:
            self.taught[:] = True
        self.target = np.zeros(cfg.n_cavs, dtype=int)
        self.rows: dict[str, list[np.ndarray]] = {name: [] for name in _ROW_FIELDS}

    def reset(self, snap: Snapshot) -> None:
        self.teacher.reset(snap)
        self.target = current_lanes(snap)

    def on_respawn(self, cavs: np.ndarray, snap: Snapshot) -> None:
        self.teacher.on_respawn(cavs, snap)
        self.target[cavs] = current_lanes(snap)[cavs]

    def act(self, snap: Snapshot) -> tuple[np.ndarray, np.ndarray]:
        current, teacher = self.target, self.teacher
        teacher.target_lane = current.copy()
        teacher_gaps = teacher.lane_gaps(snap)
        teacher.choose_lanes(snap, teacher_gaps)
        taught_lane = teacher.target_lane.copy()
        gate_obs = np.clip(self.gate_observer.build(snap, current), -OBSERVATION_BOUND, OBSERVATION_BOUND)
        chosen = taught_lane.copy()
        if self.gate is not None and not self.taught.all():
            learned = np.asarray(deterministic_actions(self.gate, gate_obs), dtype=int).reshape(-1)
            chosen = np.where(self.taught, taught_lane, learned)
        gaps = self.shield.gaps(snap, current) if self.shield.enabled else None
        target = self.shield.lanes(snap, gaps, current, chosen) if gaps is not None else chosen
        expert_obs = np.clip(self.expert_observer.build(snap, target), -OBSERVATION_BOUND, OBSERVATION_BOUND)
        teacher.target_lane = target.copy()
        taught_speed, taught_steering = teacher.motion(snap, teacher_gaps)
        speed, steering = taught_speed.copy(), taught_steering.copy()
        if self.experts is not None:
            for lane, expert in enumerate(self.experts):
                rows = np.flatnonzero((target == lane) & ~self.taught)
                if len(rows):
                    speed[rows], steering[rows] = expert.predict(expert_obs[rows])
        if gaps is not None:
            speed = self.shield.capped_speed(snap, gaps, target, speed, steering).speed
            steering = self.shield.steering(snap, speed, steering)
        # The teacher's hold: a change that was made holds; one it wanted that was not made may be tried again.
        teacher.hold = np.where(
            target != current, teacher.p.hold_steps, np.where(taught_lane != current, 0, teacher.hold)
        )
        for name, value in (
            ("gate_obs", gate_obs.astype(np.float32)),
            ("gate_label", taught_lane.astype(np.int8)),
            ("gate_current", current.astype(np.int8)),
            ("expert_obs", expert_obs.astype(np.float32)),
            ("expert_lane", target.astype(np.int8)),
            ("expert_action", commands_to_action(taught_speed, taught_steering, self.cfg.cav).astype(np.float32)),
        ):
            self.rows[name].append(value)
        self.target = target
        return speed, steering


_ROW_FIELDS = ("gate_obs", "gate_label", "gate_current", "expert_obs", "expert_lane", "expert_action")


def run_imitation_episode(spec: EpisodeSpec) -> EpisodeData:
    """One episode in this process (a worker's task): its data and how it went."""
    torch.set_num_threads(1)
    track = load_track(spec.map_path)
    cfg = spec.scenario
    collisions = departures = 0
    speed_sum = 0.0
    with CoSimulation(cfg, net_dir=spec.net_dir, map_path=spec.map_path, track=track) as sim:
        snap = sim.reset(spec.seed)
        loop = ImitationLoop(track, cfg, spec)
        loop.reset(snap)
        for _ in range(spec.steps):
            speed, steering = loop.act(snap)
            result = sim.step(speed, steering)
            snap, events = result.snapshot, result.events
            collisions += events.total
            departures += len(events.road_departures)
            speed_sum += float(snap.speed[: cfg.n_cavs].sum())
            respawned = events.involved_cavs()
            if len(respawned):
                snap = sim.respawn(respawned)
                loop.on_respawn(respawned, snap)
    rows = {name: np.concatenate(values) for name, values in loop.rows.items()}
    return EpisodeData(**rows, cav_steps=spec.steps * cfg.n_cavs, collisions=collisions,
                       road_departures=departures, speed_sum=speed_sum)  # fmt: skip


# ------------------------------------------------------------------------------------------------------ the fits


def new_policy_model(kind: str, training_cfg: Any, observation_size: int, seed: int) -> PPO:
    """An untrained SB3 PPO model with kind ``kind``'s network for ``training_cfg`` (as a PPO run would start it),
    set up without an environment the way SB3 loads a saved model."""
    action_space = gym.spaces.Discrete(N_LANES) if kind == GATE_KIND else gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    model = PPO(
        "MlpPolicy",
        env=None,
        policy_kwargs=policy_kind(kind).policy_kwargs(training_cfg),
        seed=seed,
        device="cpu",
        _init_setup_model=False,
    )
    model.observation_space = gym.spaces.Box(-OBSERVATION_BOUND, OBSERVATION_BOUND, (observation_size,), np.float32)
    model.action_space = action_space
    model.n_envs = 1
    model._setup_model()
    return model


def fit_policy(model: PPO, obs: np.ndarray, targets: np.ndarray, fit: FitParams, seed: int) -> float:
    """Fit the policy's action head to ``targets`` (lanes: cross-entropy on the logits; actions: squared error of
    the Gaussian's mean); returns the last epoch's mean loss. The value network is left as it is."""
    policy = model.policy
    discrete = isinstance(model.action_space, gym.spaces.Discrete)
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(targets, dtype=torch.long if discrete else torch.float32)
    loss_fn = torch.nn.functional.cross_entropy if discrete else torch.nn.functional.mse_loss
    optimizer = torch.optim.Adam(
        [p for name, p in policy.named_parameters() if not name.startswith(("value_net", "mlp_extractor.value_net"))],
        lr=fit.lr,
    )
    generator = torch.Generator().manual_seed(seed)
    policy.set_training_mode(True)
    last = float("nan")
    for _ in range(fit.epochs):
        order = torch.randperm(len(x), generator=generator)
        total, batches = 0.0, 0
        for start in range(0, len(x), fit.batch_size):
            idx = order[start : start + fit.batch_size]
            features = policy.pi_features_extractor(x[idx])
            out = policy.action_net(policy.mlp_extractor.forward_actor(features))
            loss = loss_fn(out, y[idx])
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
            optimizer.step()
            total, batches = total + loss.item(), batches + 1
        last = total / max(batches, 1)
    policy.set_training_mode(False)
    return last


# ----------------------------------------------------------------------------------------------------- the run


@dataclass(frozen=True)
class ImitationReport:
    out_dir: Path
    gate: Path
    experts: tuple[Path, ...]
    rows: list[dict[str, float]]
    wall_s: float


def _round_file(out: Path, r: int) -> Path:
    return out / DATA_DIR / f"round{r}.npz"


def _done_rounds(out: Path) -> int:
    """How many rounds' data a run in ``out`` has (0, 1, ... in order)."""
    r = 0
    while _round_file(out, r).is_file():
        r += 1
    return r


def _save_round(path: Path, data: dict[str, np.ndarray], row: dict[str, float]) -> None:
    """One round's data and how its driving went (``row``), atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **data, row=np.array(json.dumps(row)))


def _load_round(path: Path) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    with np.load(path) as z:
        return {name: z[name] for name in _ROW_FIELDS}, json.loads(str(z["row"]))


def _fitted(gate_path: Path, cfg: ImitationConfig) -> tuple[int, list[dict[str, float]]]:
    """The last round whose fit a run's gate holds (-1: none yet) and the log rows up to it; a run made with another
    config (see :func:`_comparable`) is refused."""
    if not gate_path.is_file():
        return -1, []
    recorded = read_metadata(gate_path, GATE_KIND).get("imitation", {})
    if _comparable(recorded.get("config", {})) != _comparable(_jsonable(cfg.to_dict())):
        raise ComocavsError(
            f"--resume: the run in {gate_path.parent.parent} was made with another imitation config; give the same "
            "config, or --out DIR"
        )
    return int(recorded.get("round", -1)), list(recorded.get("log", []))


def _comparable(config: dict[str, Any]) -> dict[str, Any]:
    """What a resumed run must share with the run it continues: all but the process count (it changes no number)
    and the number of rounds (more rounds continue a finished run; earlier rounds do not depend on it)."""
    return {k: v for k, v in config.items() if k not in ("n_workers", "rounds")}


def run_imitation(
    cfg: ImitationConfig,
    out_dir: Path,
    resume: bool = False,
    progress: bool = True,
    command: str = "",
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    say: Callable[[str], None] = print,
    overwrite: bool = False,
) -> ImitationReport:
    """Run (or continue, ``resume``) the rounds of the module docstring; writes the policies, the per-round log and
    summary. A run's folder is not reused unless ``resume`` or ``overwrite`` says so. Each round's data is saved
    before its fit and its policies after it, so a run stopped anywhere continues to the same numbers."""
    out = Path(out_dir)
    track = load_track(Path(map_path))
    rng = np.random.default_rng(cfg.seed)
    plans = [
        [cfg.traffic.draw(ScenarioConfig(), rng) for _ in range(cfg.episodes_per_round)] for _ in range(cfg.rounds)
    ]  # drawn up front: the same episodes whatever round a resumed run starts from
    for scenario in {s.n_cavs + s.n_slow: s for plan in plans for s in plan}.values():
        check_capacity(track, scenario)
    experts_cfg = [expert_training_config(cfg, lane) for lane in range(N_LANES)]
    kept = fixed_experts(cfg)
    gate_cfg = gate_training_config(cfg, out if kept is None else kept[0].parent.parent)
    if experts_cfg[0].env.observation != experts_cfg[1].env.observation:
        raise ConfigError("the two experts' observation settings differ")
    expert_size = experts_cfg[0].env.observation.schema().size
    gate_size = gate_cfg.env.observation.schema().size
    expert_paths = kept or tuple(expert_checkpoint(lane, out) for lane in range(N_LANES))
    gate_path = gate_checkpoint(cfg.backbone, cfg.safety_threshold, out)
    home = out if kept is None else gate_path.parent  # the run's data, log and summary
    collected = _done_rounds(home)
    if resume and collected == 0:
        raise ComocavsError(f"--resume: no round to continue from in {home / DATA_DIR}")
    if not resume and collected and not overwrite:
        raise ComocavsError(
            f"{home} holds an imitation run; pass --resume to continue it, --overwrite to start a new one, or --out DIR"
        )
    fitted, rows = _fitted(gate_path, cfg) if resume else (-1, [])
    if not resume:
        for r in range(collected):
            _round_file(home, r).unlink()
        collected = 0
    for path in (*expert_paths, gate_path):
        path.parent.mkdir(parents=True, exist_ok=True)
    taught_lanes = range(N_LANES) if kept is None else range(0)
    models = {
        **{
            lane: new_policy_model(EXPERT_KIND, experts_cfg[lane], expert_size, cfg.seed + lane)
            for lane in taught_lanes
        },
        GATE_KIND: new_policy_model(GATE_KIND, gate_cfg, gate_size, cfg.seed),
    }
    if fitted >= 0:
        for lane in taught_lanes:
            models[lane].policy.load_state_dict(PPO.load(expert_paths[lane], device="cpu").policy.state_dict())
        models[GATE_KIND].policy.load_state_dict(PPO.load(gate_path, device="cpu").policy.state_dict())
        say(f"imitation: continuing {home} after round {fitted} of {cfg.rounds}")
    t0 = time.perf_counter()
    data: dict[str, np.ndarray] | None = None
    with ExitStack() as stack:  # the episodes' processes: started at the first round run, kept for the others
        pool: ProcessPoolExecutor | None = None
        for r in range(cfg.rounds):
            if r < collected:
                new, row = _load_round(_round_file(home, r))
            else:
                specs = [
                    EpisodeSpec(
                        scenario=scenario,
                        seed=cfg.scenario_seed(r, k),
                        steps=cfg.episode_steps,
                        teacher_share=cfg.teacher_share(r),
                        shield=cfg.shield,
                        teacher=cfg.teacher,
                        expert_observation=experts_cfg[0].env.observation,
                        gate_observation=gate_cfg.env.observation,
                        experts=expert_paths if r > 0 else None,
                        gate=gate_path if r > 0 else None,
                        net_dir=Path(net_dir),
                        map_path=Path(map_path),
                    )
                    for k, scenario in enumerate(plans[r])
                ]
                if pool is None:
                    pool = stack.enter_context(worker_pool(min(cfg.n_workers, cfg.episodes_per_round)))
                episodes = _run_episodes(pool, specs, progress, f"imitation round {r + 1}/{cfg.rounds}")
                new = {name: np.concatenate([getattr(e, name) for e in episodes]) for name in _ROW_FIELDS}
                row = _round_row(r, cfg.teacher_share(r), episodes)
                _save_round(_round_file(home, r), new, row)
            data = new if data is None else {name: np.concatenate([data[name], new[name]]) for name in _ROW_FIELDS}
            if r <= fitted:
                continue
            row = {**row, **_fit_all(models, data, cfg)}
            rows.append(row)
            for lane in taught_lanes:
                meta = _metadata(EXPERT_KIND, experts_cfg[lane], expert_size, cfg, command, rows, {"lane": lane})
                save_checkpoint(models[lane], expert_paths[lane], meta)
            gate_meta = {"backbone": cfg.backbone, "safety_threshold": cfg.safety_threshold}
            save_checkpoint(
                models[GATE_KIND], gate_path, _metadata(GATE_KIND, gate_cfg, gate_size, cfg, command, rows, gate_meta)
            )  # the gate last: its round says which fit the run holds
            _write_log(home / LOG_FILE, rows)
            say(_row_line(row))
    wall = time.perf_counter() - t0
    write_text_atomic(home / SUMMARY_FILE, imitation_summary(cfg, rows, command, gate_path, wall))
    return ImitationReport(out, gate_path, expert_paths, rows, wall)


def _jsonable(value: Any) -> Any:
    """A config as its JSON metadata reads back (tuples as lists)."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def _run_episodes(pool: ProcessPoolExecutor, specs: list[EpisodeSpec], progress: bool, desc: str) -> list[EpisodeData]:
    """The episodes in ``pool``'s processes (a round's episodes start from their specs alone: which process ran the
    last round's does not matter), in order; a stop signal or an error ends them all."""
    results: dict[int, EpisodeData] = {}
    futures = {pool.submit(run_imitation_episode, spec): k for k, spec in enumerate(specs)}
    with tqdm(total=len(specs), desc=desc, unit="episode", disable=not progress, leave=False) as bar:
        try:
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.update(1)
        except BrokenProcessPool:
            raise SimulationError(
                "an imitation episode's process died (SUMO crashed or the process was killed); --resume "
                "continues from the last whole round"
            ) from None
        except BaseException:
            stop_workers(pool)
            raise
    return [results[k] for k in range(len(specs))]


def _round_row(r: int, share: float, episodes: list[EpisodeData]) -> dict[str, float]:
    cav_steps = sum(e.cav_steps for e in episodes)
    return {
        "round": r,
        "teacher_share": share,
        "episodes": len(episodes),
        "cav_steps": cav_steps,
        "collisions_per_1k": 1000.0 * sum(e.collisions for e in episodes) / cav_steps,
        "departures_per_1k": 1000.0 * sum(e.road_departures for e in episodes) / cav_steps,
        "mean_speed": sum(e.speed_sum for e in episodes) / cav_steps,
    }


def _fit_all(models: dict[Any, PPO], data: dict[str, np.ndarray], cfg: ImitationConfig) -> dict[str, float]:
    """Fit both experts and the gate to all data so far; the fits' losses and the gate's agreement with the
    teacher."""
    row: dict[str, float] = {"samples": len(data["gate_label"])}
    for lane in (lane for lane in range(N_LANES) if lane in models):  # none when the experts are kept as they are
        rows = data["expert_lane"] == lane
        row[f"expert{lane}_samples"] = int(rows.sum())
        row[f"expert{lane}_mse"] = fit_policy(
            models[lane], data["expert_obs"][rows], data["expert_action"][rows], cfg.fit, cfg.seed + lane
        )
    gate = models[GATE_KIND]
    row["gate_cross_entropy"] = fit_policy(gate, data["gate_obs"], data["gate_label"], cfg.fit, cfg.seed)
    predicted = np.asarray(deterministic_actions(gate.policy, data["gate_obs"])).reshape(-1)
    label, current = data["gate_label"], data["gate_current"]
    changes = label != current
    row["gate_agreement"] = float(np.mean(predicted == label))
    row["gate_changes_taught"] = int(changes.sum())
    row["gate_changes_recalled"] = float(np.mean(predicted[changes] == label[changes])) if changes.any() else 1.0
    return row


def _metadata(
    kind: str, training_cfg: Any, size: int, cfg: ImitationConfig, command: str, rows: list[dict], extra: dict
) -> dict[str, Any]:
    return {
        "kind": kind,
        **extra,
        "observation_size": size,
        "observation_schema": policy_kind(kind).schema(training_cfg),
        "config": training_cfg.to_dict(),
        "command": command,
        "seed": cfg.seed,
        "num_timesteps": 0,
        "imitation": {
            "teacher": TEACHER,
            "round": int(rows[-1]["round"]),
            "samples": int(rows[-1]["samples"]),
            "config": _jsonable(cfg.to_dict()),
            "log": rows,
        },
    }


LOG_FIELDS = (
    "round", "teacher_share", "episodes", "cav_steps", "collisions_per_1k", "departures_per_1k", "mean_speed",
    "samples", "expert0_samples", "expert0_mse", "expert1_samples", "expert1_mse", "gate_cross_entropy",
    "gate_agreement", "gate_changes_taught", "gate_changes_recalled",
)  # fmt: skip


def _write_log(path: Path, rows: list[dict[str, float]]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=LOG_FIELDS)  # a gate-only run's expert columns stay empty
        writer.writeheader()
        writer.writerows(rows)


def _expert_fit(row: dict[str, float]) -> str:
    return f"{row['expert0_mse']:.4f} / {row['expert1_mse']:.4f}" if "expert0_mse" in row else "kept"


def _row_line(row: dict[str, float]) -> str:
    return (
        f"round {int(row['round'])}: teacher share {row['teacher_share']:.2f}, {row['collisions_per_1k']:.2f} "
        f"collisions and {row['departures_per_1k']:.2f} departures per 1k CAV steps at {row['mean_speed']:.3f} m/s; "
        f"fitted on {int(row['samples'])} samples: expert MSE {_expert_fit(row)}, "
        f"gate agrees {row['gate_agreement']:.3f} (changes {row['gate_changes_recalled']:.2f})"
    )


def imitation_summary(cfg: ImitationConfig, rows: list[dict], command: str, gate: Path, wall_s: float) -> str:
    """The record that ships beside an imitation run's policies."""
    lines = [
        f"# CDGMP imitating the `{TEACHER}` driver (DAgger)",
        "",
        f"- command: `{command}`",
        f"- seed: {cfg.seed}; rounds: {cfg.rounds} x {cfg.episodes_per_round} episodes of {cfg.episode_steps} steps; "
        f"traffic: {list(cfg.traffic.n_cavs)} CAVs, {list(cfg.traffic.n_slow)} slow vehicles at "
        f"{list(cfg.traffic.slow_speed)} m/s",
        f"- wall time (this run): {wall_s:.0f} s; gate: `{gate.parent.name}/`; config: each `model.json` (key "
        "`imitation`); per-round log: `imitation_log.csv`",
        *(
            []
            if cfg.experts_dir is None
            else [f"- experts: kept as they are, `{cfg.experts_dir}` (only the gate taught)"]
        ),
        "",
        "| round | teacher share | collisions /1k CAV steps | departures /1k | mean speed (m/s) | samples | "
        "expert MSE (lane 0 / 1) | gate agreement | changes recalled |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {int(r['round'])} | {r['teacher_share']:.2f} | {r['collisions_per_1k']:.2f} | "
            f"{r['departures_per_1k']:.2f} | {r['mean_speed']:.3f} | {int(r['samples'])} | "
            f"{_expert_fit(r)} | {r['gate_agreement']:.3f} | "
            f"{r['gate_changes_recalled']:.2f} |"
        )
    lines += ["", "Each round's driving is the mixture of that round (the teacher's share above); the fit follows it."]
    return "\n".join(lines) + "\n"
