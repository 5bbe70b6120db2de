"""Depth for RGB images (the paper's use: RGB-only image2mass photos on white backgrounds).

Per image: the white background is removed (``rgb_only.white_background_mask``: gray > 253,
two erosions and two dilations, the paper's rule), the object is predicted on the run's crop,
put back on the image's own pixel grid and written as a uint16 millimetre PNG, 0 on the
background. An image that fails is skipped and listed in ``failures.json``.

K is not an input of the network; it is written beside each depth map (``<stem>.json``) so
that the map can be back-projected. Images without ``--K`` get :func:`default_K` and a warning.
A normalized run needs each object's ``bbox_diag_m`` (``--bbox-diag-m`` or ``--dims``): the
JSON then says "dims given".
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image, ImageDraw

from masslift.datagen.encode import DEPTH_PNG_SCALE, depth_to_mm, encode_png
from masslift.estimator.depth.checkpoint import load_checkpoint, model_from_checkpoint
from masslift.estimator.depth.config import DepthConfig
from masslift.estimator.depth.data import crop_rgb, uncrop, window_for
from masslift.estimator.depth.targets import check_bbox_diag_m, scale_label, target_to_metres
from masslift.estimator.rgb_only import check_K, default_K, white_background_mask
from masslift.estimator.runs import resolve_checkpoint
from masslift.fileio import atomic_write_bytes, atomic_write_json, read_json

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
MIN_IMAGE_PX = 32
PREVIEW_ROW_PX = 120
PREVIEW_MAX_ROWS = 16
MAX_REL_ERROR_SHOWN = 0.25  # the error column saturates at 25% of the true depth


def read_K(path: str | Path) -> np.ndarray | dict[str, np.ndarray]:
    """One K (.npy, or JSON ``[[...], [...], [...]]`` / ``{"K": ...}``) for every image, or a
    JSON ``{image stem: K}`` map."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--K {path}: file not found")
    if path.suffix == ".npy":
        try:
            K = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ValueError(f"--K {path}: unreadable .npy ({e})") from None
        return check_K(K, f"--K {path}")
    data = read_json(path)
    if isinstance(data, dict) and "K" not in data:
        return {str(k): check_K(v, f"--K {path}: {k!r}") for k, v in data.items()}
    return check_K(data["K"] if isinstance(data, dict) else data, f"--K {path}")


def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8; RGBA is composited on white (the renderer's background)."""
    try:
        with Image.open(path) as img:
            mode = img.mode
            if mode == "RGBA":
                white = Image.new("RGBA", img.size, (255, 255, 255, 255))
                return np.array(Image.alpha_composite(white, img).convert("RGB"))
            if mode != "RGB":
                raise ValueError(f"{path}: not an RGB image (mode {mode}); convert it to RGB")
            rgb = np.array(img)
    except OSError as e:
        raise ValueError(f"{path}: unreadable image ({e})") from None
    if min(rgb.shape[:2]) < MIN_IMAGE_PX:
        raise ValueError(f"{path}: {rgb.shape[1]} x {rgb.shape[0]} px, need >= {MIN_IMAGE_PX}")
    return rgb


class DepthPredictor:
    """A trained depth model with its crop: ``predict(rgb, mask) -> depth_m (H, W)``."""

    def __init__(self, model, config: DepthConfig, device: str | torch.device = "cpu") -> None:
        self.model, self.config, self.device = model.eval(), config, torch.device(device)

    @classmethod
    def from_run(cls, run: str | Path, checkpoint: str | None = None, device="cpu"):
        state = load_checkpoint(resolve_checkpoint(run, checkpoint))
        return cls(model_from_checkpoint(state, device), state["config"], device)

    @torch.inference_mode()
    def predict(
        self, rgb: np.ndarray, mask: np.ndarray, bbox_diag_m: float | None = None, name="image"
    ) -> np.ndarray:
        """(H, W) float32 metres on ``mask``, 0 elsewhere. ``bbox_diag_m`` is needed by (and
        only used for) a normalized model."""
        rgb, mask = np.asarray(rgb), np.asarray(mask, dtype=bool)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"{name}: rgb must be uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}")
        if mask.shape != rgb.shape[:2]:
            raise ValueError(f"{name}: mask {mask.shape} does not match the image {rgb.shape[:2]}")
        if not mask.any():
            raise ValueError(f"{name}: the object mask is empty (an all-white image?)")
        if self.config.target == "normalized" and bbox_diag_m is None:
            raise ValueError(
                f"{name}: this run predicts depth / bbox_diag_m; give the object's dimensions "
                "(--bbox-diag-m or --dims) or use a metric run"
            )
        if self.config.isolate:
            rgb = np.where(mask[..., None], rgb, np.uint8(255))
        window = window_for(mask, self.config)
        x = torch.from_numpy(crop_rgb(rgb, window))[None].to(self.device)  # (1, h, w, 3)
        depth, _ = self.model(x)
        diag = None if bbox_diag_m is None else check_bbox_diag_m(bbox_diag_m, name)
        metres = target_to_metres(depth[0].float().cpu(), self.config.target, diag)
        frame = uncrop(metres, window, mask.shape).numpy()
        return np.where(mask, frame, np.float32(0)).astype(np.float32)


