"""The LC2013 search (comocavs tune-lc2013, real SUMO and Optuna) and the sumo-lc2013-tuned baseline it feeds."""

from __future__ import annotations

import json
import subprocess
import sys

import libsumo
import pytest

from comocavs_sumo.base.config import ScenarioConfig, SumoDriverParams, validate_scenario
from comocavs_sumo.base.errors import ConfigError
from comocavs_sumo.control.sumo_lane_change import tuned_driver
from comocavs_sumo.sim.cosim import CoSimulation

pytestmark = pytest.mark.sumo


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "comocavs_sumo.cli", *args], capture_output=True, text=True, timeout=600
    )


def test_the_search_writes_the_best_trial_that_the_tuned_baseline_reads(tmp_path):
    out, report = tmp_path / "tuned.yaml", tmp_path / "search.json"
    res = cli("tune-lc2013", "--trials", "3", "--seeds", "0", "--steps", "60", "--scenarios", "default", "dense",
              "--out", str(out), "--json", str(report), "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr
    data = json.loads(report.read_text())
    trials = data["trials"]
    assert len(trials) == 3 and trials[0]["speed_ratio"] == 1.0 and trials[0]["excess_collisions"] == 0.0
    best = max(trials, key=lambda t: t["value"])
    assert data["best"] == best["number"]
    driver = tuned_driver(SumoDriverParams(), out)
    for key, value in best["params"].items():
        assert getattr(driver, key) == pytest.approx(value, abs=0, rel=1e-15)


def test_sumo_drives_with_the_lane_change_parameters_it_is_given():
    cfg = ScenarioConfig(n_cavs=2, n_slow=1)
    cfg = cfg.replace(sumo_driver=SumoDriverParams(lc_speed_gain=3.5, lc_cooperative=0.25))
    with CoSimulation(cfg, cav_lane_change_model="LC2013") as sim:
        sim.reset(0)
        assert float(libsumo.vehicle.getParameter("cav1", "laneChangeModel.lcSpeedGain")) == 3.5
        assert float(libsumo.vehicle.getParameter("cav1", "laneChangeModel.lcCooperative")) == 0.25
        assert float(libsumo.vehicle.getParameter("cav1", "laneChangeModel.lcAssertive")) == 1.0  # SUMO's default


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("sumo_driver: {lc_speed_gain: -1}", "sumo_driver.lc_speed_gain = -1.0 is out of range"),
        ("sumo_driver: {accel: 2.0}", "must hold a mapping sumo_driver of the keys"),
        ("sumo_driver: {tau: fast}", "sumo_driver.tau = 'fast' is not a finite number"),
    ],
)
def test_a_bad_tuned_file_is_one_clear_error(tmp_path, text, message):
    path = tmp_path / "tuned.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        validate_scenario(ScenarioConfig(sumo_driver=tuned_driver(SumoDriverParams(), path)))


def test_no_tuned_file_names_the_command_that_makes_it(tmp_path):
    with pytest.raises(ConfigError, match="run `comocavs tune-lc2013`"):
        tuned_driver(SumoDriverParams(), tmp_path / "missing.yaml")


def test_a_scenario_named_twice_is_one_line_before_any_trial(tmp_path):
    (tmp_path / "default.yaml").write_text("scenario: {n_cavs: 4}\n")
    out = tmp_path / "tuned.yaml"
    res = cli("tune-lc2013", "--trials", "1", "--scenarios", "default", str(tmp_path / "default.yaml"), "--out",
              str(out), "--no-progress")  # fmt: skip
    assert res.returncode == 2 and "names a scenario twice" in res.stderr and "Traceback" not in res.stderr
    assert not out.exists()
