"""RGB-only mass datasets: colour images with masses and no depth (image2mass, phone photos).

Two layouts are read, each into the items of :class:`RGBOnlyDataset` (the keys of
``masslift.datagen.reader.RGBDDataset`` less the depth and the privileged 3-D ground truth):

- **A folder of images with a CSV** (``labels.csv`` unless named): columns ``image`` (a path
  relative to the CSV), ``mass_kg``, and optionally ``mask`` (a PNG, nonzero = object),
  ``dim_x_m``/``dim_y_m``/``dim_z_m`` (the object's box, m), ``category``, ``material``.
- **image2mass** (Standley et al. 2017, the paper's data; see docs/paper_notes.md, "image2mass
  data"): its training folder holds one lz4-compressed pickle per item with ``weight`` (lb),
  ``image_data`` (encoded image bytes) and ``dimensions`` (inches); its test file is one
  pickle of ``(image, mask, density, dims, rect, weight)`` tuples. Pickles run code when
  loaded: read only files you trust.

Without a mask, the object is what is not the white product-photo background (gray > 253,
cleaned by two 3 x 3 openings as the paper does). Without intrinsics, ``default_K`` gives the
Kinect v1 focal length scaled to the image width and says so once in a warning.
"""

from __future__ import annotations

import io
import math
import pickle
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image
from scipy import ndimage
from torch.utils.data import Dataset

KG_PER_LB = 0.45359237
M_PER_IN = 0.0254
# The simulated Kinect's focal length at its 640 px width (masslift.sensor.KinectCamera).
KINECT_FX_PX, KINECT_WIDTH_PX = 588.0, 640
DIM_COLUMNS = ("dim_x_m", "dim_y_m", "dim_z_m")
I2M_TEST_FIELDS = ("image", "mask", "density", "dims", "rect", "weight")


def default_K(height_px: int, width_px: int) -> np.ndarray:
    """(3, 3) intrinsics for an image without them: the Kinect's horizontal field of view
    (fx = 588 px at 640 px wide, scaled to the width), square pixels, centred principal point.
    Metric depth predicted under a guessed K is only as right as the guess."""
    f_px = KINECT_FX_PX * width_px / KINECT_WIDTH_PX
    return np.array([[f_px, 0.0, width_px / 2.0], [0.0, f_px, height_px / 2.0], [0.0, 0.0, 1.0]])


def white_background_mask(rgb: np.ndarray) -> np.ndarray:
    """(H, W) bool object mask of a product photo: pixels with gray <= 253, opened with a
    3 x 3 square twice (two erosions, then two dilations: the paper's rule), so isolated
    specks of the background go, then with holes filled, so a white label inside the object
    stays object."""
    rgb = check_rgb(rgb, "rgb")
    gray = np.asarray(Image.fromarray(rgb).convert("L"))
    square = np.ones((3, 3), bool)
    # border_value=1: the frame's edge does not erode an object that touches it (cv2's default).
    mask = ndimage.binary_erosion(gray <= 253, square, iterations=2, border_value=1)
    mask = ndimage.binary_dilation(mask, square, iterations=2)
    return ndimage.binary_fill_holes(mask)


