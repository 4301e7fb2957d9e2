"""The evaluation harness on the real simulation: JSON schema, traces that recompute the numbers,
determinism, the SUMO lane-change baselines on the same traffic."""

from __future__ import annotations

import json

import numpy as np
import pytest

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.control.base import Commands
from comocavs_sumo.control.rule import RuleController
from comocavs_sumo.evaluation.metrics import HESITATION_WINDOW, REGIMES, TIMING_FIELDS, EpisodeMetrics
from comocavs_sumo.evaluation.registry import CONTROLLERS
from comocavs_sumo.evaluation.results import EvaluationResult
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.evaluation.trace import TRACE_COLUMNS, read_trace
from comocavs_sumo.sim.cosim import CoSimulation

pytestmark = pytest.mark.sumo  # every test here runs SUMO

PER_SEED_KEYS = {
    "seed",
    "collisions",
    "cav_cav",
    "cav_slow",
    "road_departures",
    "mean_speed",
    "lane_changes",
    "min_gap",
    "hesitations",
    "wall_s",
}
SUMMARY_KEYS = {"collisions_avg", "collisions_std", "collisions_best", "mean_speed", "lane_changes_per_cav_per_min"}


class Reckless(RuleController):
    """A deliberately bad driver for these tests: no car following, odd CAVs crawl, CAV 1 ignores curves."""

    name = "test-reckless"

    def act(self, snap):
        cmd = super().act(snap)
        k = np.arange(snap.n_cavs)
        speed = np.where(k % 2 == 1, 0.3, self.cfg.cav.v_max)
        steering = np.where(k == 1, 0.0, cmd.steering)
        return Commands(speed, steering, cmd.target_lane)


@pytest.fixture
def reckless():
    CONTROLLERS[Reckless.name] = f"{__name__}:Reckless"  # registered by entry point, as every controller is
    yield Reckless.name
    del CONTROLLERS[Reckless.name]


