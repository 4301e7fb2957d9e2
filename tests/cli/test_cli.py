"""The command line: real runs, and bad input -> one clear line, exit status 2, no traceback."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from comocavs_sumo.base.paths import MAP_PATH, SOURCE_ROOT, SUMO_NET_DIR
from comocavs_sumo.cli.main import main
from comocavs_sumo.evaluation.statistics import improvement_probability, mean_interval

pytestmark = pytest.mark.sumo  # every test here runs SUMO

COMOCAVS = [sys.executable, "-m", "comocavs_sumo.cli"]


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*COMOCAVS, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_build_net_prints_lane_lengths(tmp_path):
    res = run("build-net", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "lane 0 (left, outer): 14.202" in res.stdout
    assert "lane 1 (right, inner): 13.259" in res.stdout
    assert (tmp_path / "cpm_ring.net.xml").is_file()


@pytest.mark.long
def test_simulate_rule_runs_and_writes_json(tmp_path):
    out = tmp_path / "run.json"
    res = run("simulate", "--controller", "rule", "--steps", "300", "--seed", "1", "--json", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "collisions avg" in res.stdout and "steps/s" in res.stdout
    data = json.loads(out.read_text())
    assert data["steps"] == 300 and data["seeds"] == [1]
    assert not list(tmp_path.glob(".*tmp*"))


def test_evaluate_writes_json_and_trace(tmp_path):
    out, trace = tmp_path / "eval.json", tmp_path / "trace.csv"
    res = run(
        "evaluate",
        "--controller",
        "sumo-lc2013",
        "--seeds",
        "0",
        "1",
        "--steps",
        "60",
        "--json",
        str(out),
        "--trace",
        str(trace),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    assert "sumo-lc2013: collisions avg" in res.stdout
    data = json.loads(out.read_text())
    assert data["controller"] == "sumo-lc2013" and data["seeds"] == [0, 1] and len(data["per_seed"]) == 2
    assert len(trace.read_text().splitlines()) == 1 + 2 * 60 * 9


@pytest.mark.long
def test_allow_mismatch_runs_a_policy_outside_its_contract_and_marks_the_json(tmp_path):
    """Traffic is not part of a policy's contract (no mark); its time step is, and --allow-mismatch runs it marked."""
    (tmp_path / "dt.yaml").write_text("dt: 0.2\nn_slow: 5\n")
    out = tmp_path / "r.json"
    res = run(
        "evaluate",
        "--controller",
        "cdgmp",
        "--config",
        str(tmp_path / "dt.yaml"),
        "--steps",
        "10",
        "--seeds",
        "0",
        "--allow-mismatch",
        "--json",
        str(out),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    assert "outside the policy's training contract (--allow-mismatch): gate dt: trained 0.1, this run 0.2" in res.stdout
    data = json.loads(out.read_text())
    assert data["allowed_contract_mismatches"] == [
        f"{who} dt: trained 0.1, this run 0.2" for who in ("gate", "expert_lane0", "expert_lane1")
    ]
    res = run(
        "evaluate",
        "--controller",
        "cdgmp",
        "--n-slow",
        "5",
        "--n-cavs",
        "9",
        "--steps",
        "10",
        "--seeds",
        "0",
        "--json",
        str(out),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    assert "allowed_contract_mismatches" not in json.loads(out.read_text())


@pytest.mark.long
def test_lane_check_runs_cdgmp_with_the_other_shield_rule_and_marks_the_json(tmp_path):
    common = ["evaluate", "--controller", "cdgmp", "--scenario", "dense", "--seeds", "1", "--steps", "300"]
    for name, extra in (("trained", []), ("gaps", ["--lane-check", "gaps"]), ("safe", ["--lane-check", "safe_speed"])):
        res = run(*common, *extra, "--json", str(tmp_path / f"{name}.json"), "--no-progress")
        assert res.returncode == 0, res.stderr
    trained, gaps, safe = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("trained", "gaps", "safe"))
    assert "controller_overrides" not in trained and "controller_overrides" not in gaps  # gaps is how it was trained
    assert trained["per_seed"][0]["collisions"] == gaps["per_seed"][0]["collisions"]
    assert trained["summary"]["mean_speed"] == gaps["summary"]["mean_speed"]
    assert safe["controller_overrides"] == ["shield.lane_change_check = safe_speed (trained with gaps)"]
    assert safe["per_seed"][0]["shield_vetoes"] != trained["per_seed"][0]["shield_vetoes"]


@pytest.mark.long
def test_experts_and_announced_lanes_run_cdgmp_with_other_settings_and_mark_the_json(tmp_path):
    common = ["evaluate", "--controller", "cdgmp", "--stack", "v1", "--scenario", "dense", "--seeds", "1", "--steps"]
    common.append("300")  # the v1 gate: its experts are those of training/checkpoints/expert_lane*/
    shipped = Path(__file__).resolve().parents[2] / "training" / "checkpoints"
    cases = (
        ("trained", ["--announced-lanes", "off", "--experts", str(shipped)]),  # both as the gate was trained
        ("announced", ["--announced-lanes", "on"]),
        ("traffic", ["--experts", str(shipped / "traffic")]),
    )
    for name, extra in cases:
        res = run(*common, *extra, "--json", str(tmp_path / f"{name}.json"), "--no-progress")
        assert res.returncode == 0, res.stderr
    trained, announced, traffic = (json.loads((tmp_path / f"{n}.json").read_text()) for n, _ in cases)
    assert "controller_overrides" not in trained
    assert announced["controller_overrides"] == ["shield.announced_lanes = true (trained with false)"]
    expected = f"experts_dir = {shipped / 'traffic'} (trained with training/checkpoints)"
    assert traffic["controller_overrides"] == [expected]
    for other in (announced, traffic):  # each setting changes how the CAVs drive
        assert other["per_seed"][0]["mean_speed"] != trained["per_seed"][0]["mean_speed"]
    res = run(*common, "--experts", str(tmp_path), "--no-progress")
    assert res.returncode == 2 and res.stderr.startswith("comocavs: error: checkpoint not found")
    assert res.stderr.count("\n") == 1
    res = run("evaluate", "--controller", "rule", "--announced-lanes", "on", "--steps", "5", "--no-progress")
    assert res.returncode == 2 and "controller 'rule' takes no --announced-lanes" in res.stderr


@pytest.mark.long
def test_experts_of_several_training_seeds_are_one_variant(tmp_path):
    """An experts folder of seeds (``train-expert --seeds``) is one variant: a run per (experts seed, seed), each
    marked with its experts; two seeds that are copies of the shipped experts drive as the shipped experts do."""
    shipped = Path(__file__).resolve().parents[2] / "training" / "checkpoints"
    experts = tmp_path / "experts"
    for lane in (0, 1):
        for seed in (3, 8):
            shutil.copytree(shipped / f"expert_lane{lane}", experts / f"expert_lane{lane}" / f"seed{seed}",
                            ignore=shutil.ignore_patterns("tb"))  # fmt: skip
    common = ["evaluate", "--controller", "cdgmp", "--stack", "v1", "--scenario", "dense", "--seeds", "1"]
    common += ["--steps", "150"]  # the v1 gate, whose experts the copies are
    res = run(*common, "--experts", str(experts), "--json", str(tmp_path / "seeds.json"), "--no-progress")
    assert res.returncode == 0, res.stderr
    res = run(*common, "--json", str(tmp_path / "shipped.json"), "--no-progress")
    assert res.returncode == 0, res.stderr
    variant, default = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("seeds", "shipped"))
    assert variant["summary"]["runs"] == 2
    assert [r["policy"] for r in variant["per_seed"]] == [
        f"the shipped gate with experts {experts} seed {s}" for s in (3, 8)
    ]
    assert variant["controller_overrides"] == [
        f"experts_dir = {experts} seed {s} (trained with training/checkpoints)" for s in (3, 8)
    ]
    speeds = {r["mean_speed"] for r in variant["per_seed"]}
    assert speeds == {default["per_seed"][0]["mean_speed"]}
    shutil.rmtree(experts / "expert_lane1" / "seed8")
    res = run(*common, "--experts", str(experts), "--no-progress")
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "other training seeds per lane (expert_lane0: 3 8, expert_lane1: 3)" in res.stderr