def check_K(K, name: str) -> np.ndarray:
    """``K`` as a (3, 3) float64 pinhole matrix with positive focal lengths."""
    K = np.array(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise ValueError(f"{name}: expected a finite 3 x 3 intrinsic matrix, got shape {K.shape}")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise ValueError(f"{name}: not a pinhole matrix (fx, fy > 0, last row 0 0 1): {K.tolist()}")
    return K


def check_rgb(rgb: np.ndarray, name: str) -> np.ndarray:
    """``rgb`` as (H, W, 3) uint8; a gray or RGBA image is converted, anything else refused."""
    rgb = np.asarray(rgb)
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[..., None], 3, axis=2)
    if rgb.ndim != 3 or rgb.shape[2] not in (3, 4) or min(rgb.shape[:2]) < 8:
        raise ValueError(f"{name}: expected an (H, W, 3) colour image, got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"{name}: expected uint8 pixels, got {rgb.dtype}")
    return np.ascontiguousarray(rgb[..., :3])


def decode_image(data: bytes | np.ndarray, name: str) -> np.ndarray:
    """(H, W, 3) uint8 from encoded bytes (PNG, JPEG, ...) or an array."""
    if isinstance(data, bytes | bytearray):
        try:
            with Image.open(io.BytesIO(data)) as img:
                return check_rgb(np.array(img.convert("RGB")), name)
        except OSError as e:
            raise ValueError(f"{name}: undecodable image bytes ({e})") from None
    return check_rgb(data, name)


class RGBOnlyDataset(Dataset):
    """Items ``{rgb (H, W, 3) uint8, mask (H, W) bool, K (3, 3), mass_kg, dims_m (3,) or None,
    bbox_diag_m or None, category, material, object_id, view}``; ``depth_m`` is absent (a depth
    model fills it in, see ``masslift.estimator.depth``). Build with :meth:`from_csv` or
    :meth:`from_image2mass`."""

    def __init__(self, records: list[dict], where: str, K: np.ndarray | None = None) -> None:
        if not records:
            raise ValueError(f"{where}: no items")
        self.records, self.where = records, where
        self.K = None if K is None else check_K(K, f"{where}: K")
        self._warned_K = K is not None

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} items of {self.where}")
        record = self.records[i]
        name = f"{self.where} item {record['object_id']}"
        rgb = decode_image(record["load_rgb"](), name)
        mask = record.get("load_mask")
        mask = white_background_mask(rgb) if mask is None else np.asarray(mask(), bool)
        if mask.shape != rgb.shape[:2]:
            raise ValueError(f"{name}: mask shape {mask.shape} != image shape {rgb.shape[:2]}")
        if not mask.any():
            raise ValueError(f"{name}: empty mask (no object pixels)")
        if not self._warned_K:
            warnings.warn(
                f"{self.where}: images carry no intrinsics; using default_K (the Kinect's field "
                f"of view scaled to the image width)",
                stacklevel=2,
            )
            self._warned_K = True
        dims = record.get("dims_m")
        return {
            "rgb": rgb,
            "mask": mask,
            "K": default_K(*rgb.shape[:2]) if self.K is None else self.K.copy(),
            "mass_kg": record["mass_kg"],
            "dims_m": None if dims is None else dims.copy(),
            "bbox_diag_m": None if dims is None else float(np.linalg.norm(dims)),
            "category": record.get("category", "?"),
            "material": record.get("material", "?"),
            "object_id": record["object_id"],
            "view": "rgb",
        }

    @classmethod
    def from_csv(cls, path: str | Path, K: np.ndarray | None = None) -> RGBOnlyDataset:
        """A folder (its ``labels.csv``) or a CSV file; see the module docstring for columns.
        ``K``: the (3, 3) intrinsics of every image, if known."""
        path = Path(path)
        csv = path / "labels.csv" if path.is_dir() else path
        if not csv.is_file():
            raise FileNotFoundError(f"{csv}: not found (an RGB-only folder needs labels.csv)")
        table = pd.read_csv(csv)
        missing = [c for c in ("image", "mass_kg") if c not in table.columns]
        if missing:
            raise ValueError(f"{csv}: missing column(s) {missing}")
        has_dims = all(c in table.columns for c in DIM_COLUMNS)
        records = []
        for row_no, row in enumerate(table.itertuples(index=False), start=2):
            where = f"{csv} row {row_no}"
            image = csv.parent / str(row.image)
            if not image.is_file():
                raise FileNotFoundError(f"{where}: image {image} not found")
            record = {
                "object_id": image.stem,
                "mass_kg": _positive(row.mass_kg, f"{where}: mass_kg"),
                "load_rgb": _FileReader(image),
            }
            mask = getattr(row, "mask", None)
            if isinstance(mask, str) and mask:
                if not (csv.parent / mask).is_file():
                    raise FileNotFoundError(f"{where}: mask {csv.parent / mask} not found")
                record["load_mask"] = _FileReader(csv.parent / mask, mask=True)
            if has_dims:
                record["dims_m"] = np.array(
                    [_positive(getattr(row, c), f"{where}: {c}") for c in DIM_COLUMNS]
                )
            for label in ("category", "material"):
                value = getattr(row, label, None)
                if isinstance(value, str) and value:
                    record[label] = value
            records.append(record)
        return cls(records, str(csv), K)

    @classmethod
    def from_image2mass(cls, path: str | Path, K: np.ndarray | None = None) -> RGBOnlyDataset:
        """image2mass's training folder (``*.lz4`` pickles) or its test pickle (a file)."""
        path = Path(path)
        if path.is_dir():
            files = sorted(p for p in path.iterdir() if p.is_file())
            if not files:
                raise FileNotFoundError(f"{path}: no item files (image2mass training folder?)")
            return cls([_i2m_train_record(p) for p in files], str(path), K)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: not found (image2mass test pickle or train folder)")
        with open(path, "rb") as f:
            items = pickle.load(f)  # noqa: S301 - the module docstring: trusted files only
        if not isinstance(items, list | tuple):
            raise ValueError(f"{path}: expected a list of {I2M_TEST_FIELDS} tuples")
        records = [_i2m_test_record(path, i, item) for i, item in enumerate(items)]
        return cls(records, str(path), K)


