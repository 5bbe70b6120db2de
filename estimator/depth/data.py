"""Views to model inputs: a crop window, resized RGB / target / valid mask, and the crop's K.

Pixel convention (the dataset's, sensor/camera.py): pixel (u, v) has its centre at integer
coordinates. A window of ``width_px`` frame pixels starting at ``u0`` resized to ``out_width_px``
maps frame u to ``u_c = (u - u0 + 0.5) * s - 0.5`` with ``s = out_width_px / width_px``, so the
crop's intrinsics are ``fx_c = fx * s`` and ``cx_c = (cx - u0 + 0.5) * s - 0.5`` (same for v):
back-projecting the crop's depth with :meth:`CropWindow.crop_K` gives points of the frame.

RGB is resized with antialiased bilinear filtering; depth and mask take the nearest frame pixel,
so no target value mixes the object with the background. Everything is deterministic; the only
randomness (the training flip) is :func:`flip_batch`'s, from a passed-in generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from masslift.estimator.depth.config import SIZE_MULTIPLE_PX, DepthConfig
from masslift.estimator.depth.targets import depth_target
from masslift.estimator.preprocess import PreprocessConfig, check_view, crop_window

# Fewer object pixels with depth than this is a broken view, not a training example.
MIN_VALID_PX = 16


@dataclass(frozen=True)
class CropWindow:
    """Frame box ``[u0, u0 + width_px) x [v0, v0 + height_px)`` (may extend past the frame,
    which reads as white / no depth) resized to ``out_height_px x out_width_px``."""

    u0: int
    v0: int
    width_px: int
    height_px: int
    out_width_px: int
    out_height_px: int

    def crop_K(self, K: np.ndarray) -> np.ndarray:
        """(3, 3) intrinsics of the resized crop (module docstring)."""
        su, sv = self.out_width_px / self.width_px, self.out_height_px / self.height_px
        to_crop = np.array(
            [
                [su, 0.0, (0.5 - self.u0) * su - 0.5],
                [0.0, sv, (0.5 - self.v0) * sv - 0.5],
                [0, 0, 1],
            ]
        )
        return to_crop @ np.asarray(K, dtype=np.float64)

    def nearest_source(self) -> tuple[np.ndarray, np.ndarray]:
        """Frame row (out_h,) and column (out_w,) whose pixel contains each crop pixel's centre."""
        rows = self.v0 + (np.arange(self.out_height_px) + 0.5) * self.height_px / self.out_height_px
        cols = self.u0 + (np.arange(self.out_width_px) + 0.5) * self.width_px / self.out_width_px
        return np.floor(rows).astype(np.int64), np.floor(cols).astype(np.int64)


def window_for(mask: np.ndarray, config: DepthConfig) -> CropWindow:
    """The crop of a frame whose object is ``mask (H, W)`` (config.crop, module docstring)."""
    h, w = mask.shape
    size = config.image_size_px
    if config.crop == "full":
        scale = size / max(h, w)
        out_h, out_w = (
            max(SIZE_MULTIPLE_PX, int(round(n * scale / SIZE_MULTIPLE_PX)) * SIZE_MULTIPLE_PX)
            for n in (h, w)
        )
        return CropWindow(0, 0, w, h, out_w, out_h)
    cu, cv, side = crop_window(mask, PreprocessConfig(crop="mask", mask_fill=config.mask_fill))
    side_px = max(int(round(side)), 1)
    u0, v0 = int(round(cu - side_px / 2.0)), int(round(cv - side_px / 2.0))
    return CropWindow(u0, v0, side_px, side_px, size, size)


def crop_rgb(rgb: np.ndarray, window: CropWindow) -> np.ndarray:
    """``rgb (H, W, 3)`` uint8 cut to ``window`` (white outside the frame) and resized."""
    h, w = rgb.shape[:2]
    canvas = np.full((window.height_px, window.width_px, 3), 255, dtype=np.uint8)
    su0, sv0 = max(window.u0, 0), max(window.v0, 0)
    su1, sv1 = min(window.u0 + window.width_px, w), min(window.v0 + window.height_px, h)
    if su1 > su0 and sv1 > sv0:
        canvas[sv0 - window.v0 : sv1 - window.v0, su0 - window.u0 : su1 - window.u0] = rgb[
            sv0:sv1, su0:su1
        ]
    x = torch.from_numpy(canvas).permute(2, 0, 1).unsqueeze(0).float()  # (1, 3, h_w, w_w)
    size = (window.out_height_px, window.out_width_px)
    x = F.interpolate(x, size=size, mode="bilinear", antialias=True, align_corners=False)
    return x[0].permute(1, 2, 0).round().clamp(0, 255).to(torch.uint8).numpy()


def crop_nearest(image: np.ndarray, window: CropWindow, fill: Any) -> np.ndarray:
    """``image (H, W)`` sampled at the crop's pixels, nearest frame pixel; ``fill`` outside."""
    h, w = image.shape
    rows, cols = window.nearest_source()
    inside = ((rows >= 0) & (rows < h))[:, None] & ((cols >= 0) & (cols < w))[None, :]
    out = image[np.clip(rows, 0, h - 1)[:, None], np.clip(cols, 0, w - 1)[None, :]]
    return np.where(inside, out, np.asarray(fill, dtype=image.dtype))


