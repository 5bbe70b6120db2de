"""Evaluation of a depth model on a view dataset: per-view metrics on the full frame.

Each view is predicted on its crop, taken back to metres, put back on the frame
(:func:`uncrop`) and compared with the true depth on ``mask & depth > 0``: the depth map a
consumer of :mod:`predict` gets. A normalized model is taken to metres with each view's true
``bbox_diag_m``, so its report says "dims given" (see targets.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd
import torch
from torch.utils.data import DataLoader, Dataset

from masslift.estimator.depth.config import DepthConfig
from masslift.estimator.depth.data import DepthViews, collate, uncrop
from masslift.estimator.depth.metrics import format_table, mean_over_views, view_metrics
from masslift.estimator.depth.model import LOG_EPS, DepthModel
from masslift.estimator.depth.targets import scale_label, target_to_metres
from masslift.fileio import atomic_write_json, atomic_write_text


@torch.inference_mode()
def evaluate(
    model: DepthModel,
    config: DepthConfig,
    dataset: Dataset,
    *,
    workers: int = 0,
    device: str | torch.device = "cpu",
) -> tuple[list[dict[str, Any]], list[dict[str, str]]]:
    """``(rows, skipped)``: one metrics row per usable view (with its ``name``), and the views
    that could not be evaluated with the reason."""
    was_training = model.training
    model.eval()
    loader = DataLoader(
        DepthViews(dataset, config),
        batch_size=config.eval_batch_size,
        num_workers=workers,
        collate_fn=collate,
        generator=torch.Generator().manual_seed(0),  # leaves torch's global RNG alone
    )
    rows, skipped = [], []
    try:
        for batch in loader:
            skipped += [{"name": r["name"], "error": r["error"]} for r in batch["skipped"]]
            if not batch["n"]:
                continue
            depth, _ = model(batch["rgb"].to(device))  # (B, h, w), the target's unit
            diag = batch["bbox_diag_m"] if config.target == "normalized" else None
            metres = target_to_metres(depth.double().cpu(), config.target, diag)
            for i, name in enumerate(batch["name"]):
                true_m, mask = batch["depth_m"][i], batch["mask"][i]
                frame = uncrop(metres[i], batch["window"][i], true_m.shape).clamp_min(LOG_EPS)
                row = view_metrics(frame.numpy(), true_m, mask & (true_m > 0), name)
                rows.append({"name": name, **row})
    finally:
        model.train(was_training)
    return rows, skipped


def report_label(config: DepthConfig) -> str:
    """The row name of a run in reports: its target, and "dims given" where that applies."""
    label = f"GLPDepth {config.target} ({config.preset})"
    return label if config.target == "metric" else f"{label}, {scale_label(config.target)}"


def write_report(
    out_dir: str | Path,
    split: str,
    config: DepthConfig,
    rows: list[dict[str, Any]],
    skipped: list[dict[str, str]],
    out: str | Path | None = None,
) -> dict[str, Any]:
    """Write ``eval_<split>.json``, ``.md`` and ``eval_<split>_views.csv`` (per view) in
    ``out_dir``, or beside ``out`` under its name; return the JSON record."""
    if not rows:
        first = skipped[0]["error"] if skipped else "no views"
        raise ValueError(f"depth eval: no view of the {split} split could be evaluated ({first})")
    base = Path(out).with_suffix("") if out else Path(out_dir) / f"eval_{split}"
    views_csv = base.with_name(base.name + "_views.csv")
    label = report_label(config)
    summary = mean_over_views(rows)
    record = {
        "label": label,
        "split": split,
        "target": config.target,
        "scale": scale_label(config.target),
        "crop": config.crop,
        "image_size_px": config.image_size_px,
        "metrics": summary,
        "skipped": len(skipped),
    }
    atomic_write_json(base.with_suffix(".json"), record)
    note = (
        f"Views of the {split} split: {summary['n_views']} ({len(skipped)} skipped); metres via "
        f"{record['scale']}; per-view means on the full frame's object pixels.\n\n"
    )
    atomic_write_text(base.with_suffix(".md"), note + format_table({label: summary}))
    table = pd.DataFrame(rows)
    atomic_write_text(views_csv, table.to_csv(index=False, float_format="%.6g"))
    return record


def metrics_line(record: dict[str, Any]) -> str:
    m = record["metrics"]
    parts = ", ".join(f"{k} {m[k]:.4f}" for k in ("mape", "rmse_m", "silog", "delta1"))
    return f"{record['label']}: {parts} over {m['n_views']} views"
