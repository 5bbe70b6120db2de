"""Confidence intervals against hand-computed values."""

import math

import numpy as np
import pytest

from masslift.core.stats import (
    bootstrap_ci,
    mean_summary,
    rate_summary,
    t_interval,
    wilson_interval,
)


def test_wilson_interval_hand_computed():
    # 8/10 at 95%: z = 1.959964, p = 0.8; centre = (p + z^2/2n) / (1 + z^2/n) = 0.716743,
    # half = z / (1 + z^2/n) * sqrt(p(1-p)/n + z^2/4n^2) = 0.226577.
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.490163, abs=1e-5)
    assert hi == pytest.approx(0.943323, abs=1e-5)


def test_wilson_interval_boundaries():
    # 0/10: lower bound exactly 0, upper = 2 * z^2/(2n) / (1 + z^2/n) = 0.277533.
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0
    assert hi == pytest.approx(0.277533, abs=1e-5)
    lo, hi = wilson_interval(10, 10)
    assert lo == pytest.approx(1 - 0.277533, abs=1e-5)
    assert hi == 1.0
    for n in range(1, 200):  # never on the wrong side of the rate through rounding
        lo, hi = wilson_interval(n, n)
        assert lo <= 1.0 <= hi
        lo, hi = wilson_interval(0, n)
        assert lo <= 0.0 <= hi


def test_wilson_interval_other_confidence():
    # 50/100 at 90%: z = 1.644854; half = z/(1+z^2/n) * sqrt(0.25/100 + z^2/40000) = 1.601522 * 0.050672 = 0.081152
    lo, hi = wilson_interval(50, 100, confidence=0.90)
    assert (lo + hi) / 2 == pytest.approx(0.5, abs=1e-12)
    assert hi - 0.5 == pytest.approx(0.081152, abs=1e-5)


@pytest.mark.parametrize("k,n", [(1, 0), (-1, 5), (6, 5)])
def test_wilson_interval_rejects_bad_counts(k, n):
    with pytest.raises(ValueError, match="wilson_interval"):
        wilson_interval(k, n)


def test_t_interval_hand_computed():
    # mean 3, s = sqrt(2.5), sem = 0.707107, t(4, 0.975) = 2.776445 -> half-width 1.963243.
    mean, lo, hi = t_interval([1, 2, 3, 4, 5])
    assert mean == 3.0
    assert lo == pytest.approx(3 - 1.963243, abs=1e-5)
    assert hi == pytest.approx(3 + 1.963243, abs=1e-5)


def test_t_interval_single_value_has_no_bounds():
    mean, lo, hi = t_interval([2.5])
    assert mean == 2.5 and math.isnan(lo) and math.isnan(hi)


def test_t_interval_rejects_nan():
    with pytest.raises(ValueError, match="non-finite value nan at index 1"):
        t_interval([1.0, float("nan")])


def test_bootstrap_two_values():
    # Resampled means of [0, 1] are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4, so the 2.5% and
    # 97.5% quantiles are 0 and 1.
    lo, hi = bootstrap_ci([0.0, 1.0], np.random.default_rng(0))
    assert (lo, hi) == (0.0, 1.0)


def test_bootstrap_constant_and_deterministic():
    assert bootstrap_ci([3.0] * 7, np.random.default_rng(1)) == (3.0, 3.0)
    x = np.random.default_rng(5).normal(size=50)
    a = bootstrap_ci(x, np.random.default_rng(7), n_resamples=500)
    b = bootstrap_ci(x, np.random.default_rng(7), n_resamples=500)
    assert a == b
    # Close to the t-interval for a normal sample.
    _, tlo, thi = t_interval(x)
    assert a[0] == pytest.approx(tlo, abs=0.06) and a[1] == pytest.approx(thi, abs=0.06)


def test_group_bootstrap_resamples_whole_groups():
    # Two groups with constant values: resampling two groups gives medians 1, 3 or 5 only.
    values = [1, 1, 1, 5, 5, 5]
    groups = ["a", "a", "a", "b", "b", "b"]
    lo, hi = bootstrap_ci(values, np.random.default_rng(0), statistic=np.median, groups=groups)
    assert (lo, hi) == (1.0, 5.0)


def test_group_bootstrap_is_wider_for_correlated_samples():
    rng = np.random.default_rng(3)
    group_means = rng.normal(size=10)
    values = np.repeat(group_means, 10)  # 10 identical views per object
    groups = np.repeat(np.arange(10), 10)
    iid = bootstrap_ci(values, np.random.default_rng(0), n_resamples=1000)
    grouped = bootstrap_ci(values, np.random.default_rng(0), groups=groups, n_resamples=1000)
    assert (grouped[1] - grouped[0]) > 2.0 * (iid[1] - iid[0])


def test_bootstrap_rejects_mismatched_groups():
    with pytest.raises(ValueError, match="one label per value"):
        bootstrap_ci([1.0, 2.0], np.random.default_rng(0), groups=["a"])


def test_rate_summary():
    s = rate_summary([True, True, False, True])
    assert s["k"] == 3 and s["n"] == 4 and s["rate"] == 0.75
    assert (s["lo"], s["hi"]) == pytest.approx(wilson_interval(3, 4))
    assert rate_summary(np.array([1, 0]))["rate"] == 0.5
    with pytest.raises(ValueError, match="booleans"):
        rate_summary([0.5, 1.0])
    with pytest.raises(ValueError, match="non-empty"):
        rate_summary([])


def test_mean_summary():
    s = mean_summary([2.0, 4.0])
    # s = sqrt(2), sem = 1, t(1, 0.975) = 12.7062
    assert s["mean"] == 3.0 and s["n"] == 2
    assert s["std"] == pytest.approx(math.sqrt(2.0))
    assert s["hi"] - 3.0 == pytest.approx(12.706205, abs=1e-5)
