"""Fast, byte-deterministic encoders for the dataset files (PNG, depth in mm, NPZ).

PIL's PNG writer costs ~8 ms for a 640 x 480 RGB image, more than MuJoCo takes to render it.
Here every row gets the fixed "Up" filter (rendered images are flat colours on white, so the
filtered rows are mostly zeros) and the stream is deflated with ISA-L (``isal``), which is
about 5x faster than zlib at level 1 for a similar size. The output depends only on the pixels
(and the isal version); any PNG reader (PIL, OpenCV, imageio) decodes these files.
"""

from __future__ import annotations

import io
import struct
import zipfile
import zlib

import numpy as np
from isal import isal_zlib

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DEPTH_PNG_SCALE = 1000.0  # uint16 millimetres, the Kinect convention
_COLOR_TYPE = {1: 0, 3: 2}  # channels -> PNG colour type (grey, RGB)
PNG_LEVELS = (0, 1, 2, 3)  # ISA-L's compression levels
# NPZ members get a fixed timestamp so that the same arrays always give the same bytes.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def _chunk(tag: bytes, payload: bytes) -> bytes:
    return (
        struct.pack(">I", len(payload))
        + tag
        + payload
        + struct.pack(">I", zlib.crc32(tag + payload))
    )


def encode_png(image: np.ndarray, level: int = 1) -> bytes:
    """PNG bytes of a (H, W) bool, (H, W) or (H, W, 3) uint8, or (H, W) uint16 image.

    Booleans are written as 1-bit greyscale (8x less data to deflate than 8-bit).
    """
    image = np.asarray(image)
    channels = 1 if image.ndim == 2 else image.shape[2]
    if image.ndim not in (2, 3) or channels not in _COLOR_TYPE:
        raise ValueError(f"encode_png: unsupported image shape {image.shape}")
    if level not in PNG_LEVELS:
        raise ValueError(f"encode_png: level {level} not in {PNG_LEVELS}")
    h, w = image.shape[:2]
    if image.dtype == np.bool_ and channels == 1:
        bit_depth = 1
        rows = np.packbits(image, axis=1)  # (H, ceil(W / 8)), most significant bit first
    elif image.dtype == np.uint8:
        bit_depth = 8
        rows = np.ascontiguousarray(image).reshape(h, -1)
    elif image.dtype == np.uint16 and channels == 1:
        bit_depth = 16
        rows = image.astype(">u2").reshape(h, -1).view(np.uint8)  # big-endian samples
    else:
        raise ValueError(f"encode_png: unsupported dtype {image.dtype} for shape {image.shape}")
    filtered = np.empty((h, rows.shape[1] + 1), dtype=np.uint8)  # (H, 1 + row bytes)
    filtered[:, 0] = 2  # filter type "Up": each byte minus the byte above it (mod 256)
    filtered[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])
    header = struct.pack(">IIBBBBB", w, h, bit_depth, _COLOR_TYPE[channels], 0, 0, 0)
    return b"".join(
        (
            PNG_SIGNATURE,
            _chunk(b"IHDR", header),
            _chunk(b"IDAT", isal_zlib.compress(filtered, level)),  # no copy: buffer protocol
            _chunk(b"IEND", b""),
        )
    )


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) uint16 millimetres, rounded; 0 stays 0 (no measurement)."""
    # float32 is exact enough: its spacing at 65535 mm is 0.004 mm.
    mm = np.rint(np.asarray(depth_m, dtype=np.float32) * np.float32(DEPTH_PNG_SCALE))
    if mm.max(initial=0.0) > np.iinfo(np.uint16).max:
        raise ValueError(f"depth {mm.max() / 1000:.3f} m exceeds the 16-bit millimetre range")
    return mm.astype(np.uint16)


def pack_depth(depth_m: np.ndarray) -> dict[str, np.ndarray]:
    """Full-precision depth as its valid pixels: ``valid`` bits (H*W/8,) and ``values`` (N,).

    Storing only pixels with depth (usually a fifth of the image) keeps float32 precision at a
    fraction of the size without paying for zlib on incompressible mantissa bits.
    """
    depth_m = np.asarray(depth_m, dtype=np.float32)
    valid = depth_m > 0
    return {
        "shape": np.asarray(depth_m.shape, dtype=np.int64),
        "valid": np.packbits(valid, axis=None),
        "values": depth_m[valid],
    }


def unpack_depth(shape: np.ndarray, valid: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pack_depth`: (H, W) float32 depth, 0 where nothing was measured."""
    h, w = (int(x) for x in shape)
    mask = np.unpackbits(valid, count=h * w).astype(bool).reshape(h, w)
    if int(mask.sum()) != len(values):
        raise ValueError(f"packed depth: {mask.sum()} valid pixels but {len(values)} values")
    depth = np.zeros((h, w), dtype=np.float32)
    depth[mask] = values
    return depth


def encode_npz(arrays: dict[str, np.ndarray], level: int = 0) -> bytes:
    """An ``np.load``-compatible .npz whose bytes depend only on the arrays.

    ``level`` 0 stores the members uncompressed; 1..9 deflates them.
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name in sorted(arrays):
            member = io.BytesIO()
            np.save(member, np.asarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED if level > 0 else zipfile.ZIP_STORED
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue(), compresslevel=level if level > 0 else None)
    return buf.getvalue()
