"""Confidence intervals and summary statistics for the benchmark tables.

Three interval types, each for the quantity it suits:

* :func:`wilson_interval` for rates (success, slip, crush): the Wilson score interval keeps its
  coverage near the nominal level for small ``n`` and rates near 0 or 1, where the textbook
  normal ("Wald") interval collapses to zero width.
* :func:`t_interval` for means of roughly normal per-episode quantities (peak grip force).
* :func:`bootstrap_ci` for anything else (ALDE, q, medians), with an optional *group* (cluster)
  bootstrap: the 14 views of one object are not independent samples, so resampling whole objects
  gives honest intervals on a per-view metric.

All randomness comes from a ``np.random.Generator`` passed in by the caller.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy import stats as _scipy_stats

DEFAULT_CONFIDENCE = 0.95
DEFAULT_RESAMPLES = 2000


def _check_confidence(confidence: float) -> None:
    if not (0.0 < confidence < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


def _z(confidence: float) -> float:
    _check_confidence(confidence)
    return float(_scipy_stats.norm.ppf(0.5 + confidence / 2.0))


def wilson_interval(
    successes: int, n: int, confidence: float = DEFAULT_CONFIDENCE
) -> tuple[float, float]:
    """Wilson score interval ``(lo, hi)`` for a binomial rate ``successes / n``."""
    if n <= 0:
        raise ValueError(f"wilson_interval: n must be positive, got {n!r}")
    if not (0 <= successes <= n):
        raise ValueError(f"wilson_interval: successes must be in [0, {n}], got {successes!r}")
    z = _z(confidence)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    # At k = 0 (k = n) the exact lower (upper) bound is 0 (1); floating point gives 1e-17 off,
    # which would put the bound on the wrong side of the rate itself.
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def t_interval(
    values: Sequence[float] | np.ndarray, confidence: float = DEFAULT_CONFIDENCE
) -> tuple[float, float, float]:
    """``(mean, lo, hi)``: Student-t interval for the mean; bounds are NaN for fewer than 2 values."""
    x = _finite_1d(values, "t_interval")
    if x.size == 0:
        raise ValueError("t_interval: no values")
    _check_confidence(confidence)
    mean = float(x.mean())
    if x.size < 2:
        return mean, math.nan, math.nan
    sem = float(x.std(ddof=1)) / math.sqrt(x.size)
    t = float(_scipy_stats.t.ppf(0.5 + confidence / 2.0, df=x.size - 1))
    return mean, mean - t * sem, mean + t * sem


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    rng: np.random.Generator,
    statistic: Callable[..., Any] = np.mean,
    groups: Sequence[Any] | np.ndarray | None = None,
    n_resamples: int = DEFAULT_RESAMPLES,
    confidence: float = DEFAULT_CONFIDENCE,
) -> tuple[float, float]:
    """Percentile bootstrap interval ``(lo, hi)`` of ``statistic(values)``.

    ``statistic`` must accept ``axis=`` (``np.mean``, ``np.median``, ...). With ``groups`` (one
    label per value, e.g. the object id of each view) whole groups are resampled with
    replacement, so within-group correlation widens the interval as it should.
    """
    x = _finite_1d(values, "bootstrap_ci")
    if x.size == 0:
        raise ValueError("bootstrap_ci: no values")
    if n_resamples < 1:
        raise ValueError(f"bootstrap_ci: n_resamples must be >= 1, got {n_resamples!r}")
    _check_confidence(confidence)
    if groups is None:
        idx = rng.integers(0, x.size, size=(n_resamples, x.size))  # (R, n)
        boot = np.asarray(statistic(x[idx], axis=1), dtype=float)  # (R,)
    else:
        labels = np.asarray(groups)
        if labels.shape != x.shape:
            raise ValueError(
                f"bootstrap_ci: groups has shape {labels.shape}, values {x.shape}; need one label per value"
            )
        _, inverse = np.unique(labels, return_inverse=True)
        members = [np.flatnonzero(inverse == g) for g in range(int(inverse.max()) + 1)]
        picks = rng.integers(0, len(members), size=(n_resamples, len(members)))  # (R, G)
        boot = np.array(
            [
                float(statistic(x[np.concatenate([members[g] for g in row])], axis=0))
                for row in picks
            ]
        )
    alpha = 1.0 - confidence
    lo, hi = np.quantile(boot, [alpha / 2.0, 1.0 - alpha / 2.0])
    return float(lo), float(hi)


def rate_summary(
    flags: Sequence[bool] | np.ndarray, confidence: float = DEFAULT_CONFIDENCE
) -> dict[str, float | int]:
    """``{"rate", "lo", "hi", "k", "n"}`` for boolean outcomes, with the Wilson interval."""
    f = np.asarray(flags)
    if f.ndim != 1 or f.size == 0:
        raise ValueError(f"rate_summary: need a non-empty 1-D array of flags, got shape {f.shape}")
    if f.dtype != bool:
        if not np.all(np.isin(f, (0, 1))):
            raise ValueError("rate_summary: flags must be booleans (or 0/1)")
        f = f.astype(bool)
    k, n = int(f.sum()), int(f.size)
    lo, hi = wilson_interval(k, n, confidence)
    return {"rate": k / n, "lo": lo, "hi": hi, "k": k, "n": n}


def mean_summary(
    values: Sequence[float] | np.ndarray, confidence: float = DEFAULT_CONFIDENCE
) -> dict[str, float | int]:
    """``{"mean", "lo", "hi", "std", "n"}`` with the t-interval for the mean."""
    x = _finite_1d(values, "mean_summary")
    mean, lo, hi = t_interval(x, confidence)
    std = float(x.std(ddof=1)) if x.size > 1 else math.nan
    return {"mean": mean, "lo": lo, "hi": hi, "std": std, "n": int(x.size)}


def _finite_1d(values: Sequence[float] | np.ndarray, where: str) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"{where}: need a 1-D array, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = int(np.flatnonzero(~np.isfinite(x))[0])
        raise ValueError(f"{where}: non-finite value {float(x[bad])} at index {bad}")
    return x
