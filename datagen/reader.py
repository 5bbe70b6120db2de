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

from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image
from torch.utils.data import Dataset

from masslift.datagen.encode import scatter_depth
from masslift.datagen.generate import CAMERAS_JSON, DEPTH_NPY, SURFACE_NPY, view_png
from masslift.datagen.index import MANIFEST, MANIFEST_COLUMNS, OBJECTS_DIR, SPLIT_JSON, VIEW_COLUMNS
from masslift.fileio import read_json
from masslift.sensor.geometry import backproject

READER_SPLITS = ("train", "test", "all")
EXTRAS = ("depth_norm", "points_cam_m")
_OBJECT_COLUMNS = [c for c in MANIFEST_COLUMNS if c not in VIEW_COLUMNS]
# What a full frame holds outside a view's crop: white, no depth, not the object.
_OUTSIDE = {"rgb": 255, "depth": 0, "mask": False}


def read_png(path: Path) -> np.ndarray:
    try:
        with Image.open(path) as img:
            return np.array(img)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: file not found") from None
    except OSError as e:
        raise ValueError(f"{path}: unreadable PNG ({e})") from None


def read_view_png(object_folder: Path, kind: str, view: str, cameras: dict) -> np.ndarray:
    """The full (H, W[, 3]) frame of a view's ``kind`` ("rgb", "depth", "mask") PNG: datagen
    stores the view's crop, placed at its ``crop_top_left_px`` (see generate.py)."""
    path = object_folder / view_png(kind, view)
    crop = read_png(path)
    top, left = _view_record(object_folder, view, cameras)["crop_top_left_px"]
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
    start, stop = _view_record(object_folder, view, cameras)["depth_values"]
    path = object_folder / DEPTH_NPY
    values = np.load(path, mmap_mode="r", allow_pickle=False)  # reads only this view's run
    if not 0 <= start <= stop <= len(values):
        where = object_folder / CAMERAS_JSON
        raise ValueError(f"{where}: depth_values {[start, stop]} of view {view!r} outside {path}")
    depth_mm = read_view_png(object_folder, "depth", view, cameras)
    return scatter_depth(depth_mm, values[start:stop], f"{path} (view {view!r})")


class RGBDDataset(Dataset):
    """Views of a dataset written by ``masslift datagen`` (see the module docstring)."""

    def __init__(
        self, root: str | Path, split: str = "train", *, extras: tuple[str, ...] = ()
    ) -> None:
        self.root = Path(root)
        if split not in READER_SPLITS:
            raise ValueError(f"split {split!r} not in {READER_SPLITS}")
        unknown = sorted(set(extras) - set(EXTRAS))
        if unknown:
            raise ValueError(f"unknown extras {unknown}; choose from {EXTRAS}")
        self.split, self.extras = split, tuple(extras)
        manifest_path = self.root / MANIFEST
        if not manifest_path.exists():
            raise FileNotFoundError(
                f"{manifest_path}: not found (is {self.root} a dataset made by masslift datagen?)"
            )
        views = pd.read_parquet(manifest_path)
        missing = [c for c in MANIFEST_COLUMNS if c not in views.columns]
        if missing:
            raise ValueError(f"{manifest_path}: missing columns {missing} (see MANIFEST_COLUMNS)")
        split_path = self.root / SPLIT_JSON
        if split_path.exists():
            sides = read_json(split_path)
            overlap = set(sides["train"]) & set(sides["test"])
            if overlap:
                raise ValueError(f"{split_path}: objects in both train and test: {sorted(overlap)}")
        if split != "all":
            views = views[views["split"] == split]
        self.views = views.reset_index(drop=True)
        self.objects = (
            self.views[_OBJECT_COLUMNS].drop_duplicates("object_id").reset_index(drop=True)
        )
        self._cameras: dict[str, dict] = {}  # object id -> its cameras.json
        self._surface: dict[str, np.ndarray] = {}  # object id -> (2048, 3) float32

    def __len__(self) -> int:
        return len(self.views)

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} views")
        row = self.views.iloc[i]
        oid, view = str(row["object_id"]), str(row["view"])
        folder = self.root / OBJECTS_DIR / oid
        if oid not in self._cameras:
            self._cameras[oid] = read_json(folder / CAMERAS_JSON)
            self._surface[oid] = np.load(folder / SURFACE_NPY, allow_pickle=False)
        cams = self._cameras[oid]
        depth = read_float_depth(folder, view, cams)
        K = np.asarray(cams["K"], dtype=np.float64)
        item = {
            "rgb": read_view_png(folder, "rgb", view, cams),
            "depth_m": depth,
            "mask": read_view_png(folder, "mask", view, cams),
            "K": K,
            "T_obj_cam": np.asarray(cams["views"][view]["T_obj_cam"], dtype=np.float64),
            "surface_points_m": self._surface[oid].copy(),
            "mass_kg": float(row["mass_kg"]),
            "dims_m": row[["dim_x_m", "dim_y_m", "dim_z_m"]].to_numpy(dtype=np.float64),
            "bbox_diag_m": float(row["bbox_diag_m"]),
            "volume_m3": float(row["volume_m3"]),
            "category": str(row["category"]),
            "material": str(row["material"]),
            "object_id": oid,
            "view": view,
        }
        if "depth_norm" in self.extras:
            item["depth_norm"] = depth / np.float32(item["bbox_diag_m"])  # (H, W) float32
        if "points_cam_m" in self.extras:
            item["points_cam_m"] = backproject(depth, K, item["mask"]).astype(np.float32)
        return item