def test_the_default_stack_runs_every_taught_seed_and_a_trace_shows_its_first(tmp_path):
    """Without --checkpoint CDGMP is the taught stack, its three training seeds one variant; --trace (one policy's
    runs) takes training seed 0's, says so on stderr and marks each run with it."""
    common = ["evaluate", "--controller", "cdgmp", "--scenario", "dense", "--seeds", "1", "--steps", "60"]
    res = run(*common, "--json", str(tmp_path / "all.json"), "--no-progress")
    assert res.returncode == 0, res.stderr
    res = run(*common, "--trace", str(tmp_path / "t.csv"), "--json", str(tmp_path / "one.json"), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "those of the taught stack's first training seed (of 3;" in res.stderr
    every, first = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("all", "one"))
    assert every["stack"] == first["stack"] == "taught"
    gates = [f"training/checkpoints/imitation/seed{s}/gate_transformer_t1/model.zip" for s in (0, 1, 2)]
    assert every["policies"] == gates and first["policies"] == gates[:1]
    assert first["per_seed"][0]["mean_speed"] == every["per_seed"][0]["mean_speed"]
    assert first["per_seed"][0]["policy"] == every["per_seed"][0]["policy"] == gates[0]  # the run names its policy
    assert len(Path(tmp_path / "t.csv").read_text().splitlines()) > 60


