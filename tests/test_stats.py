"""warp_sro.stats on hand-computed cases: means, standard errors and deviations (None with one
seed, never 0 or NaN), paired differences, the clear-difference rule, decimals and the written form."""

import math

import pytest

from warp_sro import stats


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
