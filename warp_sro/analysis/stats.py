"""Every statistic the project reports, defined once: means over seeds, standard errors, paired
differences, the "clear difference" rule, and how a mean and its error are written.

One convention for a single seed: a standard error (or deviation, or interval) needs at least two
seeds, so with one it is ``None`` (JSON null; written "1 seed" in tables), never 0 and never NaN.

Intervals are 95 % intervals as the field reports them (Agarwal et al., NeurIPS 2021, "Deep RL at
the edge of the statistical precipice"): a Student-t interval of a mean at n - 1 degrees of freedom
(``t_interval``: the quantile of ``scipy.stats.t.ppf``, 2.78 at 4 d.o.f., not 2; at 95 % and up to
1,000 d.o.f. read from ``warp_sro.analysis.t_table``, so that a run does not import ``scipy.stats`` for it), the
interquartile mean (``iqm``: ``scipy.stats.trim_mean`` with 25 % cut at each end, which is what
rliable's ``aggregate_iqm`` computes), and stratified bootstrap intervals, probability of
improvement and performance profiles in ``warp_sro.analysis.bootstrap``. NumPy and SciPy only (rliable is
not a dependency: it pulls in arch, pandas and statsmodels; tests compare against it where it
imports). A module below the algorithms, so that every layer may use it.
"""

from __future__ import annotations

import math

import numpy as np

from warp_sro.analysis import t_table

LEVEL = 0.95  # every interval's coverage


def scipy_stats():
    """``scipy.stats``, imported on first use: its import takes about 1.3 s, and most runs (evaluate,
    reproduce, a sweep's trials) never need it."""
    from scipy import stats

    return stats


def _values(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64).ravel()
    return x


def mean(x) -> float:
    """The mean (NaN for no values)."""
    x = _values(x)
    return float(x.mean()) if x.size else float("nan")


def se(x) -> float | None:
    """Standard error of the mean: s.d. (ddof = 1) / sqrt(n); None for fewer than two values."""
    x = _values(x)
    return float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else None


def sd(x) -> float | None:
    """Sample standard deviation (ddof = 1); None for fewer than two values."""
    x = _values(x)
    return float(x.std(ddof=1)) if x.size > 1 else None


def mean_se(x) -> dict:
    """Over seeds: {"mean", "se", "per_seed"}."""
    x = _values(x)
    return {"mean": float(x.mean()), "se": se(x), "per_seed": x.tolist()}


def mean_sd(x) -> dict:
    """Over seeds: {"per_seed", "mean", "sd"} (the spread of seeds, not the error of the mean)."""
    x = _values(x)
    return {"per_seed": x.tolist(), "mean": float(x.mean()), "sd": sd(x)}


def summary(x) -> tuple[float, float | None, int]:
    """(mean, standard error, n) of the finite values; (NaN, None, 0) when there are none."""
    x = _values(x)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), None, 0
    return float(x.mean()), se(x), int(x.size)