def _diagonals(bbox_diag_m: float | None, dims_path: str | Path | None) -> dict | float | None:
    if dims_path is None:
        return bbox_diag_m
    data = read_json(dims_path)
    if not isinstance(data, dict):
        raise ValueError(f"--dims {dims_path}: expected {{image stem: [dx, dy, dz] or diagonal}}")
    out = {}
    for stem, value in data.items():
        v = np.asarray(value, dtype=np.float64)
        diag = float(np.linalg.norm(v)) if v.shape == (3,) else float(v) if v.ndim == 0 else None
        if diag is None:
            raise ValueError(f"--dims {dims_path}: {stem!r} must be 3 dimensions or a diagonal")
        out[str(stem)] = check_bbox_diag_m(diag, f"--dims {dims_path}: {stem!r}")
    return out


def read_true_depth(folder: Path, stem: str, shape: tuple[int, int]) -> np.ndarray | None:
    """``<stem>.npy`` (metres) or ``<stem>.png`` (uint16 mm) from ``folder``, if there."""
    for path in (folder / f"{stem}.npy", folder / f"{stem}.png"):
        if path.is_file():
            if path.suffix == ".npy":
                depth = np.load(path, allow_pickle=False).astype(np.float32)
            else:
                with Image.open(path) as img:
                    depth = np.array(img).astype(np.float32) / DEPTH_PNG_SCALE
            if depth.shape != shape:
                raise ValueError(f"{path}: true depth {depth.shape} does not match image {shape}")
            return depth
    return None


