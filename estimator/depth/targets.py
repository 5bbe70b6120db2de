"""What the network predicts, and the way back to metres.

- ``metric``: planar depth in metres. Nothing else is needed at inference: this is the model a
  robot uses, since it has no privileged object dimensions.
- ``normalized``: depth / bbox_diag_m (the paper's variant; the dataset's ``depth_norm``). Back
  to metres it needs the object's bounding-box diagonal, so every function that takes one says so
  in its argument (``bbox_diag_m``), and metrics computed with the true diagonal are labelled
  "dims given": they are not what a robot would get.
"""

from __future__ import annotations

import math

import numpy as np
import torch

DIMS_GIVEN = "dims given"


def check_bbox_diag_m(bbox_diag_m: float, where: str) -> float:
    value = float(bbox_diag_m)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{where}: bbox_diag_m must be finite and > 0, got {bbox_diag_m!r}")
    return value


def depth_target(
    depth_m: np.ndarray, target: str, bbox_diag_m: float | None, where: str = "view"
) -> np.ndarray:
    """(H, W) float32 training target from planar depth in metres (0 stays 0)."""
    depth_m = np.asarray(depth_m, dtype=np.float32)
    if target == "metric":
        return depth_m
    if target != "normalized":
        raise ValueError(f"{where}: unknown target {target!r}")
    if bbox_diag_m is None:
        raise ValueError(f"{where}: the normalized target needs bbox_diag_m")
    return depth_m / np.float32(check_bbox_diag_m(bbox_diag_m, where))


def target_to_metres(
    depth: torch.Tensor, target: str, bbox_diag_m: torch.Tensor | float | None = None
) -> torch.Tensor:
    """Network output ``depth (B, H, W)`` in metres.

    ``bbox_diag_m`` (a float or (B,)) is required for, and only used by, the normalized target.
    """
    if target == "metric":
        return depth
    if target != "normalized":
        raise ValueError(f"unknown target {target!r}")
    if bbox_diag_m is None:
        raise ValueError(
            "a normalized-depth model predicts depth / bbox_diag_m: metres need the object's "
            "bbox_diag_m (on a robot without known dimensions, use a metric model)"
        )
    diag = torch.as_tensor(bbox_diag_m, dtype=depth.dtype, device=depth.device)
    if not bool(torch.all(torch.isfinite(diag) & (diag > 0))):
        raise ValueError(f"bbox_diag_m must be finite and > 0, got {bbox_diag_m!r}")
    return depth * diag.reshape(-1, *([1] * (depth.dim() - 1))) if diag.dim() else depth * diag


def scale_label(target: str) -> str:
    """How an evaluation got to metres: from the model alone, or with the true diagonal."""
    return "metric model" if target == "metric" else f"{DIMS_GIVEN} (true bbox_diag_m)"
