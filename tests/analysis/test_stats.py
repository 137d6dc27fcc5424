"""warp_sro.analysis.stats on hand-computed cases: means, standard errors and deviations (None with one
seed, never 0 or NaN), paired differences, the clear-difference rule, decimals and the written form."""

import math

import pytest

from warp_sro.analysis import stats


def test_mean_se_and_mean_sd_by_hand():
    # [1, 2, 3]: mean 2, sd (ddof 1) = sqrt((1 + 0 + 1) / 2) = 1, se = 1 / sqrt(3)
    assert stats.mean_se([1, 2, 3]) == {"mean": 2.0, "se": pytest.approx(0.5773502691896258, abs=1e-15),
                                        "per_seed": [1.0, 2.0, 3.0]}
    assert stats.mean_sd([1, 2, 3]) == {"per_seed": [1.0, 2.0, 3.0], "mean": 2.0, "sd": 1.0}
    assert list(stats.mean_se([1, 2, 3])) == ["mean", "se", "per_seed"]  # the keys' order, as summary.json has them
    assert list(stats.mean_sd([1, 2, 3])) == ["per_seed", "mean", "sd"]
    assert stats.se([2.0, 4.0]) == 1.0 and stats.sd([2.0, 4.0]) == pytest.approx(math.sqrt(2))
    assert stats.mean([1, 2, 3, 4]) == 2.5 and math.isnan(stats.mean([]))


def test_one_seed_has_no_error():
    assert stats.mean_se([0.7]) == {"mean": 0.7, "se": None, "per_seed": [0.7]}
    assert stats.mean_sd([0.7])["sd"] is None
    assert stats.se([0.7]) is None and stats.sd([0.7]) is None and stats.se([]) is None


def test_summary_drops_what_is_not_finite():
    assert stats.summary([1.0, float("nan"), 3.0, float("inf")]) == (2.0, pytest.approx(1.0), 2)
    assert stats.summary([4.0]) == (4.0, None, 1)
    mean, se, n = stats.summary([])
    assert math.isnan(mean) and se is None and n == 0


def test_paired_differences_by_hand():
    d = stats.paired([3.0, 5.0, 7.0], [1.0, 2.0, 3.0])  # 2, 3, 4: mean 3, sd 1, se 1/sqrt(3)
    assert d == {"mean": 3.0, "se": pytest.approx(1 / math.sqrt(3)), "n": 3, "per_seed": [2.0, 3.0, 4.0]}
    assert stats.paired([2.0], [1.5]) == {"mean": 0.5, "se": None, "n": 1, "per_seed": [0.5]}
    with pytest.raises(ValueError, match=r"the same seeds on both sides \(got \(2,\) and \(3,\)\)"):
        stats.paired([1, 2], [1, 2, 3])
    with pytest.raises(ValueError, match="the same seeds"):
        stats.paired([], [])


def test_clear_is_beyond_two_standard_errors_and_never_with_one_seed():
    assert stats.clear(1.0, 0.4) and stats.clear(-1.0, 0.4)
    assert not stats.clear(0.8, 0.4)  # exactly 2 s.e.: not beyond
    assert not stats.clear(5.0, None)  # one seed
    assert not stats.clear(float("nan"), 0.1)
    assert stats.clear(1e-9, 0.0)  # every seed the same, not zero


def test_decimals():
    assert stats.decimals(0.034) == 3 and stats.decimals(2.13) == 1 and stats.decimals(0.5) == 2
    assert stats.decimals(1e-9) == 6 and stats.decimals(1234.0) == 0  # clamped to 0..6
    assert stats.decimals(None, 29.5) == 1 and stats.decimals(None, 0.5) == 3  # three significant digits
    assert stats.decimals(None, 0.0) == 3 and stats.decimals(None) == 3 and stats.decimals(0.0, 12.0) == 1


