"""A folder of training seeds names its policies in seed order; anything else names one, or is one clear error."""

from __future__ import annotations

import pytest

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.learning.seeds import policy_files, seed_dir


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
