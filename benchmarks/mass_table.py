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
from masslift.core.stats import DEFAULT_CONFIDENCE, DEFAULT_RESAMPLES, bootstrap_ci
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


RELIABILITY_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)


def uncertainty_row(table, pred_col: str, sigma_col: str, family: str) -> dict[str, Any]:
    """Coverage of the 50% / 90% intervals, NLL and mean sigma of one predictor's rows of
    ``table`` (a DataFrame with ``mass_kg``), plus its reliability curve (levels, coverage)."""
    args = (table["mass_kg"].to_numpy(), table[pred_col].to_numpy(), table[sigma_col].to_numpy())
    row: dict[str, Any] = metrics.uncertainty_summary(*args, family)
    levels = np.array(RELIABILITY_LEVELS)
    observed = np.array([metrics.coverage(*args, level, family) for level in levels])
    row["family"] = family
    row["reliability"] = (levels, observed)
    return row


def uncertainty_table(rows: Mapping[str, Mapping[str, Any]]) -> str:
    """Markdown section on interval calibration; empty without uncertain predictors."""
    if not rows:
        return ""
    header = ["model", "family", "coverage 50%", "coverage 90%", "NLL (nats)", "mean sigma"]
    body = [
        [n, r["family"], r["coverage_50"], r["coverage_90"], r["nll"], r["mean_sigma_log"]]
        for n, r in rows.items()
    ]
    return (
        "\n### Uncertainty: coverage of the predicted intervals of ln(mass)\n\n"
        + markdown_table(header, body)
        + "\nA calibrated model covers 0.50 and 0.90; see reliability.png.\n"
    )


def transfer_table(transfer: Mapping[str, Any]) -> str:
    """Markdown section: ALDE on seen vs never-trained categories; empty when none excluded."""
    excluded = transfer.get("excluded_categories") or []
    if not excluded:
        return ""
    header = [
        "model",
        "seen categories ALDE [95% CI]",
        "held-out categories ALDE [95% CI]",
        "objects",
    ]
    body = []
    for name, parts in transfer.items():
        if name == "excluded_categories":
            continue
        cells = [
            "-" if p is None else format_ci(p["alde"], p["alde_lo"], p["alde_hi"])
            for p in (parts["seen"], parts["unseen"])
        ]
        counts = "/".join("0" if p is None else str(p["n_objects"]) for p in parts.values())
        body.append([name, *cells, counts])
    return (
        f"\n### Transfer: categories no run trained on ({', '.join(excluded)})\n\n"
        + markdown_table(header, body)
    )
