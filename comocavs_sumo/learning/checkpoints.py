"""Policy checkpoints: an SB3 ``.zip`` plus a ``.json`` beside it that says what the policy is.

The JSON records the project version, the kind of policy ("expert", ...), its lane, the
observation schema, the configs and the zip's SHA-256; loading checks them, so a checkpoint of the wrong kind or
observation size, or a zip altered or replaced after it was saved, is a clear error instead of a policy that silently
runs. Both files are written atomically, the zip first, so a JSON always describes a complete zip.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import math
import pickle
import random
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.save_util import load_from_zip_file

from comocavs_sumo import __version__
from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import atomic_path, write_json_atomic, write_text_atomic
from comocavs_sumo.base.paths import CHECKPOINT_DIR
from comocavs_sumo.learning.inference import prepare_for_inference
from comocavs_sumo.learning.seeds import GATE_FAMILY, MODEL_FILE, expert_dir, gate_dir, seed_dir

CHECKPOINT_SUFFIX = ".zip"
LATEST_FILE = "latest.zip"
"""The periodic checkpoint of runs written before ``LATEST`` (still read)."""
LATEST_POINTER = "LATEST"
"""Names the newest whole periodic checkpoint in a run's ``checkpoints/`` folder."""
"""Periodic checkpoint inside ``<out>/checkpoints/``; ``--resume`` continues from it."""
MONOLITHIC_DIR = "monolithic"
EXPERT_KIND, GATE_KIND, MONOLITHIC_KIND = "expert", "gate", "monolithic"
"""The ``kind`` a checkpoint's metadata records (and the keys of :data:`comocavs_sumo.learning.kinds.POLICY_KINDS`)."""

HASH_KEY = "sha256"
"""The metadata key of the zip's SHA-256 (hex): recorded at save, checked at every load. Checkpoints written before it
was recorded have none and load unchecked."""


def expert_checkpoint(lane: int, root: Path = CHECKPOINT_DIR, seed: int | None = None) -> Path:
    """The lane-``lane`` expert of the experts folder ``root``; with ``seed``, that training seed's of its folder of
    seeds (``expert_lane<L>/seed<S>/``, what ``train-expert --seeds`` writes)."""
    lane_dir = Path(root) / expert_dir(lane)
    return (lane_dir if seed is None else seed_dir(lane_dir, seed)) / MODEL_FILE


def gate_checkpoint(
    backbone: str, safety_threshold: float, root: Path = CHECKPOINT_DIR, family: str = GATE_FAMILY
) -> Path:
    return Path(root) / gate_dir(backbone, safety_threshold, family) / MODEL_FILE


def monolithic_checkpoint(root: Path = CHECKPOINT_DIR) -> Path:
    return Path(root) / MONOLITHIC_DIR / MODEL_FILE


def latest_checkpoint(out_dir: Path) -> Path:
    """The newest whole periodic checkpoint (its .zip) of a training run in ``out_dir``: the one ``checkpoints/LATEST``
    names (see :func:`save_latest_checkpoint`), else ``checkpoints/latest.zip`` (runs before that file). It may not
    exist: no checkpoint yet."""
    folder = Path(out_dir) / "checkpoints"
    pointer = folder / LATEST_POINTER
    if pointer.is_file():
        return folder / f"{pointer.read_text().strip()}.zip"
    return folder / LATEST_FILE


def save_latest_checkpoint(model: Any, out_dir: Path, metadata: dict[str, Any]) -> Path:
    """A periodic checkpoint that a kill at any moment cannot tear: its three files are written first, under new
    names (``step<N>.zip``, ``.rng.pt``, ``.json``), then ``LATEST`` is pointed at them (atomically), then the older
    checkpoint's files are removed. Until the pointer moves, the previous checkpoint stays whole and current."""
    folder = Path(out_dir) / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"step{int(model.num_timesteps)}"
    path = folder / f"{stem}.zip"
    save_checkpoint(model, path, metadata)
    write_text_atomic(folder / LATEST_POINTER, stem + "\n")
    for old in folder.iterdir():
        if old.name != LATEST_POINTER and not old.name.startswith(f"{stem}."):
            old.unlink()
    return path


MOVED_MODULES = {"comocavs_sumo.backbones": "comocavs_sumo.learning.backbones"}
"""Modules named inside checkpoints written before the layered package (the gates' pickled
``policy_kwargs`` name their feature extractor's class), and where those classes live now."""


def metadata_path(model_path: Path) -> Path:
    return Path(model_path).with_suffix(".json")


def rng_path(model_path: Path) -> Path:
    return Path(model_path).with_suffix(".rng.pt")