@pytest.mark.long
def test_edge_guard_runs_cdgmp_with_the_guard_and_marks_the_json(tmp_path):
    common = ["evaluate", "--controller", "cdgmp", "--scenario", "crawling_blockers", "--seeds", "2", "--steps", "300"]
    for name, extra in (("off", ["--edge-guard", "off"]), ("on", ["--edge-guard", "0.2"])):
        res = run(*common, *extra, "--json", str(tmp_path / f"{name}.json"), "--no-progress")
        assert res.returncode == 0, res.stderr
    off, on = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("off", "on"))
    assert "controller_overrides" not in off  # the shipped gates were trained without the guard
    assert on["controller_overrides"] == ["shield.edge_horizon = 0.2 (trained with null)"]
    assert off["per_seed"][0]["shield_capped_by_edge_guard"] == 0.0
    assert on["per_seed"][0]["shield_capped_by_edge_guard"] > 0.0
    for bad in ("0", "-1", "soon", "inf"):
        res = run(*common, "--edge-guard", bad, "--no-progress")
        assert res.returncode == 2 and res.stderr.count("\n") == 1
        assert f"argument --edge-guard: '{bad}' is not a look-ahead; allowed: seconds > 0, or off" in res.stderr
    res = run("evaluate", "--controller", "rule", "--edge-guard", "0.2", "--steps", "5", "--no-progress")
    assert res.returncode == 2 and "controller 'rule' takes no --edge-guard" in res.stderr