def _separated(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals (4, 2), written independently of the package."""
    for box in (a, b):
        for k in range(4):
            edge = box[(k + 1) % 4] - box[k]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return True
    return False


def _corners(x, y, heading, length, width):
    c, s = np.cos(heading), np.sin(heading)
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    return np.stack([x + local[:, 0] * c - local[:, 1] * s, y + local[:, 0] * s + local[:, 1] * c], axis=1)


def recompute_from_trace(trace, seed: int, cfg: ScenarioConfig, track) -> dict:
    """Collision onsets, mean CAV speed and lane changes of one seed from trace rows alone."""
    rows = trace.select(trace.seed == seed)
    steps = np.unique(rows.step)
    counts = {"cav_cav": 0, "cav_slow": 0, "road_departures": 0, "lane_changes": 0, "slow_into_cav": 0}
    prev_contact: set = set()
    prev_off: set = set()
    prev_lane: dict = {}
    respawned: set = set()
    for step in steps:
        r = rows.select(rows.step == step)
        ids, kinds = list(r.veh_id), list(r.kind)
        boxes = [
            _corners(
                r.x[i],
                r.y[i],
                r.heading[i],
                *((cfg.cav.length, cfg.cav.width) if kinds[i] == "cav" else (cfg.slow.length, cfg.slow.width)),
            )
            for i in range(len(ids))
        ]
        contact, off = set(), set()
        for i in range(len(ids)):
            if kinds[i] != "cav":
                continue
            if np.any(np.abs(track.project(boxes[i]).offset) > track.half_width):
                off.add(ids[i])
            for j in range(len(ids)):
                if j != i and (kinds[j] == "slow" or j > i) and not _separated(boxes[i], boxes[j]):
                    contact.add((ids[i], ids[j]))
        carried = {p for p in prev_contact if not (set(p) & respawned)}
        new_pairs = contact - carried
        new_off = off - {v for v in prev_off if v not in respawned}
        s = track.project(np.stack([r.x, r.y], axis=1)).s
        for a, b in new_pairs:
            counts["cav_cav" if b.startswith("cav") else "cav_slow"] += 1
            if not b.startswith("cav"):  # the slow vehicle behind the CAV: the CAV less than half a lap ahead
                ahead = np.mod(s[ids.index(a)] - s[ids.index(b)], track.length)
                counts["slow_into_cav"] += int(ahead < 0.5 * track.length)
        counts["road_departures"] += len(new_off)
        for i in range(len(ids)):
            if kinds[i] == "cav":
                before = prev_lane.get(ids[i])
                if (
                    before is not None
                    and ids[i] not in respawned
                    and before >= 0
                    and r.lane[i] >= 0
                    and before != r.lane[i]
                ):
                    counts["lane_changes"] += 1
                prev_lane[ids[i]] = r.lane[i]
        respawned = {v for pair in new_pairs for v in pair if v.startswith("cav")} | new_off
        prev_contact, prev_off = contact, off
    counts["collisions"] = counts["cav_cav"] + counts["cav_slow"] + counts["road_departures"]
    counts["mean_speed"] = float(rows.speed[rows.is_cav].mean())
    counts["background_speed"] = float(rows.speed[~rows.is_cav].mean())
    return counts


def test_trace_recomputes_collisions_speed_and_lane_changes(tmp_path, reckless, track):
    cfg = ScenarioConfig()
    trace_path = tmp_path / "trace.csv"
    result = evaluate(reckless, cfg, [0, 1], steps=150, trace_path=trace_path, progress=False)
    trace = read_trace(trace_path)
    assert len(trace.step) == 2 * 150 * (cfg.n_cavs + cfg.n_slow)
    for key in ("cav_cav", "cav_slow", "road_departures"):  # the comparison below is about real events of every kind
        assert sum(getattr(r, key) for r in result.per_seed) > 0, key
    for per_seed in result.per_seed:
        got = recompute_from_trace(trace, per_seed.seed, cfg, track)
        for key in ("cav_cav", "cav_slow", "slow_into_cav", "road_departures", "collisions", "lane_changes"):
            assert got[key] == getattr(per_seed, key), (per_seed.seed, key)
        for key in ("mean_speed", "background_speed"):
            assert got[key] == pytest.approx(getattr(per_seed, key), rel=1e-12), key
        assert per_seed.respawns >= per_seed.road_departures


def test_json_schema(tmp_path):
    result = evaluate("rule", ScenarioConfig(), [2, 3], steps=100, progress=False)
    data = json.loads(json.dumps(result.to_dict()))  # JSON-serialisable as written
    assert {"controller", "backbone", "steps", "seeds", "scenario", "per_seed", "summary"} <= set(data)
    assert (
        data["controller"] == "rule" and data["backbone"] is None and data["steps"] == 100 and data["seeds"] == [2, 3]
    )
    assert data["scenario"]["n_cavs"] == 6 and data["scenario"]["dt"] == 0.1
    assert [r["seed"] for r in data["per_seed"]] == [2, 3]
    for r in data["per_seed"]:
        assert PER_SEED_KEYS <= set(r)
        assert r["collisions"] == r["cav_cav"] + r["cav_slow"] + r["road_departures"]
        assert r["min_gap"] is None or r["min_gap"] > 0.0
    assert SUMMARY_KEYS <= set(data["summary"])
    col = np.array([r["collisions"] for r in data["per_seed"]])
    assert data["summary"]["collisions_avg"] == col.mean() and data["summary"]["collisions_std"] == col.std(ddof=0)
    assert EvaluationResult.from_dict(data).to_dict() == data
    lc = np.mean([r["lane_changes"] for r in data["per_seed"]])
    assert data["summary"]["lane_changes_per_cav_per_min"] == pytest.approx(lc / 6 / (100 * 0.1 / 60))


def test_same_seed_gives_identical_numbers_and_traces(tmp_path):
    runs = []
    for k in range(2):
        trace = tmp_path / f"t{k}.csv"
        data = evaluate("rule", ScenarioConfig(), [5], steps=250, trace_path=trace, progress=False).to_dict()
        for r in data["per_seed"]:
            for key in TIMING_FIELDS:
                r.pop(key)
        data["summary"].pop("decide_ms"), data["summary"].pop("steps_per_s")
        runs.append((data, trace.read_bytes()))
    assert runs[0][0] == runs[1][0]
    assert runs[0][1] == runs[1][1]


def test_trace_columns_and_units(tmp_path):
    path = tmp_path / "t.csv"
    evaluate("rule", ScenarioConfig(n_cavs=2, n_slow=1), [0], steps=20, trace_path=path, progress=False)
    header = path.read_text().splitlines()[0]
    assert tuple(header.split(",")) == TRACE_COLUMNS
    trace = read_trace(path)
    assert set(trace.kind) == {"cav", "slow"} and set(trace.veh_id) == {"cav0", "cav1", "slow0"}
    assert np.array_equal(np.unique(trace.step), np.arange(1, 21))
    assert np.allclose(trace.time, trace.step * 0.1)
    assert np.all((trace.x > 0) & (trace.x < 4.5) & (trace.y > 0) & (trace.y < 4.0))  # lab metres, not SUMO's x10
    assert set(trace.lane) <= {0, 1} and set(trace.target_lane) <= {0, 1}
    assert not list(tmp_path.glob(".*tmp*"))


def test_failed_run_leaves_no_trace(tmp_path, monkeypatch):
    path = tmp_path / "t.csv"

    def boom(self, snap):
        raise RuntimeError("controller failed")

    monkeypatch.setattr(RuleController, "act", boom)
    with pytest.raises(RuntimeError):
        evaluate("rule", ScenarioConfig(), [0], steps=10, trace_path=path, progress=False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name, model", [("sumo-lc2013", "LC2013"), ("sumo-sl2015", "SL2015")])
def test_sumo_lane_change_baselines_overtake_without_collisions(name, model):
    result = evaluate(name, ScenarioConfig(), [1], steps=500, progress=False)
    (r,) = result.per_seed
    assert r.collisions == 0
    assert r.lane_changes > 0  # SUMO's model overtakes the slow vehicles
    assert r.mean_speed > 0.6  # slow vehicles drive 0.2-0.4 m/s
    assert (result.lateral_resolution_used is not None) == (model == "SL2015")


@pytest.mark.parametrize("seed", [2, 3])  # on seed 2 SUMO's own insertion would delay three CAVs
def test_every_controller_meets_the_same_traffic(seed):
    starts = {}
    for model in (None, "LC2013", "SL2015"):
        with CoSimulation(ScenarioConfig(), cav_lane_change_model=model) as sim:
            snap = sim.reset(seed)
            starts[model] = snap
    ref = starts[None]
    for model in ("LC2013", "SL2015"):
        snap = starts[model]
        n = ref.n_cavs
        assert np.allclose(snap.xy[n:], ref.xy[n:], atol=1e-3)  # slow vehicles: same places
        assert np.array_equal(snap.lane, ref.lane)  # every vehicle in the same lane
        assert np.allclose(snap.s[:n], ref.s[:n], atol=0.02)  # CAVs where the bicycle-model CAVs start
        assert np.allclose(snap.speed[n:], ref.speed[n:])


def test_hesitation_counts_a_reverted_decision():
    with CoSimulation(ScenarioConfig(n_cavs=1, n_slow=0)) as sim:
        snap = sim.reset(0)
        metrics = EpisodeMetrics(
            0, 10, snap, sim.track.lane_lengths, sim.track.lane_centre_offset, 0.1, sim.track.length
        )
        from comocavs_sumo.sim.collisions import CollisionEvents

        for step, lane in enumerate(
            [0, 1, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0], start=1
        ):  # 1->0 after 1 step: hesitation; 0->1->0 after 5: not
            metrics.update(step, snap, CollisionEvents(), np.array([lane]))
        assert HESITATION_WINDOW == 3
        assert metrics.result.hesitations == 1


def test_worker_processes_give_identical_numbers_and_traces(tmp_path):
    runs = []
    for workers in (1, 2):
        trace = tmp_path / f"t{workers}.csv"
        data = evaluate(
            "rule", ScenarioConfig(), [0, 3, 5], steps=150, trace_path=trace, progress=False, workers=workers
        ).to_dict()
        for r in data["per_seed"]:
            for key in TIMING_FIELDS:
                r.pop(key)
        for key in ("decide_ms", "steps_per_s"):
            data["summary"].pop(key)
        runs.append((data, trace.read_bytes()))
    assert runs[0][0] == runs[1][0]
    assert runs[0][1] == runs[1][1]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no trace parts left behind


@pytest.mark.parametrize("controller", ["cdgmp", "sumo-lc2013"])
def test_regimes_split_all_cav_time_and_recompose_the_mean_speed(controller):
    """Every CAV step is in exactly one regime, so the shares sum to 1 and the regimes' speeds, weighted by their
    shares, give back the mean speed; only a controller with a shield has shield figures."""
    result = evaluate(controller, ScenarioConfig(), [1, 4], steps=300, progress=False)
    for r in [*result.per_seed, None]:
        share = result.summary()["regime_share"] if r is None else r.regime_share
        speed = result.summary()["regime_speed"] if r is None else r.regime_speed
        mean = result.summary()["mean_speed"] if r is None else r.mean_speed
        assert list(share) == list(REGIMES) and sum(share.values()) == pytest.approx(1.0)
        assert sum(share[k] * (speed[k] or 0.0) for k in REGIMES) == pytest.approx(mean, rel=1e-9)
    s = result.summary()
    assert s["regime_share"]["free_road"] > 0.3 and s["regime_share"]["changing_lanes"] > 0.0
    if controller == "cdgmp":  # the default (taught) stack's shield caps at the safe speed, with no lane-change cap
        assert s["shield_capped_by_safe_speed"] > 0.0 and s["shield_capped_by_lane_change_speed"] == 0.0
        assert s["regime_share"]["shield_capped"] > 0.0
    else:
        assert s["shield_capped_by_safe_speed"] == s["shield_vetoes_avg"] == s["regime_share"]["shield_capped"] == 0
    data = result.to_dict()
    assert set(data["per_seed"][0]["regime_share"]) == set(REGIMES)
    assert EvaluationResult.from_dict(data).summary() == s