def uncrop(depth: torch.Tensor, window: CropWindow, frame_hw: tuple[int, int]) -> torch.Tensor:
    """Crop-grid ``depth (h, w)`` back on the ``frame_hw`` frame (bilinear; 0 outside the
    window): the inverse of the crop's pixel mapping, so the frame's K stays valid."""
    h, w = frame_hw
    out = torch.zeros((h, w), dtype=depth.dtype, device=depth.device)
    u0, v0 = max(window.u0, 0), max(window.v0, 0)
    u1, v1 = min(window.u0 + window.width_px, w), min(window.v0 + window.height_px, h)
    if u1 <= u0 or v1 <= v0:
        return out
    # grid_sample's align_corners=False coordinates: -1 and 1 are the crop's outer edges.
    x = (torch.arange(u0, u1, device=depth.device) - window.u0 + 0.5) / window.width_px * 2 - 1
    y = (torch.arange(v0, v1, device=depth.device) - window.v0 + 0.5) / window.height_px * 2 - 1
    gy, gx = torch.meshgrid(y.to(depth.dtype), x.to(depth.dtype), indexing="ij")
    grid = torch.stack([gx, gy], dim=-1)[None]  # (1, v1 - v0, u1 - u0, 2)
    sampled = F.grid_sample(
        depth[None, None], grid, mode="bilinear", padding_mode="border", align_corners=False
    )
    out[v0:v1, u0:u1] = sampled[0, 0]
    return out


def prepare_view(item: dict[str, Any], config: DepthConfig, name: str = "view") -> dict[str, Any]:
    """One dataset item (the datagen contract) as model inputs on the crop grid.

    Returns ``rgb (h, w, 3) uint8``, ``target (h, w) float32`` (config.target's unit, 0 where
    invalid), ``valid (h, w) bool`` (mask and depth > 0), ``K_crop (3, 3)`` and the window.
    """
    rgb, depth_m, mask, K = item["rgb"], item["depth_m"], item["mask"], item["K"]
    check_view(rgb, depth_m, np.asarray(K), mask, name, MIN_VALID_PX)
    if config.isolate:
        rgb = np.where(mask[..., None], rgb, np.uint8(255))  # (H, W, 3)
    window = window_for(mask, config)
    valid = crop_nearest(mask & (depth_m > 0), window, False)
    target = depth_target(depth_m, config.target, item.get("bbox_diag_m"), name)
    return {
        "rgb": crop_rgb(rgb, window),
        "target": np.where(valid, crop_nearest(target, window, 0.0), np.float32(0)),
        "valid": valid,
        "K_crop": window.crop_K(np.asarray(K, dtype=np.float64)),
        "window": window,
    }


def view_name(item: dict[str, Any], index: int) -> str:
    return f"{item.get('object_id', '?')}/{item.get('view', index)}"


class DepthViews(Dataset):
    """A view dataset prepared for the depth model (runs in DataLoader workers).

    Views that cannot be read or fail validation come back as ``{"error": ...}`` records, so
    one broken view skips itself instead of ending a long run.
    """

    def __init__(self, dataset: Dataset, config: DepthConfig) -> None:
        self.dataset, self.config = dataset, config

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]  # torch's Dataset declares no __len__

    def __getitem__(self, index: int) -> dict[str, Any]:
        name = f"view {index}"
        try:
            item = self.dataset[index]
            name = view_name(item, index)
            view = prepare_view(item, self.config, name)
        except (ValueError, FileNotFoundError) as e:
            return {"index": index, "name": name, "error": str(e)}
        view.update(
            index=index,
            name=name,
            depth_m=item["depth_m"],
            mask=item["mask"],
            bbox_diag_m=float(item.get("bbox_diag_m", math.nan)),
        )
        return view


def collate(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack good views into tensors ``rgb (B, h, w, 3)``, ``target``, ``valid (B, h, w)``,
    ``bbox_diag_m (B,)``; keep the rest (windows, frames) as lists; errors under "skipped"."""
    good = [r for r in records if "error" not in r]
    batch: dict[str, Any] = {"skipped": [r for r in records if "error" in r], "n": len(good)}
    if not good:
        return batch
    shapes = {r["rgb"].shape for r in good}
    if len(shapes) > 1:
        raise ValueError(
            f"views of different crop sizes {sorted(shapes)} in one batch: the 'full' crop "
            "needs frames of one size (use crop=mask for mixed cameras)"
        )
    for key in ("rgb", "target", "valid"):
        batch[key] = torch.from_numpy(np.stack([r[key] for r in good]))
    batch["bbox_diag_m"] = torch.tensor([r["bbox_diag_m"] for r in good], dtype=torch.float64)
    for key in ("index", "name", "window", "K_crop", "depth_m", "mask"):
        batch[key] = [r[key] for r in good]
    return batch


def flip_batch(
    batch: dict[str, Any], p: float, generator: torch.Generator
) -> dict[str, torch.Tensor]:
    """Training tensors with each view mirrored left-right with probability ``p``, RGB, target
    and valid mask together (one draw per view from ``generator``)."""
    rgb, target, valid = batch["rgb"], batch["target"], batch["valid"]
    flip = torch.rand(rgb.shape[0], generator=generator) < p  # (B,)
    if flip.any():
        rgb, target, valid = rgb.clone(), target.clone(), valid.clone()
        rgb[flip] = rgb[flip].flip(2)
        target[flip] = target[flip].flip(2)
        valid[flip] = valid[flip].flip(2)
    return {"rgb": rgb, "target": target, "valid": valid}
