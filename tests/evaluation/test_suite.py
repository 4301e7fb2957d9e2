"""`comocavs suite` end to end: named scenarios, every controller on each, the ratio to LC2013, CDGMP's targets."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from comocavs_sumo.base.config import load_scenario, scenario_names, scenario_path
from comocavs_sumo.base.paths import SCENARIO_DIR
from comocavs_sumo.evaluation.statistics import improvement_probability, iqm_interval, mean_interval

pytestmark = pytest.mark.sumo  # every test here runs SUMO


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "comocavs_sumo.cli", *args], capture_output=True, text=True, timeout=600
    )


def test_the_suite_spans_the_traffic_the_issue_asks_for():
    """The default plus at least six more, together 4-16 CAVs, 0-8 slow vehicles, slow speeds from 0.1 to 0.6 m/s."""
    names = scenario_names()
    assert "default" in names and len(names) >= 7
    configs = [load_scenario(SCENARIO_DIR / f"{n}.yaml") for n in names]
    assert load_scenario(scenario_path("default")) == load_scenario()
    assert min(c.n_cavs for c in configs) <= 4 and max(c.n_cavs for c in configs) >= 16
    assert min(c.n_slow for c in configs) == 0 and max(c.n_slow for c in configs) >= 8
    with_slow = [c for c in configs if c.n_slow]
    assert min(c.slow.speed_min for c in with_slow) <= 0.1 and max(c.slow.speed_max for c in with_slow) >= 0.6
    # The corners of those ranges (issue 47): the fewest and the most CAVs, among the most slow vehicles all at the
    # slowest and all at the fastest speed.
    corners = {(c.n_cavs, c.slow.speed_min) for c in configs if c.n_slow == 8 and c.slow.speed_min == c.slow.speed_max}
    assert corners >= {(4, 0.1), (4, 0.6), (16, 0.1), (16, 0.6)}


def test_suite_runs_every_controller_on_every_scenario_and_writes_md_json_png(tmp_path):
    md, js, png = tmp_path / "suite.md", tmp_path / "suite.json", tmp_path / "suite.png"
    res = cli(
        "suite",
        "--controllers",
        "cdgmp",
        "rule",
        "rule-shield",
        "--stack",
        "v1",  # one policy per backbone (the default, taught stack runs in the settings test below)
        "--backbones",
        "transformer",
        "mlp",
        "--scenarios",
        "free_road",
        "fast_background",
        "--seeds",
        "3",
        "--steps",
        "40",
        "--workers",
        "1",
        "--json",
        str(js),
        "--markdown",
        str(md),
        "--plot",
        str(png),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    data = json.loads(js.read_text())
    assert list(data["scenarios"]) == ["free_road", "fast_background"] and data["seeds"] == [3]
    for name, scenario in data["scenarios"].items():
        # sumo-lc2013 is added as the reference when not asked for.
        assert list(scenario["cells"]) == ["cdgmp (transformer)", "cdgmp (mlp)", "rule", "rule-shield", "sumo-lc2013"]
        assert scenario["scenario"] == scenario["results"]["rule"]["scenario"]
        reference = scenario["cells"]["sumo-lc2013"]["mean_speed"]
        for label, cell in scenario["cells"].items():
            assert cell["speed_ratio_to_lc2013"] == pytest.approx(cell["mean_speed"] / reference)
            assert cell["collisions_avg"] == scenario["results"][label]["summary"]["collisions_avg"]
        targets = scenario["cdgmp_targets"]["cdgmp (transformer)"]
        cell = scenario["cells"]["cdgmp (transformer)"]
        floor = 0.995 if name == "free_road" else 1.05  # sumo-lc2013 drives at the speed cap on free road
        assert targets["speed"] == (cell["speed_ratio_to_lc2013"] >= floor)
        assert targets["road_departures"] == (cell["road_departures_avg"] == 0)
        rule = scenario["cells"]["rule-shield"]  # no slower than the shielded rule driver where it collides no less
        slower_ok = rule["collisions_avg"] < cell["collisions_avg"] or cell["mean_speed"] >= rule["mean_speed"]
        assert targets["speed_vs_rule_shield"] == slower_ok
        assert scenario["results"]["cdgmp (mlp)"]["backbone"] == "mlp"
    assert data["scenarios"]["free_road"]["scenario"]["n_slow"] == 0
    assert data["scenarios"]["fast_background"]["scenario"]["slow"]["speed_max"] == 0.6
    table = md.read_text()
    assert "## CDGMP against its targets" in table and "| free_road | cdgmp (mlp) |" in table
    assert "`free_road`: 4 CAVs, no slow vehicle" in table
    assert "## Where the CAV time goes" in table and "| fast_background | sumo-lc2013 | " in table
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_suite_aggregates_over_scenarios_and_seeds_against_the_reference(tmp_path):
    """Over two scenarios and --seeds 0-2: every controller's chance of driving faster than the reference and its
    speed ratio's mean and IQM, each with its interval, as rliable gives them on the runs; the performance profile."""
    js, md, profile = tmp_path / "suite.json", tmp_path / "suite.md", tmp_path / "profile.png"
    res = cli("suite", "--controllers", "rule", "rule-shield", "--reference", "rule", "--scenarios", "default",
              "free_road", "--seeds", "0-2", "--steps", "40", "--workers", "1", "--json", str(js), "--markdown",
              str(md), "--profile", str(profile), "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr
    data = json.loads(js.read_text())
    assert data["seeds"] == [0, 1, 2] and data["reference"] == "rule"
    scenarios = ["default", "free_road"]

    def speeds(label):  # (runs, scenarios)
        return np.array(
            [[r["mean_speed"] for r in data["scenarios"][s]["results"][label]["per_seed"]] for s in scenarios]
        ).T

    for label in ("rule", "rule-shield", "sumo-lc2013"):  # sumo-lc2013 joins for the targets
        aggregate = data["aggregate"][label]
        assert aggregate["p_faster_than_reference"] == improvement_probability(speeds(label), speeds("rule")).to_dict()
        ratios = speeds(label) / speeds("rule").mean(axis=0)
        assert aggregate["speed_ratio_mean"] == mean_interval(ratios).to_dict()
        assert aggregate["speed_ratio_iqm"] == iqm_interval(ratios).to_dict()
        assert aggregate["speed_ratio_mean"]["n_runs"] == 6
        for s in scenarios:
            p = data["scenarios"][s]["p_faster_than_reference"][label]
            assert (
                p
                == improvement_probability(
                    speeds(label)[:, scenarios.index(s)], speeds("rule")[:, scenarios.index(s)]
                ).to_dict()
            )
    assert data["aggregate"]["rule"]["p_faster_than_reference"]["value"] == 0.5
    table = md.read_text()
    assert "## Against rule over the whole suite" in table
    for label in ("rule-shield", "sumo-lc2013"):  # one computed sentence each
        assert table.count(f"\n- {label} ") == 1 and f"P({label} > rule) = " in table
    assert profile.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_suite_runs_cdgmp_with_the_settings_given_and_marks_them(tmp_path):
    js = tmp_path / "suite.json"
    res = cli("suite", "--controllers", "cdgmp", "rule", "--scenarios", "default", "--seeds", "0", "--steps", "30",
              "--lane-check", "safe_speed", "--announced-lanes", "on", "--workers", "1", "--json", str(js),
              "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr
    results = json.loads(js.read_text())["scenarios"]["default"]["results"]
    assert results["cdgmp (transformer)"]["controller_overrides"] == [
        "shield.lane_change_check = safe_speed (trained with gaps)",
        "shield.announced_lanes = true (trained with false)",
    ]
    assert "controller_overrides" not in results["rule"] and "controller_overrides" not in results["sumo-lc2013"]


def test_the_suite_runs_a_traffic_mix_of_ones_own_beside_the_named_ones(tmp_path):
    (tmp_path / "my_mix.yaml").write_text(
        "scenario:\n  n_cavs: 4\n  n_slow: 2\n  slow: {speed_min: 0.3, speed_max: 0.5}\n"
    )
    js = tmp_path / "suite.json"
    res = cli("suite", "--controllers", "rule", "--scenarios", "free_road", str(tmp_path / "my_mix.yaml"), "--seeds",
              "0", "--steps", "30", "--workers", "1", "--json", str(js), "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr
    scenarios = json.loads(js.read_text())["scenarios"]
    assert list(scenarios) == ["free_road", "my_mix"]
    mine = scenarios["my_mix"]
    assert (mine["scenario"]["n_cavs"], mine["scenario"]["slow"]["speed_min"]) == (4, 0.3)
    assert mine["results"]["rule"]["scenario"] == mine["scenario"] and len(mine["results"]["rule"]["per_seed"]) == 1
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "my_mix.yaml").write_text("scenario: {n_cavs: 5}\n")
    res = cli("suite", "--scenarios", str(tmp_path / "my_mix.yaml"), str(tmp_path / "other" / "my_mix.yaml"))
    assert res.returncode == 2 and "names a scenario twice" in res.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["--scenarios", "default", "nowhere"], "unknown scenario 'nowhere'; allowed: "),
        (["--scenarios", "default", "default"], "names a scenario twice"),
        (["--scenarios", "default", "mine.yaml"], "scenario file mine.yaml does not exist; allowed: a named scenario"),
        (["--backbones", "cnn"], "unknown backbone 'cnn'"),
        (["--controllers", "rule", "rule"], "names a controller twice"),
        (["--plot", "suite.jpg"], "unknown picture type '.jpg'"),
        (["--profile", "profile.svg"], "unknown picture type '.svg'"),
        (["--reference", "cdgmp"], "--reference cdgmp: the suite runs cdgmp once per backbone"),
        (["--seeds", "5-2"], "5-2 ends before it starts"),
        (["--checkpoints", "nowhere"], "--checkpoints nowhere is not a folder"),
        (["--checkpoints", "."], "no gate_transformer_t1 in .: allowed:"),
    ],
)
def test_suite_bad_input_is_one_line_before_any_run(tmp_path, args, message):
    res = subprocess.run(
        [sys.executable, "-m", "comocavs_sumo.cli", "suite", *args], capture_output=True, text=True, cwd=tmp_path
    )
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and message in lines[0] and "Traceback" not in res.stderr
    assert not list(tmp_path.iterdir())