def save_checkpoint(model: Any, path: Path, metadata: dict[str, Any]) -> None:
    """Save an SB3 model to ``path`` (.zip), the RNG states (.rng.pt) and its metadata (.json), each atomically.

    The zip holds the policy, the optimizer state, the step counter and the schedule's progress.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        model.save(tmp)
    with atomic_path(rng_path(path)) as tmp:
        torch.save(rng_states(), tmp)
    write_json_atomic(metadata_path(path), {"version": __version__, **metadata, HASH_KEY: file_sha256(path)})


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, in hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def rng_states() -> dict[str, Any]:
    """The process's torch, numpy and Python RNG states (what a checkpoint saves and a resume restores)."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def set_rng_states(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def restore_rng_state(model_path: Path) -> bool:
    """Restore the RNG states saved beside a checkpoint (when present); returns whether it did."""
    path = rng_path(model_path)
    if not path.is_file():
        return False
    try:
        set_rng_states(torch.load(path, weights_only=False))
    except Exception as exc:  # a damaged file must not stop a resume; say so
        raise ComocavsError(
            f"RNG state {path} cannot be read ({type(exc).__name__}: {exc}); delete it to resume without it"
        ) from None
    return True


def read_metadata(path: Path, kind: str | None = None) -> dict[str, Any]:
    """The metadata of checkpoint ``path``; missing, unreadable or foreign files (or another ``kind``) are
    ComocavsErrors."""
    path = Path(path)
    if path.is_dir():
        raise ComocavsError(f"checkpoint {path} is a directory; give the policy's .zip file")
    if not path.is_file():
        raise ComocavsError(f"checkpoint not found: {path}")
    if not zipfile.is_zipfile(path):
        raise ComocavsError(f"checkpoint {path} is not a valid SB3 .zip (truncated or corrupt)")
    meta = metadata_path(path)
    if not meta.is_file():
        raise ComocavsError(
            f"checkpoint {path} has no metadata file {meta.name} beside it; was it written by comocavs?"
        )
    try:
        data = json.loads(meta.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ComocavsError(f"checkpoint metadata {meta} cannot be read: {exc}") from None
    if not isinstance(data, dict) or "kind" not in data:
        raise ComocavsError(f"checkpoint metadata {meta} is not comocavs metadata (no 'kind')")
    recorded = data.get(HASH_KEY)
    if recorded is not None and recorded != file_sha256(path):
        raise ComocavsError(
            f"checkpoint {path} does not match its metadata {meta.name}: the zip's SHA-256 differs from the one "
            "recorded when it was saved (the zip was altered or replaced since)"
        )
    if kind is not None:
        _check_kind(path, data, kind)
    return data


def _check_kind(path: Path, data: dict[str, Any], kind: str) -> None:
    if data.get("kind") != kind:
        raise ComocavsError(f"checkpoint {path} holds a {data.get('kind')!r} policy; expected a {kind!r} policy")


def check_metadata(
    path: Path,
    data: dict[str, Any],
    kind: str,
    observation_size: int,
    lane: int | None = None,
    schema: dict[str, int] | None = None,
) -> None:
    """Raise unless the checkpoint is a ``kind`` policy for this observation size, schema (and lane)."""
    written_by = str(data.get("version", "0"))
    if _version_tuple(written_by) > _version_tuple(__version__):
        raise ComocavsError(
            f"checkpoint {path} was written by comocavs {written_by}, newer than this comocavs {__version__}; upgrade "
            "to load it"
        )
    _check_kind(path, data, kind)
    if data.get("observation_size") != observation_size:
        raise ComocavsError(
            f"checkpoint {path} expects observations of size {data.get('observation_size')}; this environment's are "
            f"{observation_size} "
            "(observation settings differ)"
        )
    if lane is not None and data.get("lane") != lane:
        raise ComocavsError(f"checkpoint {path} is the lane-{data.get('lane')} expert; expected lane {lane}")
    if schema is not None and data.get("observation_schema") != schema:
        raise ComocavsError(
            f"checkpoint {path} has observation fields {data.get('observation_schema')}; this environment's are "
            f"{schema}"
        )


CONTRACT_KEYS = ("dt", "cav")
"""The scenario keys a policy is trained for, and refused outside of: its time step and its vehicle (dimensions,
limits). Traffic (vehicle counts, slow vehicles, spawning) is not part of it: generalising over traffic is the aim."""


def contract_mismatches(path: Path, data: dict[str, Any], cfg: ScenarioConfig) -> list[str]:
    """Each contract value (:data:`CONTRACT_KEYS`) where the run's scenario differs from the policy's training
    scenario, as ``"key: trained T, this run R"``."""
    try:
        trained = data["config"]["env"]["scenario"]
    except (KeyError, TypeError):
        raise ComocavsError(f"checkpoint metadata of {path} has no training scenario (env.scenario)") from None
    flat_trained = _flatten({k: trained.get(k) for k in CONTRACT_KEYS})
    flat_run = _flatten({k: getattr(cfg, k) if k == "dt" else asdict(getattr(cfg, k)) for k in CONTRACT_KEYS})
    return [
        f"{key}: trained {flat_trained.get(key)!r}, this run {value!r}"
        for key, value in flat_run.items()
        if not _same(flat_trained.get(key), value)
    ]


def check_contract(path: Path, data: dict[str, Any], cfg: ScenarioConfig, allow_mismatch: bool = False) -> list[str]:
    """:func:`contract_mismatches`; raise on any unless ``allow_mismatch`` (then return them, for the report)."""
    mismatches = contract_mismatches(path, data, cfg)
    if mismatches and not allow_mismatch:
        raise ComocavsError(
            f"checkpoint {path} was trained for another time step or vehicle ({'; '.join(mismatches)}); "
            "--allow-mismatch runs it anyway"
        )
    return mismatches


def _flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _same(trained: Any, run: Any) -> bool:
    if isinstance(trained, (int, float)) and isinstance(run, (int, float)):
        return math.isclose(float(trained), float(run), rel_tol=1e-9, abs_tol=1e-12)
    return trained == run


def _version_tuple(version: str) -> tuple[int, ...]:
    parts = []
    for piece in version.split("."):
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


class _MovedModulesUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        return super().find_class(MOVED_MODULES.get(module, module), name)


def moved_objects(path: Path) -> dict[str, Any]:
    """SB3 ``custom_objects`` for a checkpoint whose pickled ``policy_kwargs`` name a module in MOVED_MODULES (else
    empty).

    SB3 stores ``policy_kwargs`` with cloudpickle, which names classes by module path; read with
    the moved paths, old checkpoints load unchanged.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return {}  # PPO.load reports a damaged file itself
    serialized = (data.get("policy_kwargs") or {}).get(":serialized:")
    if not serialized:
        return {}
    raw = base64.b64decode(serialized)
    if not any(old.encode() in raw for old in MOVED_MODULES):
        return {}
    return {"policy_kwargs": _MovedModulesUnpickler(io.BytesIO(raw)).load()}


def load_model(path: Path, env: Any = None, algorithm: type[PPO] = PPO, **kwargs: Any) -> PPO:
    """``algorithm.load`` (SB3 PPO or a subclass) on the CPU, old module paths mapped (see :func:`moved_objects`)."""
    return algorithm.load(path, env=env, device="cpu", custom_objects=moved_objects(path), **kwargs)


def _no_optimizer(*_args: Any, **_kwargs: Any) -> None:
    """What an inference policy gets for an optimizer: none (building torch's Adam imports torch._dynamo, 2-3 s)."""
    return None


def load_policy(
    path: Path, kind: str, observation_size: int, lane: int | None = None, schema: dict[str, int] | None = None
) -> ActorCriticPolicy:
    """A checked SB3 policy (its class and its weights) for inference on the CPU, in eval mode, for
    :func:`~comocavs_sumo.learning.inference.deterministic_actions`; the metadata checked as :func:`read_metadata` and
    :func:`check_metadata` do (the zip's hash; kind, observation size, lane and fields).

    Only the policy is built, as SB3's ``PPO.load`` builds it (the saved class, spaces and ``policy_kwargs``), not the
    algorithm around it (optimizer, rollout buffer, learning-rate schedule): loading a gate took 0.3 s that way, most
    of it for objects nobody used, or an orthogonal initialisation of weights that are then replaced. Unlike
    ``PPO.load``, loading draws nothing from and seeds none of the global random generators (the weights'
    initialisation runs on a forked torch generator).
    """
    data = read_metadata(path)
    check_metadata(path, data, kind, observation_size, lane, schema)
    try:
        saved, params, _ = load_from_zip_file(path, device="cpu", custom_objects=moved_objects(path))
        policy_kwargs = {k: v for k, v in saved["policy_kwargs"].items() if k != "device"}
        policy_kwargs["optimizer_class"] = _no_optimizer
        policy_kwargs["ortho_init"] = False  # torch's quick default initialisation: every weight is replaced below
        with torch.random.fork_rng(devices=[]):
            policy = saved["policy_class"](
                saved["observation_space"],
                saved["action_space"],
                lambda _progress: 0.0,
                use_sde=saved.get("use_sde", False),
                **policy_kwargs,
            )
        policy.load_state_dict(params["policy"])
    except Exception as exc:  # a damaged zip raises many types
        raise ComocavsError(f"checkpoint {path} cannot be loaded: {type(exc).__name__}: {exc}") from None
    if policy.observation_space.shape != (observation_size,):
        raise ComocavsError(
            f"checkpoint {path} has observation shape {policy.observation_space.shape}; expected ({observation_size},)"
        )
    prepare_for_inference(policy)
    return policy
