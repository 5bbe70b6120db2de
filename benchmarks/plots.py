"""PNG figures of the benchmarks (matplotlib, Agg canvas, no pyplot global state).

* :func:`plot_pred_vs_true`: predicted vs true mass, log-log, with the y = x line and the
  factor-of-two band (the region the q metric counts as correct).
* :func:`plot_cumulative_alde`: fraction of samples with ALDE <= x, one curve per model; the
  curve's height at ln 2 is the model's q.
* :func:`plot_success_vs_alde`: grasp success rate against the prior's ALDE; the noisy-oracle
  priors trace the curve, estimators and other baselines are placed on it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from masslift.fileio import save_figure

LN2 = math.log(2.0)


def plot_pred_vs_true(
    path: str | os.PathLike,
    series: Mapping[str, tuple[np.ndarray, np.ndarray]],
    title: str = "Predicted vs true mass (held-out objects)",
) -> Path:
    """``series``: model name -> ``(true_kg (N,), pred_kg (N,))``; one panel per model."""
    if not series:
        raise ValueError("plot_pred_vs_true: no series to plot")
    names = list(series)
    arrays = {n: _positive_pair(n, *series[n]) for n in names}
    allv = np.concatenate([np.concatenate(arrays[n]) for n in names])
    lo, hi = float(allv.min()) / 1.5, float(allv.max()) * 1.5
    cols = min(3, len(names))
    rows = math.ceil(len(names) / cols)
    fig = Figure(figsize=(4.0 * cols, 3.8 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    line = np.geomspace(lo, hi, 50)
    for ax, name in zip(axes.flat, names, strict=False):
        true, pred = arrays[name]
        ax.fill_between(
            line, line / 2.0, line * 2.0, color="tab:green", alpha=0.15, lw=0, label="within 2x"
        )
        ax.plot(line, line, color="k", lw=0.8, label="y = x")
        ax.scatter(true, pred, s=8, alpha=0.6, color="tab:blue", edgecolors="none")
        q = float(np.mean(np.maximum(pred / true, true / pred) < 2.0))
        alde = float(np.mean(np.abs(np.log(pred) - np.log(true))))
        ax.set_title(f"{name}\nALDE {alde:.3f}, q {q:.2f}", fontsize=9)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_xlabel("true mass (kg)")
        ax.set_ylabel("predicted mass (kg)")
        ax.grid(True, which="both", alpha=0.2)
        ax.legend(loc="upper left", fontsize=7)
    for ax in list(axes.flat)[len(names) :]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=11)
    return save_figure(fig, path)


def plot_cumulative_alde(
    path: str | os.PathLike,
    series: Mapping[str, np.ndarray],
    title: str = "Cumulative ALDE (held-out objects)",
) -> Path:
    """``series``: model name -> per-sample ALDE ``(N,)``; step curves of the empirical CDF."""
    if not series:
        raise ValueError("plot_cumulative_alde: no series to plot")
    fig = Figure(figsize=(6.0, 4.2), layout="constrained")
    ax = fig.subplots()
    xmax = 0.0
    for name, values in series.items():
        a = np.sort(np.asarray(values, dtype=float))
        if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"plot_cumulative_alde: {name!r} needs non-empty finite ALDE >= 0")
        frac = np.arange(1, a.size + 1) / a.size
        ax.step(
            np.concatenate([[0.0], a]),
            np.concatenate([[0.0], frac]),
            where="post",
            label=f"{name} (median {np.median(a):.2f})",
        )
        xmax = max(xmax, float(np.quantile(a, 0.98)))
    ax.axvline(LN2, color="k", ls="--", lw=0.8, label="ln 2 (factor of 2)")
    ax.set_xlim(0.0, max(xmax, LN2) * 1.1)
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel("ALDE = |ln m_pred - ln m_true|")
    ax.set_ylabel("fraction of samples <= ALDE")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=11)
    return save_figure(fig, path)


def plot_reliability(
    path: str | os.PathLike,
    series: Mapping[str, tuple[np.ndarray, np.ndarray]],
    title: str = "Calibration of the predicted mass intervals (held-out objects)",
) -> Path:
    """``series``: model name -> (nominal levels ``(L,)``, observed coverage ``(L,)``)."""
    if not series:
        raise ValueError("plot_reliability: no series to plot")
    fig = Figure(figsize=(4.8, 4.4), layout="constrained")
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], color="k", ls="--", lw=0.8, label="perfectly calibrated")
    for name, (levels, observed) in series.items():
        ax.plot(levels, observed, marker="o", ms=3, label=name)
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel("nominal coverage of the central interval of ln(mass)")
    ax.set_ylabel("observed coverage")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title, fontsize=10)
    return save_figure(fig, path)


MASSLESS = ("none", "fixed")  # baselines that give the controller no mass


@dataclass(frozen=True)
class PriorPoint:
    """One prior's place on the success-vs-error plot."""

    label: str
    # "oracle", "noisy", "estimator", "python", "csv", "constant", "fixed", "none", or "policy"
    # (a learned policy, at its prior's error; without a prior drawn like the massless ones)
    kind: str
    prior_alde: float | None  # mean |ln m_prior - ln m_true|; None when the prior gives no mass
    success: float
    success_lo: float
    success_hi: float

    def __post_init__(self) -> None:
        if self.kind not in ("oracle", "noisy", "estimator", "python", "csv", "constant", "fixed",
                             "none", "policy"):  # fmt: skip
            raise ValueError(f"PriorPoint {self.label!r}: unknown kind {self.kind!r}")
        if not (0.0 <= self.success_lo <= self.success <= self.success_hi <= 1.0):
            raise ValueError(
                f"PriorPoint {self.label!r}: need 0 <= lo <= success <= hi <= 1, got "
                f"{self.success_lo}, {self.success}, {self.success_hi}"
            )
        needs_alde = self.kind not in MASSLESS and self.kind != "policy"
        if needs_alde and (self.prior_alde is None or not self.prior_alde >= 0):
            raise ValueError(f"PriorPoint {self.label!r}: prior_alde must be >= 0")


