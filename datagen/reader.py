"""Read a generated dataset: a ``torch.utils.data.Dataset`` over views (the dataset contract).

``RGBDDataset(root, split)[i]`` is a dict of numpy arrays and Python scalars (no tensors, so
consumers build their own transforms):

=====================  =====================  ==================================================
key                    type, shape            meaning
=====================  =====================  ==================================================
``rgb``                uint8 (H, W, 3)        colour image, white background
``depth_m``            float32 (H, W)         planar depth in metres, 0 where no object (and
                                              on transparent parts, as with a real Kinect)
``mask``               bool (H, W)            object pixels
``K``                  float64 (3, 3)         intrinsics
``T_obj_cam``          float64 (4, 4)         camera pose in the object frame, OpenCV axes
``surface_points_m``   float32 (2048, 3)      uniform samples of the whole surface, object frame
``mass_kg``            float                  true mass
``dims_m``             float64 (3,)           bounding-box extents in the object frame
``bbox_diag_m``        float                  norm of ``dims_m`` (the depth normaliser)
``volume_m3``          float                  solid volume (material only)
``category``,          str                    labels; views ``turntable_000`` ... ``right``
``material``,
``object_id``,
``view``
=====================  =====================  ==================================================

In ``tabletop`` datasets the depth and RGB show the whole scene (table, floor) and ``mask``
marks the object. Opt-in extras (``extras=``): ``depth_norm`` float32 (H, W), the depth divided by
``bbox_diag_m`` (the paper's normalized depth target), and ``points_cam_m`` float32 (N, 3), the
view's back-projected point cloud in the camera frame (variable N: needs a custom collate).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image
from torch.utils.data import Dataset

from masslift.datagen.encode import DEPTH_PNG_SCALE, scatter_depth
from masslift.datagen.generate import CAMERAS_JSON, DEPTH_NPY, SURFACE_NPY, view_png
from masslift.datagen.index import MANIFEST, OBJECTS_DIR, SPLIT_JSON
from masslift.fileio import read_json
from masslift.sensor.camera import backproject

READER_SPLITS = ("train", "test", "all")
EXTRAS = ("depth_norm", "points_cam_m")
DEPTH_SOURCES = ("float", "png")
_OBJECT_COLUMNS = [
    "object_id",
    "category",
    "material",
    "source",
    "mass_kg",
    "dim_x_m",
    "dim_y_m",
    "dim_z_m",
    "bbox_diag_m",
    "volume_m3",
    "split",
]


def normalize_depth(depth_m: np.ndarray, bbox_diag_m: float) -> np.ndarray:
    """Depth divided by the bounding-box diagonal (0 stays 0): the depth estimator's target."""
    if not bbox_diag_m > 0:
        raise ValueError(f"bbox_diag_m must be positive, got {bbox_diag_m}")
    return (np.asarray(depth_m, dtype=np.float32) / np.float32(bbox_diag_m)).astype(np.float32)


def denormalize_depth(depth_norm: np.ndarray, bbox_diag_m: float) -> np.ndarray:
    """Inverse of :func:`normalize_depth`."""
    return (np.asarray(depth_norm, dtype=np.float32) * np.float32(bbox_diag_m)).astype(np.float32)


def read_png(path: Path) -> np.ndarray:
    try:
        with Image.open(path) as img:
            return np.array(img)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: file not found") from None
    except OSError as e:
        raise ValueError(f"{path}: unreadable PNG ({e})") from None


# What a full frame holds outside a view's crop: white, no depth, not the object.
_OUTSIDE = {"rgb": 255, "depth": 0, "mask": False}


def read_view_png(object_folder: Path, kind: str, view: str, cameras: dict) -> np.ndarray:
    """The full (H, W[, 3]) frame of a view's ``kind`` ("rgb", "depth", "mask") PNG: datagen
    stores the view's crop, placed at its ``crop_top_left_px`` (see generate.py)."""
    path = object_folder / view_png(kind, view)
    crop = read_png(path)
    record = _view_record(object_folder, view, cameras)
    top, left = record["crop_top_left_px"]
    h, w = cameras["height_px"], cameras["width_px"]
    if not (0 <= top and top + crop.shape[0] <= h and 0 <= left and left + crop.shape[1] <= w):
        raise ValueError(
            f"{path}: crop {crop.shape[:2]} at ({top}, {left}) lies outside the {h}x{w} frame"
        )
    frame = np.full((h, w, *crop.shape[2:]), _OUTSIDE[kind], dtype=crop.dtype)
    frame[top : top + crop.shape[0], left : left + crop.shape[1]] = crop
    return frame


def _view_record(object_folder: Path, view: str, cameras: dict) -> dict:
    where = object_folder / CAMERAS_JSON
    record = cameras.get("views", {}).get(view)
    if record is None:
        raise ValueError(f"{where}: no view {view!r}")
    missing = [k for k in ("depth_values", "crop_top_left_px") if k not in record]
    if missing:
        raise ValueError(
            f"{where}: view {view!r} has no {' or '.join(missing)} (a dataset of an older "
            f"format: generate it again with this version)"
        )
    return record


