"""Intervals and probabilities of improvement: the numbers rliable itself gives on the same per-run values.

The project computes them in numpy (rliable's import costs seconds); rliable is the reference here, to the last bit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics

from comocavs_sumo.base.paths import SOURCE_ROOT
from comocavs_sumo.evaluation import statistics as st
from comocavs_sumo.evaluation.results import EvaluationResult


def rliable_directly(scores, func) -> tuple[float, float, float]:
    np.random.seed(st.BOOTSTRAP_SEED)  # rliable 1.2 resamples from numpy's global generator
    point, ci = rly.get_interval_estimates({"x": scores}, func, reps=st.BOOTSTRAP_REPS)
    return float(np.ravel(point["x"])[0]), float(np.ravel(ci["x"])[0]), float(np.ravel(ci["x"])[1])


def test_probability_of_improvement_is_rliables_to_the_last_bit():
    rng = np.random.default_rng(3)
    for trial in range(200):
        runs_x, runs_y, tasks = rng.integers(1, 9, 3)
        x = rng.integers(0, 4, (runs_x, tasks)) / 3.0  # few values: many ties
        y = x.copy() if trial % 4 == 0 else rng.integers(0, 4, (runs_y, tasks)) / 3.0
        assert st.probability_of_improvement(x, y) == metrics.probability_of_improvement(x, y)


def test_intervals_are_rliables_on_the_same_runs():
    rng = np.random.default_rng(0)
    x, y = rng.random((6, 3)), rng.random((6, 3)) + 0.2
    mean = st.mean_interval(x)
    assert (mean.value, mean.low, mean.high) == rliable_directly(x, lambda s: np.array([metrics.aggregate_mean(s)]))
    iqm = st.iqm_interval(x)
    assert (iqm.value, iqm.low, iqm.high) == rliable_directly(x, lambda s: np.array([metrics.aggregate_iqm(s)]))
    p = st.improvement_probability(y[:, :1], x[:, :1])  # rliable's own metric is slow: one task
    expected = rliable_directly([y[:, :1], x[:, :1]], lambda a, b: np.array([metrics.probability_of_improvement(a, b)]))
    assert (p.value, p.low, p.high) == expected
    assert mean.n_runs == 18 and p.n_runs == 6


def test_the_numpy_bootstrap_is_rliables_on_random_cases():
    """Random shapes and values, ties and a single run included: every point and bound equal to rliable's."""
    rng = np.random.default_rng(11)
    for trial in range(12):
        runs, tasks = int(rng.integers(1, 10)), int(rng.integers(1, 5))
        x = rng.integers(0, 5, (runs, tasks)) / 4.0 if trial % 3 == 0 else rng.normal(0.7, 0.2, (runs, tasks))
        y = rng.normal(0.6, 0.2, (int(rng.integers(1, 10)), tasks))
        for ours, func in (
            (st.mean_interval(x), metrics.aggregate_mean),
            (st.iqm_interval(x), metrics.aggregate_iqm),
        ):
            assert (ours.value, ours.low, ours.high) == rliable_directly(x, lambda s, f=func: np.array([f(s)]))
        p = st.improvement_probability(x, y)
        reference = rliable_directly([x, y], lambda a, b: np.array([st.probability_of_improvement(a, b)]))
        assert (p.value, p.low, p.high) == reference
    taus = np.linspace(0.0, 1.2, 7)
    scores = {"a": rng.random((6, 3)), "b": rng.random((12, 3))}
    profiles, intervals = st.performance_profiles(scores, taus)
    for name, values in scores.items():  # each method's bootstrap drawn from the seed (not one stream for all)
        np.random.seed(st.BOOTSTRAP_SEED)
        expected, expected_ci = rly.create_performance_profile({name: values}, taus, reps=st.BOOTSTRAP_REPS)
        assert np.array_equal(profiles[name], expected[name]) and np.array_equal(intervals[name], expected_ci[name])


def test_a_controller_against_itself_is_not_distinguishable():
    speeds = [0.81, 0.77, 0.92, 0.66, 0.74, 0.70]
    p = st.improvement_probability(speeds, speeds)
    assert p.value == 0.5 and p.low < 0.5 < p.high
    assert "not distinguishable" in st.improvement_statement("a", "a", "mean speed", p)
    faster = st.improvement_probability([s + 0.5 for s in speeds], speeds)
    assert faster.value == 1.0 and faster.excludes(0.5)
    assert st.improvement_statement("b", "a", "mean speed", faster).startswith("b has higher mean speed than a")


def test_the_same_runs_give_the_same_interval_whatever_ran_before():
    values = [0.0, 1.0, 0.0, 2.0, 0.0, 0.0]
    first = st.mean_interval(values)
    st._cached.cache_clear()
    st.mean_interval(np.random.default_rng(1).random(6))  # another bootstrap in between
    assert st.mean_interval(values) == first
    np.random.seed(7)
    drawn = np.random.random()
    np.random.seed(7)
    st._cached.cache_clear()
    st.mean_interval(values)
    assert np.random.random() == drawn  # numpy's global generator is given back its state
    assert st.mean_interval([0.0] * 6) == st.Interval(0.0, 0.0, 0.0, 6)


def test_every_result_carries_its_runs_intervals(tmp_path):
    data = json.loads((SOURCE_ROOT / "training" / "reports" / "baselines.json").read_text())
    for entry in data["results"]:
        result = EvaluationResult.from_dict(entry)
        summary = result.summary()
        collisions = [r.collisions for r in result.per_seed]
        assert summary["runs"] == len(collisions) == 6
        assert summary["collision_free_share"] == np.mean([c == 0 for c in collisions])
        expected = st.mean_interval(collisions)
        assert summary["collisions_ci"] == [expected.low, expected.high]
        assert summary["mean_speed_ci"][0] <= summary["mean_speed"] <= summary["mean_speed_ci"][1]


def test_scores_must_have_runs_and_tasks():
    with pytest.raises(ValueError, match="runs, tasks"):
        st.mean_interval([])
    with pytest.raises(ValueError, match="same tasks"):
        st.improvement_probability(np.zeros((3, 2)), np.zeros((3, 1)))


def test_the_committed_suites_intervals_are_re_derived_from_its_runs():
    """Every interval and probability of the default suite's report (its aggregates, every cell, every scenario's
    P(faster)) computed again from the report's runs: the same JSON, timings aside."""
    from types import SimpleNamespace

    from timings import without_timings

    from comocavs_sumo.evaluation.suite import Suite

    data = json.loads((SOURCE_ROOT / "training" / "reports" / "suite.json").read_text())
    scenarios, labels = list(data["scenarios"]), list(data["aggregate"])
    results = {
        s: {label: EvaluationResult.from_dict(data["scenarios"][s]["results"][label]) for label in labels}
        for s in scenarios
    }
    entries = [SimpleNamespace(label=label, controller=results[scenarios[0]][label].controller) for label in labels]
    again = Suite(data["seeds"], data["steps"], scenarios, entries, results, data["reference"]).to_dict()
    assert json.dumps(without_timings(again), sort_keys=True) == json.dumps(without_timings(data), sort_keys=True)