def _alde_of(p: PriorPoint) -> float:
    """The ALDE of a prior that gives a mass (the oracle's and noisy oracles' curve)."""
    if p.prior_alde is None:
        raise ValueError(f"PriorPoint {p.label!r}: a {p.kind!r} prior needs prior_alde")
    return p.prior_alde


def plot_success_vs_alde(
    path: str | os.PathLike,
    points: Sequence[PriorPoint],
    title: str = "Grasp success vs mass-prior error",
) -> Path:
    """Oracle + noisy oracles as a line with 95% error bars; estimators and baselines as markers.

    A prior without a mass estimate ("none": maximum force; "fixed": a fixed grip force) has no
    ALDE and is drawn as a horizontal band across the plot.
    """
    if not points:
        raise ValueError("plot_success_vs_alde: no points")
    fig = Figure(figsize=(6.5, 4.4), layout="constrained")
    ax = fig.subplots()
    curve = sorted((p for p in points if p.kind in ("oracle", "noisy")), key=_alde_of)
    if curve:
        x = np.array([p.prior_alde for p in curve])
        y = np.array([p.success for p in curve])
        err = np.array(
            [[p.success - p.success_lo for p in curve], [p.success_hi - p.success for p in curve]]
        )
        ax.errorbar(
            x,
            y,
            yerr=err,
            color="tab:gray",
            marker="o",
            ms=5,
            capsize=3,
            label="oracle / noisy oracle",
        )
        for p in curve:
            ax.annotate(
                p.label,
                (p.prior_alde, p.success),
                textcoords="offset points",
                xytext=(4, 6),
                fontsize=7,
                color="tab:gray",
            )
    markers = {"estimator": ("*", 12), "python": ("*", 12), "csv": ("*", 12), "constant": ("s", 7),
               "policy": ("D", 8)}  # fmt: skip
    colors = iter(["tab:red", "tab:blue", "tab:purple", "tab:orange", "tab:brown", "tab:olive"])
    xs = [p.prior_alde for p in points if p.prior_alde is not None]
    xmax = max(xs + [LN2]) * 1.15 + 0.05
    for p in points:
        if p.kind in ("oracle", "noisy"):
            continue
        color = next(colors, "k")
        bar = [[p.success - p.success_lo], [p.success_hi - p.success]]
        if p.kind in MASSLESS or p.prior_alde is None:
            ax.axhspan(p.success_lo, p.success_hi, color=color, alpha=0.12)
            ax.axhline(p.success, color=color, ls=":", lw=1.2, label=p.label)
            continue
        marker, ms = markers[p.kind]
        ax.errorbar(
            [p.prior_alde],
            [p.success],
            yerr=bar,
            color=color,
            marker=marker,
            ms=ms,
            capsize=3,
            ls="none",
            label=p.label,
        )
    ax.set_xlim(-0.02, xmax)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("prior error: mean ALDE of the mass prior")
    ax.set_ylabel("grasp success rate (95% Wilson CI)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    ax.set_title(title, fontsize=11)
    return save_figure(fig, path)


def _positive_pair(name: str, true: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(true, dtype=float)
    p = np.asarray(pred, dtype=float)
    if t.shape != p.shape or t.ndim != 1 or t.size == 0:
        raise ValueError(
            f"plot_pred_vs_true: {name!r} needs equal-length 1-D arrays, got {t.shape}, {p.shape}"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p)) and np.all(t > 0) and np.all(p > 0)):
        raise ValueError(f"plot_pred_vs_true: {name!r} masses must be positive and finite")
    return t, p