class _FileReader:
    """Reads an image file when called (picklable, for DataLoader workers)."""

    def __init__(self, path: Path, mask: bool = False) -> None:
        self.path, self.mask = path, mask

    def __call__(self) -> np.ndarray:
        try:
            with Image.open(self.path) as img:
                return np.array(img.convert("L")) > 0 if self.mask else np.array(img)
        except OSError as e:
            raise ValueError(f"{self.path}: unreadable image ({e})") from None


class _Constant:
    def __init__(self, value) -> None:
        self.value = value

    def __call__(self):
        return self.value


def _positive(value, where: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}={value!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{where}={value!r} must be finite and > 0")
    return value


def _dims_m(dims_in, where: str) -> np.ndarray:
    dims = np.asarray(dims_in, dtype=np.float64).reshape(-1)
    if dims.shape != (3,):
        raise ValueError(f"{where}: dimensions must be 3 values (inches), got {dims_in!r}")
    return np.array([_positive(d, f"{where}: dimension") for d in dims]) * M_PER_IN


def _i2m_train_record(path: Path) -> dict:
    import lz4.frame

    try:
        item = pickle.loads(lz4.frame.decompress(path.read_bytes()))  # noqa: S301
    except (RuntimeError, pickle.UnpicklingError, EOFError) as e:
        raise ValueError(f"{path}: not an lz4-compressed image2mass pickle ({e})") from None
    missing = [k for k in ("weight", "image_data", "dimensions") if k not in item]
    if missing:
        raise ValueError(f"{path}: missing field(s) {missing}")
    return {
        "object_id": path.stem,
        "mass_kg": _positive(item["weight"], f"{path}: weight (lb)") * KG_PER_LB,
        "dims_m": _dims_m(item["dimensions"], str(path)),
        "load_rgb": _Constant(item["image_data"]),
    }


def _i2m_test_record(path: Path, i: int, item) -> dict:
    where = f"{path} item {i}"
    if not isinstance(item, list | tuple) or len(item) != len(I2M_TEST_FIELDS):
        raise ValueError(f"{where}: expected a {I2M_TEST_FIELDS} tuple")
    fields = dict(zip(I2M_TEST_FIELDS, item, strict=True))
    mask = np.asarray(fields["mask"]).astype(bool)
    if mask.ndim == 3:
        mask = np.asarray(mask.any(axis=2))
    return {
        "object_id": f"{path.stem}_{i:04d}",
        "mass_kg": _positive(fields["weight"], f"{where}: weight (lb)") * KG_PER_LB,
        "dims_m": _dims_m(fields["dims"], where),
        "load_rgb": _Constant(fields["image"]),
        "load_mask": _Constant(mask),
    }