def test_compare_writes_table_json_and_plot(tmp_path):
    md, js, png = tmp_path / "cmp.md", tmp_path / "cmp.json", tmp_path / "cmp.png"
    res = run(
        "compare",
        "--controllers",
        "rule",
        "sumo-sl2015",
        "--seeds",
        "2-3",
        "--steps",
        "60",
        "--markdown",
        str(md),
        "--json",
        str(js),
        "--plot",
        str(png),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    table = md.read_text()
    assert "| rule |" in table and "| sumo-sl2015 |" in table and "collisions avg [95 % CI]" in table
    data = json.loads(js.read_text())
    # The reference (sumo-lc2013 unless --reference says otherwise) runs too, and every controller's chance of
    # driving faster than it is rliable's on the runs' speeds.
    assert data["seeds"] == [2, 3] and data["reference"] == "sumo-lc2013"
    assert [r["controller"] for r in data["results"]] == ["rule", "sumo-sl2015", "sumo-lc2013"]
    speeds = {r["controller"]: [s["mean_speed"] for s in r["per_seed"]] for r in data["results"]}
    for name, p in data["p_faster_than_reference"].items():
        assert p == improvement_probability(speeds[name], speeds["sumo-lc2013"]).to_dict()
    assert data["p_faster_than_reference"]["sumo-lc2013"]["value"] == 0.5
    summary = data["results"][0]["summary"]
    interval = mean_interval(speeds["rule"])
    assert summary["runs"] == 2 and summary["mean_speed_ci"] == [interval.low, interval.high]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG"), (".gif", b"GIF8"), (".mp4", b"ftyp")])
def test_render_writes_pictures(tmp_path, suffix, magic):
    out = tmp_path / f"ring{suffix}"
    res = run(
        "render",
        "--controller",
        "rule",
        "--seed",
        "1",
        "--steps",
        "6",
        "--every",
        "2",
        *([] if suffix != ".png" else ["--frame", "3"]),
        "--out",
        str(out),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    assert magic in out.read_bytes()[:16]
    assert f"({1 if suffix == '.png' else 3} frame(s))" in res.stdout


def test_time_space_from_trace(tmp_path):
    trace, out = tmp_path / "trace.csv", tmp_path / "ts.png"
    assert (
        run(
            "evaluate", "--controller", "rule", "--seeds", "4", "--steps", "50", "--trace", str(trace), "--no-progress"
        ).returncode
        == 0
    )
    res = run("time-space", "--trace", str(trace), "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"


def _bad_map(tmp_path: Path, mutate) -> Path:
    text = MAP_PATH.read_text()
    path = tmp_path / "map.xml"
    path.write_text(mutate(text))
    return path


def _drop_first_left_bound(text: str) -> str:
    return text.replace("<leftBound>", "<leftBoundX>", 1).replace("</leftBound>", "</leftBoundX>", 1)


def _break_pair_4_3(text: str) -> str:
    return text.replace('<adjacentRight drivingDir="same" ref="3"/>', '<adjacentRight drivingDir="same" ref="9"/>')


def _bad_net_dir(tmp_path: Path, mutate) -> Path:
    net = tmp_path / "net"
    shutil.copytree(SUMO_NET_DIR, net, ignore=shutil.ignore_patterns("source"))
    mutate(net)
    return net


def _truncate_net(net: Path) -> None:
    (net / "cpm_ring.net.xml").write_text("<net")


def _one_lane(net: Path) -> None:
    f = net / "cpm_ring.net.xml"
    lines = [ln for ln in f.read_text().splitlines() if 'id="ring_east_1"' not in ln]
    f.write_text("\n".join(lines))


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _trace_off_the_net(tmp_path: Path) -> Path:
    """A trace whose one CAV drives 40 m away from the ring."""
    header = "seed,step,time,veh_id,kind,x,y,heading,speed,lane,target_lane\n"
    rows = "".join(f"0,{k},{0.1 * k:.4f},cav0,cav,{40 + 0.05 * k},40.0,0.0,0.5,0,0\n" for k in (1, 2, 3))
    return _write(tmp_path, "far.csv", header + rows)


# (case id, argument builder, text the single error line must contain)
BAD_INPUT = [
    (
        "lane check for a driver without a shield",
        lambda t: ["evaluate", "--controller", "rule", "--seeds", "0", "--steps", "5", "--lane-check", "safe_speed"],
        "controller 'rule' takes no --lane-check",
    ),
    (
        "gui with two workers",
        lambda t: ["evaluate", "--controller", "rule", "--seeds", "0", "1", "--steps", "5", "--gui", "--workers", "2"],
        "--gui shows one simulation in one window; --workers 2 would run 2 at once",
    ),
    (
        "stack for a driver without one",
        lambda t: ["evaluate", "--controller", "rule", "--seeds", "0", "--steps", "5", "--stack", "v1"],
        "controller 'rule' takes no --stack",
    ),
    (
        "stack and checkpoint",
        lambda t: ["evaluate", "--controller", "cdgmp", "--stack", "taught", "--checkpoint", "g.zip", "--steps", "5"],
        "--stack names shipped gates and --checkpoint others; give one of them",
    ),
    ("gui on libsumo", lambda t: ["simulate", "--steps", "5", "--gui", "--sumo", "libsumo"], "driven over TraCI"),
    ("delay without gui", lambda t: ["simulate", "--steps", "5", "--delay", "50"], "--delay 50 sets sumo-gui's pace"),
    (
        "fcd that is not xml",
        lambda t: ["evaluate", "--controller", "rule", "--seeds", "0", "--steps", "5", "--fcd", str(t / "f.csv")],
        "SUMO's FCD output is XML; allowed: a .xml file name",
    ),
    (
        "replay of a trace off the net",
        lambda t: ["replay", "--trace", str(_trace_off_the_net(t)), "--fcd", str(t / "f.xml")],
        "does not match the net: cav0 at step 3 is",
    ),
    (
        "replay of a seed the trace lacks",
        lambda t: ["replay", "--trace", str(_trace_off_the_net(t)), "--seed", "3"],
        "seed 3 is not in",
    ),
    ("missing map", lambda t: ["build-net", "--map", str(t / "nope.xml"), "--out", str(t)], "map file not found"),
    (
        "broken map xml",
        lambda t: ["build-net", "--map", str(_bad_map(t, lambda s: s[: len(s) // 2])), "--out", str(t)],
        "not well-formed XML",
    ),
    (
        "lanelet without bounds",
        lambda t: ["build-net", "--map", str(_bad_map(t, _drop_first_left_bound)), "--out", str(t)],
        "has no <leftBound>",
    ),
    (
        "lane pair missing",
        lambda t: ["build-net", "--map", str(_bad_map(t, _break_pair_4_3)), "--out", str(t)],
        "lane pair (4, 3) missing",
    ),
    (
        "missing net dir",
        lambda t: ["simulate", "--steps", "5", "--net-dir", str(t / "none")],
        "SUMO net directory not found",
    ),
    (
        "malformed net",
        lambda t: ["simulate", "--steps", "5", "--net-dir", str(_bad_net_dir(t, _truncate_net))],
        "not well-formed XML",
    ),
    (
        "one-lane net",
        lambda t: ["simulate", "--steps", "5", "--net-dir", str(_bad_net_dir(t, _one_lane))],
        "expected 2",
    ),
    (
        "unknown controller",
        lambda t: ["simulate", "--controller", "nobody"],
        "unknown controller 'nobody'; allowed: cdgmp, expert",
    ),
    ("negative cavs", lambda t: ["simulate", "--n-cavs", "-1"], "-1 is negative"),
    ("zero steps", lambda t: ["simulate", "--steps", "0"], "0 is not allowed"),
    ("simulate no cavs", lambda t: ["simulate", "--n-cavs", "0"], "n_cavs = 0: there is no CAV"),
    (
        "evaluate no cavs",
        lambda t: ["evaluate", "--controller", "rule", "--n-cavs", "0"],
        "n_cavs = 0: there is no CAV",
    ),
    (
        "compare no cavs in config",
        lambda t: ["compare", "--controllers", "rule", "--config", str(_write(t, "c.yaml", "n_cavs: 0\n"))],
        "n_cavs = 0: there is no CAV",
    ),
    ("render no cavs", lambda t: ["render", "--out", str(t / "r.png"), "--n-cavs", "0"], "n_cavs = 0: there is no CAV"),
    (
        "tables no cavs",
        lambda t: ["tables", "--config", str(_write(t, "c.yaml", "n_cavs: 0\n")), "--out-dir", str(t / "r")],
        "n_cavs = 0: there is no CAV",
    ),
    ("seed not an integer", lambda t: ["simulate", "--seed", "1.5"], "'1.5' is not an integer"),
    ("too many vehicles", lambda t: ["simulate", "--n-cavs", "50", "--n-slow", "20"], "do not fit on the ring"),
    ("missing config", lambda t: ["simulate", "--config", str(t / "none.yaml")], "config file not found"),
    (
        "malformed yaml",
        lambda t: ["simulate", "--config", str(_write(t, "c.yaml", "n_cavs: [1, 2\n"))],
        "not valid YAML",
    ),
    ("dt zero", lambda t: ["simulate", "--config", str(_write(t, "c.yaml", "dt: 0\n"))], "dt = 0.0 is out of range"),
    (
        "dt not a number",
        lambda t: ["simulate", "--config", str(_write(t, "c.yaml", "dt: fast\n"))],
        "dt = 'fast' is not a finite number",
    ),
    (
        "unknown key",
        lambda t: ["simulate", "--config", str(_write(t, "c.yaml", "cav:\n  lenght: 0.3\n"))],
        "unknown config key cav.lenght",
    ),
    (
        "slow faster than cavs",
        lambda t: ["simulate", "--config", str(_write(t, "c.yaml", "slow:\n  speed_max: 2.0\n"))],
        "slow.speed_max",
    ),
    (
        "bad sumo driver",
        lambda t: [
            "evaluate",
            "--controller",
            "sumo-lc2013",
            "--config",
            str(_write(t, "c.yaml", "sumo_driver:\n  tau: 0\n")),
        ],
        "sumo_driver.tau",
    ),
    (
        "evaluate unknown controller",
        lambda t: ["evaluate", "--controller", "nobody"],
        "unknown controller 'nobody'; allowed: cdgmp, expert",
    ),
    (
        "evaluate seeds not integers",
        lambda t: ["evaluate", "--controller", "rule", "--seeds", "0", "x"],
        "'x' is not an integer",
    ),
    ("evaluate repeated seed", lambda t: ["evaluate", "--controller", "rule", "--seeds", "1", "1"], "repeats a seed"),
    (
        "evaluate json in missing dir",
        lambda t: ["evaluate", "--controller", "rule", "--json", str(t / "no" / "r.json")],
        "output directory does not exist",
    ),
    ("evaluate trace is a dir", lambda t: ["evaluate", "--controller", "rule", "--trace", str(t)], "is a directory"),
    (
        "option the controller lacks",
        lambda t: ["evaluate", "--controller", "rule", "--backbone", "mlp", "--steps", "5"],
        "takes no --backbone",
    ),
    ("lane out of range", lambda t: ["evaluate", "--controller", "rule", "--lane", "2"], "invalid choice: 2"),
    (
        "gate at another time step",
        lambda t: ["evaluate", "--controller", "cdgmp", "--config", str(_write(t, "c.yaml", "dt: 0.5\n"))],
        "was trained for another time step or vehicle (dt: trained 0.1, this run 0.5); --allow-mismatch runs it",
    ),
    (
        "monolithic with another vehicle",
        lambda t: [
            "evaluate",
            "--controller",
            "monolithic",
            "--config",
            str(_write(t, "c.yaml", "cav: {v_max: 1.5}\n")),
        ],
        "(cav.v_max: trained 1.0, this run 1.5)",
    ),
    (
        "expert with another vehicle",
        lambda t: [
            "evaluate",
            "--controller",
            "expert",
            "--lane",
            "1",
            "--config",
            str(_write(t, "c.yaml", "cav: {length: 0.2}\n")),
        ],
        "(cav.length: trained 0.22, this run 0.2)",
    ),
    (
        "allow mismatch on a rule-based controller",
        lambda t: ["evaluate", "--controller", "rule", "--allow-mismatch"],
        "takes no --allow-mismatch",
    ),
    (
        "compare unknown controller",
        lambda t: ["compare", "--controllers", "rule", "nobody"],
        "unknown controller 'nobody'; allowed: cdgmp, expert",
    ),
    ("compare twice", lambda t: ["compare", "--controllers", "rule", "rule"], "names a controller twice"),
    (
        "compare plot not png",
        lambda t: ["compare", "--controllers", "rule", "--plot", str(t / "p.jpg")],
        "unknown picture type '.jpg'",
    ),
    ("render unknown type", lambda t: ["render", "--out", str(t / "r.bmp")], "unknown picture type '.bmp'"),
    (
        "render frame after end",
        lambda t: ["render", "--out", str(t / "r.png"), "--steps", "10", "--frame", "11"],
        "after the last step",
    ),
    ("render frame of a gif", lambda t: ["render", "--out", str(t / "r.gif"), "--frame", "3"], "is an animation"),
    (
        "render every too large",
        lambda t: ["render", "--out", str(t / "r.gif"), "--steps", "5", "--every", "6"],
        "no frames",
    ),
    (
        "time-space missing trace",
        lambda t: ["time-space", "--trace", str(t / "none.csv"), "--out", str(t / "o.png")],
        "trace file not found",
    ),
    (
        "train missing config",
        lambda t: ["train-expert", "--lane", "0", "--config", str(t / "none.yaml"), "--out", str(t / "o")],
        "config file not found",
    ),
    ("train lane out of range", lambda t: ["train-expert", "--lane", "2"], "invalid choice: 2"),
    (
        "train unknown preset",
        lambda t: ["train-expert", "--lane", "0", "--preset", "fastest", "--out", str(t / "o")],
        "preset 'fastest' is not in",
    ),
    (
        "train unknown key",
        lambda t: [
            "train-expert",
            "--lane",
            "0",
            "--config",
            str(_write(t, "e.yaml", "ppo:\n  n_iter: 3\n")),
            "--out",
            str(t / "o"),
        ],
        "unknown config key ppo.n_iter",
    ),
    ("train zero steps", lambda t: ["train-expert", "--lane", "0", "--total-steps", "0"], "0 is not allowed"),
    (
        "train evaluations in-process",
        lambda t: ["train-expert", "--lane", "0", "--workers", "0", "--eval-every", "1", "--out", str(t / "o")],
        "evaluations during training need the training's simulations in worker processes",
    ),
    (
        "train unknown evaluation scenario",
        lambda t: ["train-expert", "--lane", "0", "--eval-every", "1", "--eval-scenarios", "nowhere"],
        "invalid choice: 'nowhere'",
    ),
    (
        "bench json in missing dir",
        lambda t: ["bench", "--quick", "--json", str(t / "no" / "b.json")],
        "output directory does not exist",
    ),
    (
        "expert without lane",
        lambda t: ["evaluate", "--controller", "expert", "--steps", "5"],
        "needs --lane 0 or --lane 1",
    ),
    (
        "time-space not a trace",
        lambda t: ["time-space", "--trace", str(_write(t, "x.csv", "a,b\n1,2\n")), "--out", str(t / "o.png")],
        "not a comocavs trace",
    ),
    ("sweep unreachable address", lambda t: ["sweep", "--address", "127.0.0.1:1"], "no Ray cluster answers there"),
    ("suite-report missing file", lambda t: ["suite-report", str(t / "none.json")], "cannot read"),
    (
        "suite-report not json",
        lambda t: ["suite-report", str(_write(t, "s.txt", "{not json"))],
        "is not JSON",
    ),
    (
        "suite-report not a suite",
        lambda t: ["suite-report", str(_write(t, "s.txt", '{"per_seed": []}'))],
        "is not a suite's results",
    ),
    (
        "suite-report unknown reference",
        lambda t: ["suite-report", str(SOURCE_ROOT / "training" / "reports" / "suite.json"), "--against", "nobody"],
        "'nobody' is not one of the suite's controllers",
    ),
    ("sweep address not host:port", lambda t: ["sweep", "--address", "head-node"], "is not HOST:PORT"),
    (
        "evaluate on an unreachable cluster",
        lambda t: ["evaluate", "--controller", "rule", "--steps", "5", "--ray", "127.0.0.1:1"],
        "no Ray cluster answers there",
    ),
    (
        "sweep unknown top-level key",
        lambda t: ["sweep", "--grid", str(_write(t, "g.yaml", "trial: []\n"))],
        "unknown grid key trial in",
    ),
    (
        "sweep unknown group key",
        lambda t: ["sweep", "--grid", str(_write(t, "g.yaml", "trials:\n  - {kind: expert, lane: [0]}\n"))],
        "unknown grid key trials[0].lane (kind expert); allowed:",
    ),
    (
        "sweep unknown kind",
        lambda t: ["sweep", "--grid", str(_write(t, "g.yaml", "trials:\n  - {kind: planner}\n"))],
        "trials[0].kind = 'planner' is not a policy kind; allowed: expert, gate, monolithic",
    ),
    (
        "sweep unknown backbone",
        lambda t: ["sweep", "--grid", str(_write(t, "g.yaml", "trials:\n  - {kind: gate, backbones: [cnn]}\n"))],
        "unknown backbone 'cnn'; allowed: mlp, lstm, transformer",
    ),
]


OWN_PROCESS = ("sweep", "--ray", "--address", "--gui", "--delay")
"""Cases that run in a process of their own, as a user's command does: those that start Ray or a display. The rest
run ``main`` in this process (the same parser, handlers and exit status, without a Python start and the imports, about
1.7 s a case); five of them run as a user's command too (``test_bad_input_in_a_process_of_its_own``)."""


def _in_this_process(*args: str) -> subprocess.CompletedProcess:
    """``comocavs ARGS`` by ``main`` in this process, as a CompletedProcess (argparse's exit is its status)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(list(args))
        except SystemExit as exc:
            status = exc.code
    return subprocess.CompletedProcess(["comocavs", *args], status, out.getvalue(), err.getvalue())


def _check_one_clear_line(res: subprocess.CompletedProcess, message: str, tmp_path: Path) -> None:
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert message in lines[0]
    assert "Traceback" not in res.stderr
    assert not [
        p for p in tmp_path.rglob("*") if p.suffix in (".json", ".png", ".gif", ".mp4") or ".tmp" in p.name
    ]  # nothing half-written


@pytest.mark.parametrize("case, build_args, message", BAD_INPUT, ids=[c[0] for c in BAD_INPUT])
def test_bad_input_is_one_clear_line(tmp_path, case, build_args, message):
    args = build_args(tmp_path)
    own = any(a.startswith(OWN_PROCESS) for a in args)
    _check_one_clear_line(run(*args) if own else _in_this_process(*args), message, tmp_path)


@pytest.mark.parametrize(
    "case",
    ["unknown controller", "evaluate repeated seed", "dt zero", "train lane out of range", "render unknown type"],
)
def test_bad_input_in_a_process_of_its_own(tmp_path, case):
    """The command as a user runs it: a Python process, its exit status and its stderr."""
    (_, build_args, message) = next(c for c in BAD_INPUT if c[0] == case)
    _check_one_clear_line(run(*build_args(tmp_path)), message, tmp_path)


def test_failed_build_leaves_committed_files_alone(tmp_path):
    before = {p.name: p.read_bytes() for p in SUMO_NET_DIR.glob("cpm_ring.*")}
    res = run("build-net", "--map", str(_bad_map(tmp_path, lambda s: s[:1000])))
    assert res.returncode == 2
    assert {p.name: p.read_bytes() for p in SUMO_NET_DIR.glob("cpm_ring.*")} == before


def test_gui_without_a_display_or_xvfb_is_one_line(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env["PATH"] = str(Path(sys.executable).parent)  # no Xvfb on it
    done = subprocess.run([*COMOCAVS, "simulate", "--steps", "5", "--gui"], capture_output=True, text=True, env=env)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "comocavs: error: sumo-gui needs a display: DISPLAY is not set and Xvfb is not installed (apt-get install "
        "xvfb); or run it on a desktop"
    ]
