"""Aggregating per-view mass predictions into the paper's Table II, with confidence intervals.

Per-sample metrics come from :mod:`masslift.estimator.metrics` (one definition for training,
``masslift eval`` and the benchmark). Added here: 95% intervals for ALDE and q by a *group*
bootstrap over objects (the views of one object are strongly correlated, so resampling views
would overstate the precision), and the per-category breakdown.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from masslift.benchmarks.report import format_ci, markdown_table, pivot_rows
from masslift.benchmarks.stats import DEFAULT_CONFIDENCE, DEFAULT_RESAMPLES, bootstrap_ci
from masslift.estimator import metrics
from masslift.fileio import derive_seed


def summarize_predictor(
    true_kg: np.ndarray,
    pred_kg: np.ndarray,
    object_ids: Sequence[str],
    seed: int,
    name: str,
    n_resamples: int = DEFAULT_RESAMPLES,
    confidence: float = DEFAULT_CONFIDENCE,
) -> dict[str, Any]:
    """The metric summary of one predictor plus ``alde_lo/hi``, ``q_lo/hi`` and ``n_objects``.

    The bootstrap generator is seeded from ``(seed, name)``, so adding or removing another
    model leaves this one's intervals unchanged.
    """
    groups = np.asarray(object_ids)
    out: dict[str, Any] = metrics.summarize(true_kg, pred_kg)
    if groups.shape != (out["n"],):
        raise ValueError(
            f"summarize_predictor({name!r}): {groups.shape[0]} object ids for {out['n']} samples"
        )
    rng = np.random.default_rng(derive_seed(seed, "mass-bootstrap", name))
    errors = metrics.alde(true_kg, pred_kg)
    hits = metrics.within_factor(true_kg, pred_kg).astype(np.float64)
    out["alde_lo"], out["alde_hi"] = bootstrap_ci(
        errors, rng, groups=groups, n_resamples=n_resamples, confidence=confidence
    )
    out["q_lo"], out["q_hi"] = bootstrap_ci(
        hits, rng, groups=groups, n_resamples=n_resamples, confidence=confidence
    )
    out["n_objects"] = int(np.unique(groups).size)
    return out


def per_category(
    true_kg: np.ndarray,
    pred_kg: np.ndarray,
    categories: Sequence[str],
    object_ids: Sequence[str],
) -> dict[str, dict[str, Any]]:
    """``{category: {"alde", "q", "n", "n_objects"}}``, categories sorted by name."""
    cats = np.asarray(categories)
    groups = np.asarray(object_ids)
    true = np.asarray(true_kg, dtype=np.float64)
    pred = np.asarray(pred_kg, dtype=np.float64)
    if not (cats.shape == groups.shape == true.shape == pred.shape):
        raise ValueError(
            "per_category: categories, object ids, true and predicted masses differ in length "
            f"({cats.shape}, {groups.shape}, {true.shape}, {pred.shape})"
        )
    out = {}
    for cat in sorted(set(cats.tolist())):
        sel = cats == cat
        out[cat] = {
            "alde": float(metrics.alde(true[sel], pred[sel]).mean()),
            "q": float(metrics.within_factor(true[sel], pred[sel]).mean()),
            "n": int(sel.sum()),
            "n_objects": int(np.unique(groups[sel]).size),
        }
    return out


def main_table(summaries: Mapping[str, Mapping[str, Any]]) -> str:
    """Markdown: one row per predictor, ALDE and q with their 95% intervals."""
    header = [
        "model",
        "ALDE (lower) [95% CI]",
        "APE",
        "MnRE",
        "q (higher) [95% CI]",
        "median ALDE",
        "r² log",
        "views",
        "objects",
    ]
    rows = [
        [
            name,
            format_ci(s["alde"], s.get("alde_lo"), s.get("alde_hi")),
            s["ape"],
            s["mnre"],
            format_ci(s["q"], s.get("q_lo"), s.get("q_hi")),
            s["median_alde"],
            s["r2_log"],
            s["n"],
            s.get("n_objects"),
        ]
        for name, s in summaries.items()
    ]
    return markdown_table(header, rows)


def category_table(by_category: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """Markdown: one row per category, ALDE of each predictor as a column (q in brackets)."""
    header = ["category", "objects", "views", *[f"{n} ALDE (q)" for n in by_category]]
    rows = [
        [cat, first["n_objects"], first["n"], *cells]
        for cat, first, cells in pivot_rows(
            by_category, lambda m: f"{m['alde']:.3f} ({m['q']:.2f})"
        )
    ]
    return markdown_table(header, rows)
