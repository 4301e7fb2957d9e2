"""`comocavs bench --quick` runs and writes a well-formed JSON (no timing thresholds here)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

pytestmark = pytest.mark.sumo  # every test here runs SUMO


@pytest.mark.long
def test_quick_bench_writes_well_formed_json(tmp_path):
    out = tmp_path / "bench.json"
    res = subprocess.run(
        [sys.executable, "-m", "comocavs_sumo.cli", "bench", "--quick", "--json", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    assert "ratio_core" in res.stdout and "scaling" in res.stdout
    data = json.loads(out.read_text())
    for key in (
        "bare_steps_per_s",
        "bare_steps_per_s_sumo_default_radius",
        "bare_steps_per_s_traci",
        "ratio_traci",
        "core_steps_per_s",
        "ratio_core",
        "ratio_expert_env",
        "ratio_gate_env",
        "reset_ms",
        "expert_env_sim_steps_per_s",
        "gate_env_sim_steps_per_s",
    ):
        assert isinstance(data[key], float) and math.isfinite(data[key]) and data[key] > 0, key
    low, high = data["ratio_core_range"]
    assert 0 < low <= data["ratio_core"] <= high  # the median of the pairs' ratios
    assert data["bare_steps_per_s"] == max(data["repeats_steps_per_s"]["bare"]) and data["core_steps_per_s"] == max(
        data["repeats_steps_per_s"]["core"]
    )
    for kind in ("expert", "gate"):
        assert set(data[f"{kind}_env_agent_steps_per_s"]) == {"in_process", "vec_1_workers", "vec_2_workers"}
        ms = data[f"{kind}_env_ms_per_step"]
        # SUMO's share is a part of the measured step: positive, and total = SUMO + project.
        assert 0 < ms["sumo"] < ms["total"] and math.isclose(ms["total"], ms["sumo"] + ms["project"])
        assert data[f"ratio_{kind}_env_sumo_only"] > data[f"ratio_{kind}_env"]
    # Driven by the shipped expert, the expert env runs the recorded drive.
    assert data["expert_env_trained_sim_steps_per_s"] > 0
    assert math.isclose(
        data["ratio_expert_env_trained"], data["expert_env_trained_sim_steps_per_s"] / data["bare_steps_per_s"]
    )
    # Training throughput with the shipped presets, against its environment alone (same config).
    for kind in ("expert", "gate"):
        rate, env = data[f"train_{kind}_transitions_per_s"], data[f"train_{kind}_env_transitions_per_s"]
        assert set(env) == {"in_process", "vec_2_workers"} and all(v > 0 for v in env.values())
        assert rate > 0 and math.isclose(data[f"ratio_train_{kind}"], rate / max(env.values()))
        assert 0 < data[f"train_{kind}_rollout_share"] < 1
    assert "ratio_train_expert" in res.stdout and "ratio_expert_env_trained" in res.stdout
    # The shipped expert always; the gate and monolithic policies once their checkpoints ship (None before).
    assert set(data["decide_ms"]) == {"expert", "cdgmp", "monolithic"} and data["decide_ms"]["expert"] > 0
    assert all(v is None or v > 0 for v in data["decide_ms"].values())
    assert set(data["decide_ms_under_load"]) == set(data["decide_ms"])
    assert all(v is None or v > 0 for v in data["decide_ms_under_load"].values())
    # Every controller's whole evaluation, against the bare loop of the same traffic measured in the same run.
    assert set(data["evaluation"]) == {"default", "busy"}
    busy = next(r for r in data["scaling"]["runs"] if (r["n_cavs"], r["n_slow"]) == (16, 8))
    assert data["evaluation"]["busy"]["bare_steps_per_s"] == busy["bare_steps_per_s"]
    assert data["evaluation"]["default"]["bare_steps_per_s"] == data["bare_steps_per_s"]
    for e in data["evaluation"].values():
        assert set(e["steps_per_s"]) == {"rule", "expert", "cdgmp", "monolithic", "sumo-lc2013"}
        for name, rate in e["steps_per_s"].items():
            assert rate > 0 and math.isclose(e["ratio_to_bare"][name], rate / e["bare_steps_per_s"]), name
    # The parts of a cdgmp step add up: the decision's parts within the decision, the decision within the step.
    from comocavs_sumo.evaluation.step_parts import CDGMP_STEP_PARTS

    assert set(data["cdgmp_step_ms"]) == {"default", "busy"}
    for parts in data["cdgmp_step_ms"].values():
        ms = parts["ms"]
        assert set(ms) == set(CDGMP_STEP_PARTS) and all(v > 0 for v in ms.values()), ms
        assert ms["decision"] + ms["cosim_step"] <= ms["whole_step"]
    assert "a cdgmp step, part by part" in res.stdout
    for kind in ("expert", "gate"):
        hosted = data["hosted_env_steps_per_s"][kind]
        assert hosted["in_process"] > 0 and math.isclose(hosted["ratio"], hosted["worker"] / hosted["in_process"])
    startup = data["evaluate_startup"]
    assert startup["runs"] == 3 and 0 < startup["beyond_simulation_s"] < startup["wall_s"]
    assert "evaluate's start-up" in res.stdout and "sumo-lc2013" in res.stdout
    runs = data["scaling"]["runs"]
    assert {(r["n_cavs"], r["n_slow"]) for r in runs} == {(c, s) for c in (2, 4, 8, 16) for s in (0, 3, 8)}
    assert data["scaling"]["growth"]["verdict"] in ("linear or better", "worse than linear")
    assert data["peak_rss_kib"]["worker"] > 0 and data["machine"]["cpus"] >= 1


def test_recorded_drive_replays_to_the_same_poses(make_cosim):
    # The bench's premise: the core, integrating the recorded commands from the same reset, drives exactly the
    # recorded poses.
    import numpy as np

    from comocavs_sumo.evaluation.bench import RecordedDrive

    sim = make_cosim()
    drive = RecordedDrive.record(sim, 80)
    sim.reset(sim.cfg.seed)
    n = sim.cfg.n_cavs
    for k in range(len(drive)):
        snap = sim.step(drive.speed[k], drive.steering[k]).snapshot
        np.testing.assert_array_equal(snap.xy[:n], drive.xy[k])
        np.testing.assert_array_equal(snap.heading[:n], drive.heading[k])
    assert np.abs(drive.xy[-1] - drive.xy[0]).max() > 0.5  # the CAVs did drive
