"""Interval estimates over runs, as Agarwal et al. (NeurIPS 2021) recommend: the stratified percentile bootstrap of
their library ``rliable``, computed here in numpy.

A *run* is one evaluation seed of one policy (of one training seed, where several were trained), and a *task* one
scenario. Scores are arrays of shape (runs, tasks); the bootstrap resamples runs within each task (stratified).

The definitions are rliable 1.2's (``library.get_interval_estimates`` with its defaults, method "percentile", over
``arch``'s bootstrap classes), and so are the numbers, to the last bit (``tests/evaluation/test_statistics.py``
compares them with rliable itself, which stays the tests' reference): the same resamples, drawn as rliable draws them
(``np.random.choice`` of run indices, one array per resample and input, from a legacy ``RandomState``), the same
statistic on each, the same percentiles. Importing rliable costs 2-3 s (arch, statsmodels, scipy.stats), which every
command that prints an interval paid before the first number. Every estimate draws from a generator seeded alike, so
the same per-run values give the same interval whatever was computed before (the project's outputs are
deterministic); numpy's global generator is not touched.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

CONFIDENCE = 0.95
"""Coverage of every interval."""
BOOTSTRAP_REPS = 2000
"""Bootstrap replications per interval (rliable's default for performance profiles; 0.1-0.2 s an interval here)."""
BOOTSTRAP_SEED = 0


@dataclass(frozen=True)
class Interval:
    """A point estimate with its 95 % stratified bootstrap confidence interval over ``n_runs`` runs (all tasks
    together: 6 seeds of 8 scenarios are 48)."""

    value: float
    low: float
    high: float
    n_runs: int

    def to_dict(self) -> dict[str, float | int]:
        return {"value": self.value, "low": self.low, "high": self.high, "n_runs": self.n_runs}

    def text(self, digits: int = 2) -> str:
        """``value [low, high]``, as the Markdown tables show it."""
        return f"{self.value:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"

    def excludes(self, value: float) -> bool:
        """Whether ``value`` lies outside the interval (the difference from it is distinguishable)."""
        return value < self.low or value > self.high


def _runs_by_task(scores: np.ndarray | list[float]) -> np.ndarray:
    values = np.asarray(scores, dtype=float)
    if values.ndim == 1:
        values = values[:, None]  # one task
    if values.ndim != 2 or values.shape[0] == 0 or values.shape[1] == 0:
        raise ValueError(f"scores must be (runs, tasks) with at least one of each; got shape {values.shape}")
    return values


def _percentile_interval(
    scores: tuple[np.ndarray, ...], func: Callable[..., np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """The point estimate of ``func`` (values of shape (k,)) over one method's scores (one array) or a pair of
    independently resampled ones (two), and its (2, k) percentile interval: rliable's ``get_interval_estimates``."""
    rng = np.random.RandomState(BOOTSTRAP_SEED)
    columns = [np.arange(s.shape[1])[None, :] for s in scores]  # each run resampled within its own task
    point = np.atleast_1d(func(*scores))
    results = np.zeros((BOOTSTRAP_REPS, point.shape[0]))
    for rep in range(BOOTSTRAP_REPS):
        resampled = [s[rng.choice(s.shape[0], s.shape, replace=True), c] for s, c in zip(scores, columns, strict=True)]
        results[rep] = func(*resampled)
    alpha = (1.0 - CONFIDENCE) / 2  # arch's percentiles, computed as it computes them
    percentiles = [100 * alpha, 100 * (1.0 - alpha)]
    interval = np.array([np.percentile(results[:, i], percentiles) for i in range(point.shape[0])]).T
    return point, interval


def aggregate_mean(scores: np.ndarray) -> float:
    """The mean of the per-task means (rliable's ``metrics.aggregate_mean``)."""
    return np.mean(np.mean(scores, axis=0), axis=0)


def aggregate_iqm(scores: np.ndarray) -> float:
    """The interquartile mean of all runs and tasks: the mean of the middle 50 % (rliable's ``metrics.aggregate_iqm``,
    scipy's ``trim_mean(scores, 0.25, axis=None)``, computed as scipy computes it)."""
    values = np.ravel(scores)
    cut = int(0.25 * values.shape[0])
    kept = np.partition(values, (cut, values.shape[0] - cut - 1))[cut : values.shape[0] - cut]
    return np.mean(kept)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's ``metrics.probability_of_improvement`` (the same number to the last bit, tested), vectorised: P(X > Y)
    per task is the Mann-Whitney U of X over Y, divided by the number of pairs, ties counting half; averaged over
    tasks. rliable calls scipy's Mann-Whitney test for U, which also computes an exact p-value nobody reads here: 60x
    slower, and a bootstrap calls it 2,000 times per task."""
    a, b = x[:, None, :], y[None, :, :]
    u = (a > b).sum(axis=(0, 1)) + 0.5 * (a == b).sum(axis=(0, 1))
    per_task = u / (x.shape[0] * y.shape[0])
    if x.shape == y.shape:
        per_task = np.where(np.all(x == y, axis=0), 0.5, per_task)  # rliable's rule for identical runs
    return np.mean(per_task.tolist())


@lru_cache(maxsize=4096)
def _cached(kind: str, shape: tuple[int, ...], values: tuple[float, ...], other: tuple[float, ...]) -> Interval:
    scores = np.array(values).reshape(shape)
    if kind == "mean":
        point, ci = _percentile_interval((scores,), lambda s: np.array([aggregate_mean(s)]))
    elif kind == "iqm":
        point, ci = _percentile_interval((scores,), lambda s: np.array([aggregate_iqm(s)]))
    else:  # "improvement"
        y = np.array(other).reshape(-1, shape[1])
        point, ci = _percentile_interval((scores, y), lambda a, b: np.array([probability_of_improvement(a, b)]))
    return Interval(float(point[0]), float(ci[0, 0]), float(ci[1, 0]), shape[0] * shape[1])


def mean_interval(scores: np.ndarray | list[float]) -> Interval:
    """Mean over all runs and tasks (each task weighted alike) with its interval."""
    values = _runs_by_task(scores)
    return _cached("mean", values.shape, tuple(values.ravel().tolist()), ())


def iqm_interval(scores: np.ndarray | list[float]) -> Interval:
    """Interquartile mean over all runs and tasks (the mean of the middle 50 %) with its interval."""
    values = _runs_by_task(scores)
    return _cached("iqm", values.shape, tuple(values.ravel().tolist()), ())


def improvement_probability(x: np.ndarray | list[float], y: np.ndarray | list[float]) -> Interval:
    """P(X > Y): the chance that a run of X scores higher than a run of Y on the same task (ties count half),
    averaged over tasks, with its interval (runs of X and of Y resampled independently within each task)."""
    a, b = _runs_by_task(x), _runs_by_task(y)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"X and Y must be scored on the same tasks: {a.shape[1]} against {b.shape[1]}")
    return _cached("improvement", a.shape, tuple(a.ravel().tolist()), tuple(b.ravel().tolist()))


def performance_profiles(
    scores: Mapping[str, np.ndarray], taus: np.ndarray
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per method, the share of its runs (over all tasks) that score above each of ``taus``, and the (2, len(taus))
    interval of each share."""
    profiles, intervals = {}, {}
    for name, values in scores.items():
        runs = _runs_by_task(values)
        point, ci = _percentile_interval((runs,), lambda s: np.array([np.mean(s > tau) for tau in taus]))
        profiles[name], intervals[name] = point, ci
    return profiles, intervals


def improvement_statement(x: str, y: str, quantity: str, probability: Interval) -> str:
    """One sentence from P(X > Y): whether X's ``quantity`` is higher or lower than Y's, or not distinguishable
    (the interval contains 0.5)."""
    p = f"P({x} > {y}) = {probability.text()}"
    if not probability.excludes(0.5):
        return f"{x} and {y} are not distinguishable on {quantity} ({p}, over {probability.n_runs} runs)"
    word = "higher" if probability.value > 0.5 else "lower"
    return f"{x} has {word} {quantity} than {y} ({p}, over {probability.n_runs} runs)"
