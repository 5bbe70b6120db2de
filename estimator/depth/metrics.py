"""Depth metrics of the paper's Table I (numpy), per view over its valid pixels, then averaged
over views (every view counts once, whatever its pixel count).

For true depth g and prediction p (metres) on a view's valid pixels:
- mape = mean |p - g| / g, mspe = mean ((p - g) / g)^2 (the paper writes sums; its numbers are
  means), rmse_m = sqrt(mean (p - g)^2)
- rmse_log = sqrt(mean (ln(g + 1) - ln(p + 1))^2): the paper's definition. GLPDepth's code
  uses sqrt(mean (ln g - ln p)^2), reported as rmse_ln.
- log10 = mean |log10 p - log10 g|
- silog = mean d^2 - (mean d)^2 with d = ln g - ln p: the paper's definition (a variance).
  silog_loss = sqrt(mean d^2 - 0.5 (mean d)^2), GLPDepth's evaluation and the training loss.
- delta1/2/3: share of pixels with max(p / g, g / p) < 1.25, 1.25^2, 1.25^3
"""

from __future__ import annotations

import math

import numpy as np

METRIC_NAMES = (
    "mape",
    "mspe",
    "rmse_m",
    "rmse_log",
    "rmse_ln",
    "log10",
    "silog",
    "silog_loss",
    "delta1",
    "delta2",
    "delta3",
)


def view_metrics(
    pred_m: np.ndarray, true_m: np.ndarray, valid: np.ndarray | None = None, name: str = "view"
) -> dict[str, float]:
    """The metrics of one view: ``pred_m``, ``true_m`` and ``valid`` of one shape; pixels count
    where ``valid`` (default all) and true depth > 0. ValueError if none do or p <= 0 there."""
    p, g = np.asarray(pred_m, dtype=np.float64), np.asarray(true_m, dtype=np.float64)
    if p.shape != g.shape or (valid is not None and np.shape(valid) != g.shape):
        raise ValueError(f"{name}: prediction {p.shape}, truth {g.shape} and valid differ")
    ok = g > 0 if valid is None else np.asarray(valid, dtype=bool) & (g > 0)
    if not ok.any():
        raise ValueError(f"{name}: no valid pixels (empty mask or no true depth)")
    p, g = p[ok], g[ok]
    if not np.all(np.isfinite(p)) or np.any(p <= 0):
        raise ValueError(f"{name}: predicted depth must be finite and > 0 on valid pixels")
    rel = (p - g) / g
    d = np.log(g) - np.log(p)
    ratio = np.maximum(p / g, g / p)
    return {
        "mape": float(np.mean(np.abs(rel))),
        "mspe": float(np.mean(rel**2)),
        "rmse_m": float(np.sqrt(np.mean((p - g) ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log1p(g) - np.log1p(p)) ** 2))),
        "rmse_ln": float(np.sqrt(np.mean(d**2))),
        "log10": float(np.mean(np.abs(np.log10(p) - np.log10(g)))),
        "silog": float(max(np.mean(d**2) - np.mean(d) ** 2, 0.0)),
        "silog_loss": float(math.sqrt(max(np.mean(d**2) - 0.5 * np.mean(d) ** 2, 0.0))),
        "delta1": float(np.mean(ratio < 1.25)),
        "delta2": float(np.mean(ratio < 1.25**2)),
        "delta3": float(np.mean(ratio < 1.25**3)),
        "n_px": int(ok.sum()),
    }


def mean_over_views(rows: list[dict[str, float]]) -> dict[str, float]:
    """Each metric averaged over views, plus ``n_views`` and ``n_px`` (all pixels)."""
    if not rows:
        raise ValueError("depth metrics: no views to average")
    out = {k: float(np.mean([r[k] for r in rows])) for k in METRIC_NAMES}
    return {**out, "n_views": len(rows), "n_px": int(sum(r["n_px"] for r in rows))}


def format_table(rows: dict[str, dict[str, float]]) -> str:
    """A Markdown table, one row per named summary (from :func:`mean_over_views`)."""
    head = "| model | " + " | ".join(METRIC_NAMES) + " | views |"
    lines = [head, "|" + "---|" * (len(METRIC_NAMES) + 2)]
    for name, m in rows.items():
        cells = " | ".join(f"{m[k]:.4f}" for k in METRIC_NAMES)
        lines.append(f"| {name} | {cells} | {m['n_views']} |")
    return "\n".join(lines) + "\n"
