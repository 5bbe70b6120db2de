"""Encoders for the dataset files (layout: generate.py): PNG by Pillow, arrays by ``np.save``.

The bytes depend only on the pixels (and the Pillow and zlib versions), so any worker writes
the same files for the same view.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

DEPTH_PNG_SCALE = 1000.0  # uint16 millimetres, the Kinect convention
# zlib level 1: the fastest that still compresses (level 0 stores the rows uncompressed).
PNG_COMPRESS_LEVEL = 1
# (dtype, channels) of the images a PNG can hold: 1-bit, 8-bit grey, 8-bit RGB, 16-bit grey.
_PNG_KINDS = {("bool", 1), ("uint8", 1), ("uint8", 3), ("uint16", 1)}


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a (H, W) bool (1-bit), (H, W) or (H, W, 3) uint8, or (H, W) uint16 image."""
    image = np.ascontiguousarray(image)
    channels = 1 if image.ndim == 2 else image.shape[-1]
    if image.ndim not in (2, 3) or (image.dtype.name, channels) not in _PNG_KINDS:
        raise ValueError(f"encode_png: unsupported {image.dtype} image of shape {image.shape}")
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
    return buf.getvalue()


def depth_to_mm(depth_m: np.ndarray, what: str = "depth") -> np.ndarray:
    """(H, W) uint16 millimetres of (H, W) metres, rounded half to even; 0 stays 0.

    Refuses depth that is NaN, negative or beyond the 16-bit range; ``what`` names the image.
    """
    # float32 is exact enough: its spacing at 65535 mm is 0.004 mm.
    mm = np.asarray(depth_m, dtype=np.float32) * np.float32(DEPTH_PNG_SCALE)
    # 65535.5 would round to 65536 mm; a negative depth would wrap around. A NaN makes both
    # the minimum and the maximum NaN, which fails the test.
    if not (mm.min(initial=0.0) >= 0 and mm.max(initial=0.0) < 65535.5):
        raise ValueError(f"{what}: depth {_worst(depth_m)} is outside the 16-bit millimetre range")
    return np.rint(mm, out=mm).astype(np.uint16)


def encode_depth_png(depth_m: np.ndarray, what: str = "depth") -> tuple[bytes, np.ndarray]:
    """The 16-bit millimetre PNG of (H, W) ``depth_m`` and its float32 values (N,) at the PNG's
    nonzero pixels, row-major (what depth_m.npy stores). Besides :func:`depth_to_mm`'s checks,
    refuses depth above 0 but below 0.5 mm: its 0 mm pixel could not index the float value."""
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"{what}: depth must be (H, W), got shape {depth.shape}")
    mm = depth_to_mm(depth, what)
    values = depth[mm > 0]
    if np.count_nonzero(depth) != len(values):  # depth is >= 0 here: nonzero means above 0
        raise ValueError(f"{what}: depth between 0 and 0.5 mm has no PNG pixel to index it")
    return encode_png(mm), values


def encode_view(
    rgb: np.ndarray, depth_m: np.ndarray, mask: np.ndarray, what: str = "view"
) -> tuple[bytes, bytes, bytes, np.ndarray]:
    """A view's RGB, depth and mask PNGs and its float depth values (N,), from its (H, W, 3)
    uint8 RGB, (H, W) float depth in metres and (H, W) bool mask (see :func:`encode_depth_png`)."""
    shape = np.shape(depth_m)
    if len(shape) != 2 or np.shape(rgb) != (*shape, 3) or np.shape(mask) != shape:
        raise ValueError(
            f"{what}: RGB {np.shape(rgb)}, depth {shape} and mask {np.shape(mask)} differ"
        )
    if rgb.dtype != np.uint8 or mask.dtype != np.bool_:
        raise ValueError(
            f"{what}: RGB must be uint8 and the mask bool, got {rgb.dtype}, {mask.dtype}"
        )
    depth_png, values = encode_depth_png(depth_m, what)
    return encode_png(rgb), depth_png, encode_png(mask), values


def _worst(depth_m: np.ndarray) -> str:
    """The value that puts ``depth_m`` out of range, for error messages."""
    depth = np.asarray(depth_m, dtype=np.float32)
    if np.isnan(depth).any():
        return "NaN"
    worst = depth.min() if depth.min() < 0 else depth.max()
    return f"{worst:.3f} m"


def scatter_depth(depth_mm: np.ndarray, values: np.ndarray, what: str = "depth") -> np.ndarray:
    """(H, W) float32 metres: ``values`` (N,) put on the nonzero pixels of the (H, W) uint16
    millimetre image, in row-major order (how datagen stores full-precision depth)."""
    valid = np.asarray(depth_mm) > 0
    n = int(np.count_nonzero(valid))
    if n != len(values):
        raise ValueError(f"{what}: {n} pixels with depth but {len(values)} float values")
    depth = np.zeros(valid.shape, dtype=np.float32)
    depth[valid] = values
    return depth


def encode_npy(array: np.ndarray) -> bytes:
    """The bytes of ``np.save(array)`` (no pickled objects)."""
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()
