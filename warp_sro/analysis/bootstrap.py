"""Stratified bootstrap statistics, as rliable defines them (Agarwal et al., NeurIPS 2021): the
mean and the interquartile mean with 95 % percentile intervals, the probability of improvement
P(X > Y) and performance profiles.

Scores come in strata (tasks: grids, or whatever a caller groups by), each a 1-D array of runs
(seeds): ``scores`` is one 1-D array (one stratum), a 2-D array (runs, tasks) (rliable's layout:
a stratum per column) or a list of 1-D arrays (strata of any sizes). A bootstrap replicate
resamples the runs of every stratum with replacement, within the stratum, as rliable's
``StratifiedBootstrap`` does; ``reps`` replicates from ``numpy.random.default_rng(seed)`` (a fixed
seed: the same scores give the same interval). The interval is the 2.5th and 97.5th percentiles
of the replicates (rliable's default "percentile" method).

Aggregates, as rliable's ``metrics``: the mean is the mean over strata of each stratum's mean run
(the pooled mean when the strata are of equal size); the IQM is the trimmed mean (25 % at each end)
of all runs pooled. One convention for a single run per stratum: no interval (``None``), never NaN.
NumPy and SciPy only (``warp_sro.analysis.stats``), a base module that every layer may use.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from warp_sro.analysis.stats import LEVEL, scipy_stats

REPS = 2000  # bootstrap replicates (rliable's default)
SEED = 0  # the bootstrap's random seed
STATISTICS = ("mean", "iqm")


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A point estimate and its 95 % interval (low, high: None where there is none), from n runs."""

    point: float
    low: float | None
    high: float | None
    n: int

    @property
    def ci(self) -> tuple[float, float] | None:
        """(low, high), or None where there is no interval."""
        return None if self.low is None else (self.low, self.high)


def strata(scores) -> list[np.ndarray]:
    """The scores as a list of 1-D float arrays of finite values, one per stratum (empty ones dropped)."""
    if isinstance(scores, np.ndarray) and scores.ndim == 2:
        scores = list(scores.T)
    elif isinstance(scores, np.ndarray) or (len(scores) and np.isscalar(scores[0])):
        scores = [scores]
    out = [np.asarray(s, dtype=np.float64).ravel() for s in scores]
    return [s[np.isfinite(s)] for s in out if np.isfinite(s).any()]


def _resample(groups: list[np.ndarray], reps: int, rng) -> list[np.ndarray]:
    """Each stratum's runs resampled with replacement: (reps, n) per stratum."""
    return [g[rng.integers(0, g.size, (reps, g.size))] for g in groups]


def _aggregate(groups: list[np.ndarray], statistic: str) -> np.ndarray:
    """The statistic over strata given as (reps, n) arrays: (reps,)."""
    if statistic == "mean":
        return np.mean([g.mean(axis=1) for g in groups], axis=0)
    if statistic == "iqm":
        return scipy_stats().trim_mean(np.concatenate(groups, axis=1), 0.25, axis=1)
    raise ValueError(f"statistic {statistic!r}: choose one of {', '.join(STATISTICS)}")


def _interval(replicates: np.ndarray, level: float) -> tuple[float, float]:
    lo, hi = np.percentile(replicates, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def estimate(scores, statistic: str = "iqm", reps: int = REPS, seed: int = SEED, level: float = LEVEL) -> Estimate:
    """The mean or IQM of the scores with its stratified bootstrap interval (NaN and no interval
    for no scores; no interval where no stratum has two runs)."""
    groups = strata(scores)
    n = sum(g.size for g in groups)
    if n == 0:
        return Estimate(float("nan"), None, None, 0)
    point = float(_aggregate([g[None, :] for g in groups], statistic)[0])
    if max(g.size for g in groups) < 2:
        return Estimate(point, None, None, n)
    lo, hi = _interval(_aggregate(_resample(groups, reps, np.random.default_rng(seed)), statistic), level)
    return Estimate(point, lo, hi, n)


def _improvement(xs: list[np.ndarray], ys: list[np.ndarray]) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 per replicate (the Mann-Whitney U over n m), averaged over strata:
    (reps,) from (reps, n) and (reps, m) arrays."""
    per = []
    for x, y in zip(xs, ys):
        gt = (x[:, :, None] > y[:, None, :]).mean(axis=(1, 2))
        eq = (x[:, :, None] == y[:, None, :]).mean(axis=(1, 2))
        per.append(gt + 0.5 * eq)
    return np.mean(per, axis=0)


def improvement(x, y, reps: int = REPS, seed: int = SEED, level: float = LEVEL) -> Estimate:
    """The probability of improvement of X over Y: P(X > Y) (ties count a half) of a run of X against
    a run of Y of the same stratum, averaged over strata (rliable's ``probability_of_improvement``),
    with its stratified bootstrap interval (X and Y resampled independently). x, y: scores with
    the same strata."""
    xs, ys = strata(x), strata(y)
    if len(xs) != len(ys):
        raise ValueError(f"probability of improvement: {len(xs)} strata of X, {len(ys)} of Y")
    n = sum(g.size for g in xs) + sum(g.size for g in ys)
    if not xs:
        return Estimate(float("nan"), None, None, 0)
    point = float(_improvement([g[None, :] for g in xs], [g[None, :] for g in ys])[0])
    if max(g.size for g in xs + ys) < 2:
        return Estimate(point, None, None, n)
    rng = np.random.default_rng(seed)
    lo, hi = _interval(_improvement(_resample(xs, reps, rng), _resample(ys, reps, rng)), level)
    return Estimate(point, lo, hi, n)


def _profile(groups: list[np.ndarray], taus: np.ndarray) -> np.ndarray:
    """(reps, len(taus)): the fraction of each stratum's runs above tau, averaged over strata."""
    return np.mean([(g[:, :, None] > taus[None, None, :]).mean(axis=1) for g in groups], axis=0)


def profile(scores, taus, reps: int = REPS, seed: int = SEED, level: float = LEVEL) -> dict:
    """The performance profile: for each tau the fraction of runs with a score above tau (averaged
    over strata, as rliable's ``run_score_distribution``), with its stratified bootstrap band:
    {"tau", "fraction", "low", "high"} (arrays; low and high None where no stratum has two runs)."""
    taus = np.asarray(taus, dtype=np.float64).ravel()
    groups = strata(scores)
    if not groups:
        nan = np.full(taus.shape, np.nan)
        return {"tau": taus, "fraction": nan, "low": None, "high": None}
    frac = _profile([g[None, :] for g in groups], taus)[0]
    if max(g.size for g in groups) < 2:
        return {"tau": taus, "fraction": frac, "low": None, "high": None}
    reps_ = _profile(_resample(groups, reps, np.random.default_rng(seed)), taus)
    lo, hi = np.percentile(reps_, [50 * (1 - level), 50 * (1 + level)], axis=0)
    return {"tau": taus, "fraction": frac, "low": lo, "high": hi}


def paired_interval(a, b, reps: int = REPS, seed: int = SEED, level: float = LEVEL) -> Estimate:
    """The mean of the per-seed differences a - b with its bootstrap interval (the seeds resampled:
    one stratum); beside ``stats.t_interval`` of the same differences."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return estimate(d, "mean", reps, seed, level)