def test_fmt():
    assert stats.fmt(0.81234, 0.03412, 5) == "0.812 ± 0.034"
    assert stats.fmt(29.52, 2.13, 4) == "29.5 ± 2.1"
    assert stats.fmt(1.25, 0.0, 4) == "1.25 ± 0"  # several seeds, all alike
    # One seed: "(1 seed)", never "± 0.000" or NaN, whether the error is None or n says so.
    assert stats.fmt(0.5, None, 1) == "0.500 (1 seed)"
    assert stats.fmt(0.5, None) == "0.500 (1 seed)"
    assert stats.fmt(0.5, 0.1, 1) == "0.500 (1 seed)"
    assert stats.fmt(float("nan"), None, 0) == "-" and stats.fmt(1.0, 0.1, 0) == "-" and stats.fmt(None, None) == "-"
    # Signs (paired differences) and fixed decimals.
    assert stats.fmt(0.0123, 0.004, sign=True) == "+0.0123 ± 0.0040"
    assert stats.fmt(-0.5, 0.1, sign=True) == "-0.50 ± 0.10"
    assert stats.fmt(0.5, None, 1, sign=True) == "+0.500 (1 seed)"
    assert stats.fmt(1.25, 0.0, sign=True) == "+1.25 ± 0"
    assert stats.fmt(0.81234, 0.03412, digits=2) == "0.81 ± 0.03"
    assert stats.fmt(0.81234, None, digits=1) == "0.8 (1 seed)"


# ---------------------------------------------------------------- intervals, IQM, bootstrap

import numpy as np  # noqa: E402

from warp_sro.analysis import bootstrap  # noqa: E402


def test_t_interval_by_hand():
    x = [1.0, 2.0, 3.0, 4.0, 5.0]  # mean 3, s.d. sqrt(2.5), s.e. sqrt(0.5)
    assert stats.t_quantile(5) == pytest.approx(2.776445105, abs=1e-9)  # t_{0.975, 4}, from a table
    lo, hi = stats.t_interval(x)
    half = 2.776445105 * math.sqrt(0.5)
    assert lo == pytest.approx(3 - half) and hi == pytest.approx(3 + half)
    assert stats.interval_of(3.0, math.sqrt(0.5), 5) == pytest.approx((lo, hi))
    assert stats.t_quantile(2) == pytest.approx(12.7062047, abs=1e-6)


def test_t_table_is_scipys_quantiles():
    """The table the intervals read (so that a run does not import scipy.stats) holds the bits of
    scipy.stats.t.ppf for every d.o.f. it covers; other levels and larger d.o.f. ask SciPy."""
    from scipy.stats import t

    from warp_sro.analysis import t_table

    assert len(t_table.T975) == 1000
    for df, value in enumerate(t_table.T975, start=1):
        assert value == float(t.ppf(0.975, df)), df
    assert stats.t_quantile(1001) == float(t.ppf(0.975, 1000))
    assert stats.t_quantile(2000) == float(t.ppf(0.975, 1999))
    assert stats.t_quantile(5, level=0.9) == float(t.ppf(0.95, 4))


def test_an_interval_does_not_import_scipy_stats():
    import subprocess
    import sys

    code = ("import sys; from warp_sro.analysis import stats; stats.t_interval([1.0, 2.0, 4.0]); "
            "stats.interval_of(1.0, 0.5, 5); print('scipy.stats' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_one_seed_has_no_interval():
    assert stats.t_interval([0.5]) is None and stats.t_quantile(1) is None
    assert stats.interval_of(0.5, None, 1) is None
    e = bootstrap.estimate([0.5], "iqm")
    assert e.point == 0.5 and e.low is None and e.high is None and e.ci is None
    assert bootstrap.improvement([1.0], [0.0]).low is None
    assert bootstrap.profile([0.5], [0.0, 1.0])["low"] is None


def test_excludes_zero():
    assert stats.excludes_zero((0.1, 0.3)) == 1 and stats.excludes_zero((-0.3, -0.1)) == -1
    assert stats.excludes_zero((-0.1, 0.3)) == 0 and stats.excludes_zero(None) == 0


def test_iqm_of_a_known_array():
    # 8 values: the middle 50 % are 3, 4, 5, 6 -> 4.5; an outlier does not move it
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 8]) == 4.5
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 1000]) == 4.5
    assert math.isnan(stats.iqm([]))


