"""A folder of training seeds names its policies in seed order; anything else names one, or is one clear error."""

from __future__ import annotations

from pathlib import Path

import pytest

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.learning.seeds import expert_seeds, policy_files, policy_variants, seed_dir, variant_paths


def test_policy_files_of_files_run_folders_and_folders_of_seeds(tmp_path):
    for seed in (10, 2, 0):
        (seed_dir(tmp_path / "variant", seed)).mkdir(parents=True)
        (seed_dir(tmp_path / "variant", seed) / "model.zip").write_bytes(b"zip")
    (tmp_path / "variant" / "seed7").mkdir()  # no policy in it (a training that did not finish): not a run
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.zip").write_bytes(b"zip")
    assert policy_files([tmp_path / "variant"]) == [tmp_path / "variant" / f"seed{s}" / "model.zip" for s in (0, 2, 10)]
    assert policy_files([run]) == [run / "model.zip"]
    assert policy_files([run / "model.zip", tmp_path / "variant" / "seed2"]) == [
        run / "model.zip",
        tmp_path / "variant" / "seed2" / "model.zip",
    ]
    with pytest.raises(ComocavsError, match="names a policy twice"):
        policy_files([run, run / "model.zip"])
    with pytest.raises(ComocavsError, match=r"no policy at .*nowhere: allowed: a model.zip, a folder with one"):
        policy_files([tmp_path / "nowhere"])


def _policies(folder, seeds):
    for seed in seeds:
        seed_dir(folder, seed).mkdir(parents=True)
        (seed_dir(folder, seed) / "model.zip").write_bytes(b"zip")


def test_experts_of_several_seeds_are_one_variant_and_pair_with_gate_seeds(tmp_path):
    experts = tmp_path / "experts"
    for lane in (0, 1):
        _policies(experts / f"expert_lane{lane}", (0, 1, 2))
    assert expert_seeds(experts) == [0, 1, 2]
    assert expert_seeds(tmp_path / "training") == []  # lane folders with one expert each (or none): no seeds
    base = ControllerOptions(experts=experts, lane_check="safe_speed")
    one_gate = policy_variants(base, None)
    expected = [(None, seed, "safe_speed") for seed in (0, 1, 2)]
    assert [(v.checkpoint, v.experts_seed, v.lane_check) for v in one_gate] == expected
    _policies(tmp_path / "gates", (0, 1, 2))
    paired = policy_variants(base, [tmp_path / "gates"])
    assert [(v.checkpoint.parent.name, v.experts_seed) for v in paired] == [("seed0", 0), ("seed1", 1), ("seed2", 2)]
    _policies(tmp_path / "other_gates", (0, 5))
    with pytest.raises(ComocavsError, match=r"gates of training seeds 0 5 and --experts .* experts of seeds 0 1 2"):
        policy_variants(base, [tmp_path / "other_gates"])
    assert [v.checkpoint for v in policy_variants(ControllerOptions(), [tmp_path / "other_gates"])] == [
        tmp_path / "other_gates" / "seed0" / "model.zip",
        tmp_path / "other_gates" / "seed5" / "model.zip",
    ]
    (seed_dir(experts / "expert_lane1", 2) / "model.zip").unlink()  # lane 1's seed 2 did not finish
    with pytest.raises(ComocavsError, match=r"other training seeds per lane \(expert_lane0: 0 1 2, expert_lane1: 0 1"):
        expert_seeds(experts)


def test_a_variant_is_one_folder_of_seeds_or_one_run_folder_per_seed_folder(tmp_path):
    gate = "gate_transformer_t1"
    _policies(tmp_path / "trained" / gate, (0, 1))  # train-gate --seeds: gate_<b>_t1/seed<S>/
    assert variant_paths(tmp_path / "trained", gate) == [tmp_path / "trained" / gate]
    for seed in (10, 2, 0):  # imitate --seeds: seed<S>/gate_<b>_t1/, beside that seed's experts
        (tmp_path / "taught" / f"seed{seed}" / gate).mkdir(parents=True)
        (tmp_path / "taught" / f"seed{seed}" / gate / "model.zip").write_bytes(b"zip")
    (tmp_path / "taught" / "seed7" / gate).mkdir(parents=True)  # a run that did not finish: not a policy
    assert variant_paths(tmp_path / "taught", gate) == [tmp_path / "taught" / f"seed{s}" / gate for s in (0, 2, 10)]
    assert [f.parent.parent.name for f in policy_files(variant_paths(tmp_path / "taught", gate))] == [
        "seed0",
        "seed2",
        "seed10",
    ]
    with pytest.raises(ComocavsError, match=r"no gate_lstm_t1 in .*taught: allowed: .*gate_lstm_t1/ \(a run folder"):
        variant_paths(tmp_path / "taught", "gate_lstm_t1")


def test_a_sweep_group_of_several_seeds_writes_the_folder_of_seeds_the_evaluation_reads(tmp_path):
    from comocavs_sumo.learning.sweep import load_grid  # no Ray started: the grid is only read

    grid = tmp_path / "g.yaml"
    group = "{kind: gate, backbones: [mlp], safety_thresholds: [2], preset: paper, seeds: [2, 0]}"
    grid.write_text(f"trials:\n  - {group}\n")
    trials = load_grid(grid, tmp_path / "out").trials
    assert [t.name for t in trials] == ["paper_mlp_t2_s2", "paper_mlp_t2_s0"]
    assert [t.out_dir for t in trials] == [str(seed_dir(tmp_path / "out" / "paper_mlp_t2", s)) for s in (2, 0)]
    for trial in trials:
        Path(trial.out_dir).mkdir(parents=True)
        (Path(trial.out_dir) / "model.zip").write_bytes(b"")
    folder = tmp_path / "out" / "paper_mlp_t2"
    assert policy_files([folder]) == [seed_dir(folder, s) / "model.zip" for s in (0, 2)]  # one variant, by seed