def predict_folder(
    run: str | Path,
    images_dir: str | Path,
    out_dir: str | Path,
    *,
    K_path: str | Path | None = None,
    bbox_diag_m: float | None = None,
    dims_path: str | Path | None = None,
    true_dir: str | Path | None = None,
    checkpoint: str | None = None,
    device: str | torch.device = "cpu",
) -> list[dict[str, Any]]:
    """Predict every PNG / JPEG in ``images_dir`` into ``out_dir`` (``<stem>.png`` depth,
    ``<stem>.json`` K and scale, ``preview.png``); returns one record per image. An image that
    fails is skipped and listed in ``failures.json`` (ValueError only if every one fails)."""
    images_dir, out_dir = Path(images_dir), Path(out_dir)
    if not images_dir.is_dir():
        raise FileNotFoundError(f"--images {images_dir}: folder not found")
    if out_dir.resolve() == images_dir.resolve():
        raise ValueError(f"--out {out_dir}: must differ from --images (depth PNGs share names)")
    paths = sorted(p for p in images_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise FileNotFoundError(f"--images {images_dir}: no {'/'.join(IMAGE_SUFFIXES)} images")
    predictor = DepthPredictor.from_run(run, checkpoint, device)
    Ks = None if K_path is None else read_K(K_path)
    diagonals = _diagonals(bbox_diag_m, dims_path)
    records, failures = [], []
    rows: list[np.ndarray] = []
    for path in paths:
        try:
            record, depth_m, rgb = _predict_image(predictor, path, out_dir, Ks, diagonals)
        except (ValueError, OSError) as e:  # a bad image is recorded and skipped
            failures.append({"image": path.name, "error": str(e)})
            print(f"depth predict: skipped {path.name}: {e}", file=sys.stderr)
            continue
        records.append(record)
        if len(rows) < PREVIEW_MAX_ROWS:
            h, w = depth_m.shape
            true = None if true_dir is None else read_true_depth(Path(true_dir), path.stem, (h, w))
            rows.append(_preview_row(rgb, true, depth_m))
    atomic_write_json(out_dir / "failures.json", failures)
    if not records:
        raise ValueError(f"--images {images_dir}: every image failed (see {out_dir}/failures.json)")
    atomic_write_bytes(out_dir / "preview.png", encode_png(_sheet(rows)))
    return records


def _predict_image(predictor: DepthPredictor, path: Path, out_dir: Path, Ks, diagonals):
    """One image's depth PNG and JSON: (its record, depth (H, W) m, rgb (H, W, 3))."""
    rgb = read_rgb(path)
    h, w = rgb.shape[:2]
    K, source = _K_for(Ks, path, w, h)
    if abs(K[0, 2] - w / 2) > w / 4 or abs(K[1, 2] - h / 2) > h / 4:
        raise ValueError(
            f"{path}: {w} x {h} px, but K's principal point ({K[0, 2]}, {K[1, 2]}) is not "
            "in the image's central half: K is for another image size"
        )
    diag = diagonals.get(path.stem) if isinstance(diagonals, dict) else diagonals
    mask = white_background_mask(rgb)
    if not mask.any():
        raise ValueError(f"{path}: no object pixels (every pixel is white, gray > 253)")
    depth_m = predictor.predict(rgb, mask, diag, name=str(path))
    atomic_write_bytes(out_dir / f"{path.stem}.png", encode_png(_to_mm(depth_m, mask, path)))
    record = {
        "image": path.name,
        "depth_png": f"{path.stem}.png",
        "K": K.tolist(),
        "K_source": source,
        "target": predictor.config.target,
        "scale": scale_label(predictor.config.target),
        "bbox_diag_m": diag,
    }
    atomic_write_json(out_dir / f"{path.stem}.json", record)
    return record, depth_m, rgb


def _K_for(Ks, path: Path, w: int, h: int) -> tuple[np.ndarray, str]:
    if isinstance(Ks, dict) and path.stem in Ks:
        return Ks[path.stem], "--K"
    if isinstance(Ks, np.ndarray):
        return Ks, "--K"
    print(
        f"depth predict: warning: {path.name} has no K; using default_K (the Kinect's field "
        f"of view scaled to the image width, principal point at the centre)",
        file=sys.stderr,
    )
    return default_K(h, w), "default (Kinect field of view, centred)"


def _to_mm(depth_m: np.ndarray, mask: np.ndarray, path: Path) -> np.ndarray:
    # At least 1 mm on the object: 0 means "no depth" in the file format.
    mm = depth_to_mm(depth_m, what=str(path))
    return np.where(mask, np.maximum(mm, 1), 0).astype(np.uint16)


def _colour(depth_m: np.ndarray, lo: float, hi: float) -> np.ndarray:
    import matplotlib

    out = np.full((*depth_m.shape, 3), 255, dtype=np.uint8)
    valid = depth_m > 0
    t = np.clip((depth_m[valid] - lo) / max(hi - lo, 1e-9), 0, 1)
    out[valid] = np.rint(matplotlib.colormaps["turbo"](t)[:, :3] * 255).astype(np.uint8)
    return out


def _preview_row(rgb: np.ndarray, true: np.ndarray | None, pred: np.ndarray) -> np.ndarray:
    """RGB | true depth | predicted depth | relative error, true and predicted on one scale."""
    shown = [d[d > 0] for d in (pred, true) if d is not None and (d > 0).any()]
    both = np.concatenate(shown) if shown else np.array([0.0, 1.0])
    lo, hi = float(both.min()), float(both.max())
    blank = np.full_like(rgb, 255)
    tiles = [rgb, blank if true is None else _colour(true, lo, hi), _colour(pred, lo, hi), blank]
    if true is not None:
        ok = (true > 0) & (pred > 0)
        err = np.zeros_like(pred)
        err[ok] = np.abs(pred[ok] - true[ok]) / true[ok]
        tiles[3] = _colour(np.where(ok, err + 1e-9, 0), 0.0, MAX_REL_ERROR_SHOWN)
    h, w = rgb.shape[:2]
    size = (max(1, round(w * PREVIEW_ROW_PX / h)), PREVIEW_ROW_PX)
    return np.concatenate([np.asarray(Image.fromarray(t).resize(size)) for t in tiles], axis=1)


def _sheet(rows: list[np.ndarray]) -> np.ndarray:
    width = max(r.shape[1] for r in rows)
    title_px = 18
    sheet = Image.new("RGB", (width, title_px + PREVIEW_ROW_PX * len(rows)), "white")
    text = f"RGB | true | predicted | |error| / true (0 to {MAX_REL_ERROR_SHOWN:.0%}), near = blue"
    ImageDraw.Draw(sheet).text((4, 3), text, fill="black")
    for i, row in enumerate(rows):
        sheet.paste(Image.fromarray(row), (0, title_px + i * PREVIEW_ROW_PX))
    return np.asarray(sheet)