def test_probability_of_improvement_by_hand():
    # X = (1, 2, 3), Y = (2, 2): pairs X > Y: 3 > 2 twice; ties: 2 = 2 twice -> (2 + 0.5 * 2) / 6 = 0.5
    assert bootstrap.improvement([1.0, 2.0, 3.0], [2.0, 2.0]).point == pytest.approx(0.5)
    # X above Y everywhere: 1
    assert bootstrap.improvement([5.0, 6.0], [1.0, 2.0]).point == 1.0
    # two strata: 1 and 0 -> 0.5
    assert bootstrap.improvement([[5.0, 6.0], [0.0, 0.0]], [[1.0, 2.0], [1.0, 1.0]]).point == 0.5


def test_performance_profile_by_hand():
    p = bootstrap.profile([0.1, 0.4, 0.6, 0.9], [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(p["fraction"], [1.0, 0.5, 0.0])
    assert np.all(p["low"] <= p["fraction"]) and np.all(p["fraction"] <= p["high"])


def test_bootstrap_is_reproducible_and_covers_the_point():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(10, 3))
    a, b = bootstrap.estimate(x, "iqm"), bootstrap.estimate(x, "iqm")
    assert a == b and a.low < a.point < a.high
    m = bootstrap.estimate(x, "mean")
    assert m.point == pytest.approx(x.mean()) and m.low < m.point < m.high
    # strata of different sizes: the mean of the strata's means
    assert bootstrap.estimate([[1.0, 1.0, 1.0], [3.0]], "mean").point == 2.0
    d = bootstrap.paired_interval([1.0, 2.0, 3.0, 4.0, 5.0], [0.0] * 5)
    assert d.point == 3.0 and 1.0 <= d.low < 3.0 < d.high <= 5.0


def test_against_rliable_metrics():
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(7, 4)), rng.normal(0.3, size=(7, 4))
    assert stats.iqm(x) == metrics.aggregate_iqm(x)
    assert bootstrap.estimate(x, "iqm").point == metrics.aggregate_iqm(x)
    assert bootstrap.estimate(x, "mean").point == pytest.approx(metrics.aggregate_mean(x))
    assert bootstrap.improvement(x, y).point == pytest.approx(metrics.probability_of_improvement(x, y))


def test_bootstrap_against_rliables_own_results_on_the_same_scores():
    """tests/fixtures/rliable.json: rliable's IQM, mean, probability of improvement and performance
    profile, with their stratified bootstrap intervals (50,000 replicates), on scores of three tasks
    at different levels (tools/rliable_reference.py made it, with rliable installed). The points
    are equal; the intervals agree within the Monte Carlo error of 2,000 replicates (5 % of their
    width; resampling the pooled runs instead of within tasks would miss by over 50 %)."""
    import json
    from pathlib import Path

    ref = json.loads((Path(__file__).parents[1] / "fixtures" / "rliable.json").read_text())
    x, y, taus = np.array(ref["x"]), np.array(ref["y"]), np.array(ref["taus"])
    for got, want in ((bootstrap.estimate(x, "iqm"), ref["iqm"]), (bootstrap.estimate(x, "mean"), ref["mean"]),
                      (bootstrap.improvement(x, y), ref["improvement"])):
        assert got.point == pytest.approx(want["point"], abs=1e-12)
        width = want["high"] - want["low"]
        assert abs(got.low - want["low"]) < 0.05 * width and abs(got.high - want["high"]) < 0.05 * width, (got, want)
    pooled = bootstrap.estimate(x.ravel(), "mean")
    assert pooled.high - pooled.low > 1.5 * (ref["mean"]["high"] - ref["mean"]["low"])
    p = bootstrap.profile(x, taus)
    np.testing.assert_allclose(p["fraction"], ref["profile"]["fraction"], atol=1e-12)
    for side in ("low", "high"):  # within one run of the 30
        assert np.abs(p[side] - np.array(ref["profile"][side])).max() <= 1 / 30 + 1e-12


def test_bootstrap_intervals_against_rliable():
    try:
        from rliable import library
    except Exception as err:  # rliable needs arch, which fails to import against some pandas versions
        pytest.skip(f"rliable.library does not import: {err}")
    from rliable import metrics

    rng = np.random.default_rng(1)
    x = rng.normal(size=(10, 3))
    _, cis = library.get_interval_estimates({"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=2000)
    ours = bootstrap.estimate(x, "iqm")
    assert ours.low == pytest.approx(cis["x"][0, 0], abs=0.1) and ours.high == pytest.approx(cis["x"][1, 0], abs=0.1)