def read_float_depth(object_folder: Path, view: str, cameras: dict | None = None) -> np.ndarray:
    """(H, W) float32 depth of ``view``: its run of depth_m.npy on the depth PNG's pixels."""
    cameras = cameras if cameras is not None else read_json(object_folder / CAMERAS_JSON)
    where = object_folder / CAMERAS_JSON
    start, stop = _view_record(object_folder, view, cameras)["depth_values"]
    path = object_folder / DEPTH_NPY
    try:
        values = np.load(path, mmap_mode="r", allow_pickle=False)  # reads only this view's run
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: file not found") from None
    if not 0 <= start <= stop <= len(values):
        raise ValueError(f"{where}: depth_values {[start, stop]} of view {view!r} outside {path}")
    depth_mm = read_view_png(object_folder, "depth", view, cameras)
    return scatter_depth(depth_mm, values[start:stop], f"{path} (view {view!r})")


class RGBDDataset(Dataset):
    """Views of a dataset written by ``masslift datagen`` (see the module docstring)."""

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        extras: tuple[str, ...] = (),
        depth_source: str = "float",
    ) -> None:
        self.root = Path(root)
        if split not in READER_SPLITS:
            raise ValueError(f"split {split!r} not in {READER_SPLITS}")
        unknown = sorted(set(extras) - set(EXTRAS))
        if unknown:
            raise ValueError(f"unknown extras {unknown}; choose from {EXTRAS}")
        if depth_source not in DEPTH_SOURCES:
            raise ValueError(f"depth_source {depth_source!r} not in {DEPTH_SOURCES}")
        self.split, self.extras, self.depth_source = split, tuple(extras), depth_source
        manifest_path = self.root / MANIFEST
        if not manifest_path.exists():
            raise FileNotFoundError(
                f"{manifest_path}: not found (is {self.root} a dataset made by masslift datagen?)"
            )
        views = pd.read_parquet(manifest_path)
        split_path = self.root / SPLIT_JSON
        if split_path.exists():
            sides = json.loads(split_path.read_text())
            overlap = set(sides["train"]) & set(sides["test"])
            if overlap:
                raise ValueError(f"{split_path}: objects in both train and test: {sorted(overlap)}")
        if split != "all":
            views = views[views["split"] == split]
        self.views = views.reset_index(drop=True)
        self.objects = (
            self.views[_OBJECT_COLUMNS].drop_duplicates("object_id").reset_index(drop=True)
        )
        self._cameras: dict[str, dict] = {}
        self._surface: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.views)

    def _object_folder(self, object_id: str) -> Path:
        return self.root / OBJECTS_DIR / object_id

    def _camera(self, object_id: str) -> dict:
        if object_id not in self._cameras:
            path = self._object_folder(object_id) / CAMERAS_JSON
            try:
                self._cameras[object_id] = json.loads(path.read_text())
            except FileNotFoundError:
                raise FileNotFoundError(f"{path}: file not found") from None
        return self._cameras[object_id]

    def _surface_points(self, object_id: str) -> np.ndarray:
        if object_id not in self._surface:
            path = self._object_folder(object_id) / SURFACE_NPY
            self._surface[object_id] = np.load(path, allow_pickle=False)
        return self._surface[object_id].copy()

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} views")
        row = self.views.iloc[i]
        oid, view = str(row["object_id"]), str(row["view"])
        folder = self._object_folder(oid)
        cams = self._camera(oid)
        if self.depth_source == "float":
            depth = read_float_depth(folder, view, cams)
        else:
            depth_mm = read_view_png(folder, "depth", view, cams)
            depth = depth_mm.astype(np.float32) / DEPTH_PNG_SCALE
        dims = np.array([row["dim_x_m"], row["dim_y_m"], row["dim_z_m"]], dtype=np.float64)
        K = np.asarray(cams["K"], dtype=np.float64)
        item = {
            "rgb": read_view_png(folder, "rgb", view, cams),
            "depth_m": depth,
            "mask": read_view_png(folder, "mask", view, cams),
            "K": K,
            "T_obj_cam": np.asarray(cams["views"][view]["T_obj_cam"], dtype=np.float64),
            "surface_points_m": self._surface_points(oid),
            "mass_kg": float(row["mass_kg"]),
            "dims_m": dims,
            "bbox_diag_m": float(row["bbox_diag_m"]),
            "volume_m3": float(row["volume_m3"]),
            "category": str(row["category"]),
            "material": str(row["material"]),
            "object_id": oid,
            "view": view,
        }
        if "depth_norm" in self.extras:
            item["depth_norm"] = normalize_depth(depth, item["bbox_diag_m"])
        if "points_cam_m" in self.extras:
            item["points_cam_m"] = backproject(depth, K, item["mask"]).astype(np.float32)
        return item