def paired(a, b) -> dict:
    """a - b per seed (the same seeds and pairs on both sides): {"mean", "se", "n", "per_seed"}
    (its Student-t interval: ``t_interval(d["per_seed"])``)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"paired differences need the same seeds on both sides (got {a.shape} and {b.shape})")
    d = a - b
    return {"mean": float(d.mean()), "se": se(d), "n": int(d.size), "per_seed": d.tolist()}


def clear(mean: float, err: float | None) -> bool:
    """The earlier rule of a clear difference: |mean| > 2 standard errors (never with one seed).
    Verdicts now come from ``t_interval`` (``excludes_zero``); this one is kept to say which
    verdicts the change of rule moves."""
    return err is not None and math.isfinite(mean) and abs(mean) > 2 * err


def t_quantile(n: int, level: float = LEVEL) -> float | None:
    """The two-sided Student-t quantile for a mean of n values (n - 1 degrees of freedom): 2.776 for
    n = 5 at 95 %; None for fewer than two values."""
    if n < 2:
        return None
    if level == t_table.LEVEL and n - 1 <= len(t_table.T975):
        return t_table.T975[n - 2]  # scipy.stats.t.ppf's value, without importing scipy.stats (1.3 s)
    return float(scipy_stats().t.ppf(0.5 + level / 2, n - 1))


def t_interval(x, level: float = LEVEL) -> tuple[float, float] | None:
    """(low, high): mean ± t_{n-1} · s.e., the Student-t interval of the mean; None for fewer than two
    values."""
    x = _values(x)
    if x.size < 2:
        return None
    m, h = float(x.mean()), t_quantile(x.size, level) * se(x)
    return m - h, m + h


def interval_of(mean: float, err: float | None, n: int, level: float = LEVEL) -> tuple[float, float] | None:
    """The Student-t interval from a mean, its standard error and n (the values themselves not at
    hand); None for fewer than two values or no error."""
    if err is None or n < 2 or not math.isfinite(mean):
        return None
    h = t_quantile(n, level) * err
    return mean - h, mean + h


def excludes_zero(ci: tuple[float, float] | None) -> int:
    """+1 when the interval lies above 0, -1 when below, 0 when it holds 0 (or there is none)."""
    if ci is None:
        return 0
    return 1 if ci[0] > 0 else -1 if ci[1] < 0 else 0


def iqm(x) -> float:
    """Interquartile mean: the mean of the middle 50 % (``scipy.stats.trim_mean(x, 0.25)``, as
    rliable's ``aggregate_iqm``); NaN for no values."""
    x = _values(x)
    return float(scipy_stats().trim_mean(x, 0.25)) if x.size else float("nan")


def decimals(err: float | None, mean: float | None = None) -> int:
    """Decimals that show a standard error to about two significant digits (without one: three
    significant digits of the mean, or 3)."""
    if err is not None and math.isfinite(err) and err > 0:
        return int(min(6, max(0, 1 - math.floor(math.log10(err)))))
    a = abs(mean) if mean is not None else 0.0
    return 3 if a == 0 or not math.isfinite(a) else int(min(6, max(0, 2 - math.floor(math.log10(a)))))


def fmt(mean: float, err: float | None, n: int | None = None, sign: bool = False, digits: int | None = None) -> str:
    """``0.812 ± 0.034`` (decimals from the error unless ``digits``); one seed: ``0.812 (1 seed)``;
    no value: ``-``. ``sign``: ``+0.812``."""
    if n == 0 or mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "-"
    plus = "+" if sign else ""
    if err is None or (n is not None and n < 2):
        d = decimals(None, mean) if digits is None else digits
        return f"{mean:{plus}.{d}f} (1 seed)"
    if err == 0:
        return f"{mean:{plus}.4g} ± 0"
    d = decimals(err, mean) if digits is None else digits
    return f"{mean:{plus}.{d}f} ± {err:.{d}f}"


def fmt_ci(point: float, ci: tuple[float, float] | None, n: int | None = None, digits: int | None = None) -> str:
    """``0.812 [0.790, 0.834]`` (a point and its interval; decimals from the interval's half width
    unless ``digits``); no interval (one seed): ``0.812 (1 seed)``; no value: ``-``."""
    if n == 0 or point is None or (isinstance(point, float) and math.isnan(point)):
        return "-"
    if ci is None:
        return fmt(point, None, 1, digits=digits)
    d = decimals((ci[1] - ci[0]) / 4, point) if digits is None else digits
    return f"{point:.{d}f} [{ci[0]:.{d}f}, {ci[1]:.{d}f}]"


def mean_band(y) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-seed curves y (seeds, n) (or one curve (n,)) -> (mean (n,), standard error (n,)), each
    point's from ``stats.mean_se`` over the seeds; the error is None with one seed."""
    y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    cols = [mean_se(y[:, t]) for t in range(y.shape[1])]
    mean = np.array([c["mean"] for c in cols])
    if len(y) < 2:
        return mean, None
    return mean, np.array([c["se"] for c in cols], dtype=np.float64)
