"""Fast, byte-deterministic encoders for the dataset files (PNG, depth in mm, float depth).

PIL's PNG writer costs ~8 ms for a 640 x 480 RGB image, more than MuJoCo takes to render it.
Here every row gets the fixed "Up" filter (rendered images are flat colours on white, so the
filtered rows are mostly zeros) and the stream is deflated with ISA-L (``isal``) level 0,
about 6x faster than zlib level 1 for ~15% more bytes. A rendered view is background except
for the object's bounding box, so only the rows through the box are filtered and deflated; the
rows above and below are cached deflate blocks. The output depends only on the pixels, the box
(and the isal version); any PNG reader (PIL, OpenCV, imageio) decodes these files.
"""

from __future__ import annotations

import functools
import io
import struct

import deflate
import numpy as np
from isal import isal_zlib
from numpy.lib import format as npy_format

from masslift.datagen import fixed_deflate, kernels

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DEPTH_PNG_SCALE = 1000.0  # uint16 millimetres, the Kinect convention
_DEPTH_SCALE_F32 = np.float32(DEPTH_PNG_SCALE)  # what the kernels multiply by
_COLOR_TYPE = {1: 0, 3: 2}  # channels -> PNG colour type (grey, RGB)
# ISA-L level 0, never 1-3: python-isal hands those levels an uninitialised hash buffer, and
# the output (valid deflate either way) then differs between processes for the same input:
# about one test-suite run in three wrote other PNG bytes than a serial run. Level 0 keeps its
# hash table in the stream, which ISA-L initialises (0 of 7 runs); it is also the fastest.
_ISAL_LEVEL = 0


def _chunk(tag: bytes, payload: bytes) -> bytes:
    # ISA-L's CRC-32 (the same polynomial as zlib's) runs at ~11 GB/s here, zlib's at ~3.5.
    crc = isal_zlib.crc32(payload, isal_zlib.crc32(tag))
    return b"".join((struct.pack(">I", len(payload)), tag, payload, struct.pack(">I", crc)))


_IEND = _chunk(b"IEND", b"")
_IDAT_CRC = isal_zlib.crc32(b"IDAT")
_BIT_DEPTH = {(np.dtype(bool), 1): 1, (np.dtype(np.uint8), 1): 8, (np.dtype(np.uint8), 3): 8,
              (np.dtype(np.uint16), 1): 16}  # (dtype, channels) -> PNG bit depth  # fmt: skip


def _png_rows(image: np.ndarray) -> np.ndarray:
    """(H, row bytes) uint8 scanlines of ``image`` as PNG stores them."""
    h = image.shape[0]
    if image.dtype == np.bool_:
        return np.packbits(image, axis=1)  # most significant bit first
    if image.dtype == np.uint16:
        return image.astype(">u2").reshape(h, -1).view(np.uint8)  # big-endian samples
    return np.ascontiguousarray(image).reshape(h, -1)


def adler32_combine(adler1: int, adler2: int, len2: int) -> int:
    """Adler-32 of ``a + b`` from those of ``a`` and ``b`` (zlib's adler32_combine)."""
    base = 65521
    rem = len2 % base
    sum1 = adler1 & 0xFFFF
    sum2 = (rem * sum1) % base
    sum1 = (sum1 + (adler2 & 0xFFFF) + base - 1) % base
    sum2 = (sum2 + (adler1 >> 16) + (adler2 >> 16) + base - rem) % base
    return sum1 | (sum2 << 16)


def _deflate(data, final: bool) -> bytes:
    """Raw deflate blocks of ``data`` that need nothing before them: a fresh compressor, ended
    by a full flush (byte-aligned, so more blocks may follow) or by the final block."""
    c = isal_zlib.compressobj(_ISAL_LEVEL, isal_zlib.DEFLATED, -15)
    return c.compress(data) + c.flush(isal_zlib.Z_FINISH if final else isal_zlib.Z_FULL_FLUSH)


@functools.lru_cache(maxsize=4096)
def _constant_rows(row: bytes, n_rows: int, first_row_raw: bool, final: bool):
    """Deflated "Up"-filtered scanlines of ``n_rows`` identical rows, and their Adler-32.

    Every such row filters to zeros, except the image's first row (``first_row_raw``), whose
    row above counts as zeros. Rows of background above and below an object repeat between
    views, but a run of 24 objects meets ~450 heights, and deflating each new one took
    ~0.05 ms a view. So the zero rows are joined from cached blocks of 1, 2, 4, ... rows (the
    binary digits of their count), each a byte-aligned fixed-Huffman block of ~6 bytes of
    framing (:mod:`fixed_deflate`); their Adler-32 is composed from one row's.
    """
    n_zero = n_rows - first_row_raw
    pieces = [_first_row_block(row)] if first_row_raw else []
    blocks = _zero_rows_blocks(len(row), n_zero.bit_length())
    pieces += [blocks[k] for k in range(len(blocks)) if n_zero >> k & 1]
    if final:
        pieces.append(_EMPTY_FINAL_BLOCK)
    raw_adler, zero_adler = _row_adlers(row)
    adler = _repeat_adler(zero_adler, 1 + len(row), n_zero)
    if first_row_raw:
        adler = adler32_combine(raw_adler, adler, n_zero * (1 + len(row)))
    return b"".join(pieces), adler, n_rows * (1 + len(row))


# A final deflate block holding nothing (fixed Huffman, end-of-block only): closes a stream
# whose blocks all ended byte-aligned.
_EMPTY_FINAL_BLOCK = b"\x03\x00"
_UP = 2  # the PNG filter type of every row


def prepare_constant_rows(height_px: int, width_px: int) -> None:
    """Fill the caches of a view's PNGs of this size: the zero-row blocks and every run of
    background above and below a view's box (~30 ms, in Python: a worker does it before its
    first object). A long run meets every height anyway; filled as they came, each new one
    cost ~9 us, ~0.03 ms a view over the first few dozen objects."""
    for fill_row in _view_fill_rows(width_px):  # the zero-row blocks come with the first runs
        for n_rows in range(1, height_px):
            _constant_rows(fill_row, n_rows, True, False)  # above a box (rows follow)
            _constant_rows(fill_row, n_rows, False, True)  # below one (the stream ends)


@functools.lru_cache(maxsize=64)
def _first_row_block(row: bytes) -> bytes:
    return fixed_deflate.rows_block(row, 0, len(row), _UP)


@functools.lru_cache(maxsize=256)
def _zero_rows_blocks(row_bytes: int, n_sizes: int) -> tuple[bytes, ...]:
    """The blocks of 1, 2, 4, ... (``n_sizes`` of them) rows that filter to zeros (one tuple
    lookup a miss of :func:`_constant_rows`, where a cached call per block cost ~2.5 us)."""
    if n_sizes > 1:
        return (*_zero_rows_blocks(row_bytes, n_sizes - 1),
                fixed_deflate.rows_block(None, 1 << (n_sizes - 1), row_bytes, _UP))  # fmt: skip
    return (fixed_deflate.rows_block(None, 1, row_bytes, _UP),) if n_sizes else ()


@functools.lru_cache(maxsize=64)
def _row_adlers(row: bytes) -> tuple[int, int]:
    """Adler-32 of the filtered first row (``row`` itself) and of a row that filters to 0."""
    up = bytes([_UP])
    return deflate.adler32(up + row), deflate.adler32(up + bytes(len(row)))


def _repeat_adler(adler: int, length: int, count: int) -> int:
    """Adler-32 of ``count`` copies of a ``length``-byte string whose Adler-32 is ``adler``.

    In closed form (a loop of ``adler32_combine`` took ~20 us, paid for every new height of
    background above or below an object): with ``A`` the string's byte sum and ``B`` its sum
    of bytes weighted by their distance from its end, the copies have byte sum ``n A`` and
    weighted sum ``n B + L A n (n - 1) / 2``; Adler-32 starts from ``(1, 0)``.
    """
    base = 65521
    byte_sum = ((adler & 0xFFFF) - 1) % base  # A: s1 = 1 + A
    weighted = ((adler >> 16) - length) % base  # B: s2 = L + B (the initial 1, L times)
    s1 = (1 + count * byte_sum) % base
    s2 = (count * length + count * weighted + length * byte_sum * (count * (count - 1) // 2)) % base
    return s1 | (s2 << 16)


@functools.lru_cache(maxsize=64)
def _fill_row(dtype: str, tail: tuple[int, ...], width: int, fill) -> bytes:
    """The PNG scanline bytes of one row of ``fill``."""
    return bytes(_png_rows(np.full((1, width, *tail), fill, dtype=dtype))[0])


def _filtered_band(
    image: np.ndarray, top: int, left: int, n_band: int, width: int, fill_row: bytes
) -> np.ndarray:
    """(n_band, 1 + row bytes) "Up"-filtered scanlines through the crop ``image`` at (top, left).

    Where a row and the row above are both fill the filtered bytes are zeros, so only the
    crop's columns are computed (for bit-packed images, the whole bytes around them).
    """
    fill = _fill_array(fill_row)
    if image.dtype == np.bool_:
        return kernels.bits_band(np.ascontiguousarray(image), left, fill, top, n_band)
    rows = _png_rows(image)  # (h, crop's row bytes)
    c0 = 1 + left * rows.shape[1] // image.shape[1]  # the crop's first byte (after the filter)
    return kernels.up_filtered_band(rows, c0, fill, top, n_band)


@functools.lru_cache(maxsize=64)
def _fill_array(fill_row: bytes) -> np.ndarray:
    # Writable: numba compiles read-only arrays (np.frombuffer of bytes) separately.
    return np.frombuffer(fill_row, dtype=np.uint8).copy()


def _placement(image: np.ndarray, at, size, what: str = "encode_png"):
    """(top, left, H, W, n_band) of a crop placed at ``at`` in a ``size`` image (see below)."""
    h, w = image.shape[:2]
    H, W = (h, w) if size is None else size  # noqa: N806 (the PNG's height and width)
    top, left = at
    if not (0 <= top and 0 <= left and top + h <= H and left + w <= W):
        raise ValueError(f"{what}: a {h} x {w} crop at {at} does not fit in {H} x {W}")
    if h == 0 or w == 0:
        top, h = H, 0  # nothing but fill
    # The crop's rows at full width, plus the first fill row below it (it filters to the fill
    # minus the crop's last row, not to zeros); everything else is constant rows.
    return top, left, H, W, h + (1 if top + h < H else 0)


def encode_png(
    image: np.ndarray,
    *,
    at: tuple[int, int] = (0, 0),
    size: tuple[int, int] | None = None,
    fill: int | bool = 0,
) -> bytes:
    """PNG bytes of a (H, W) bool, (H, W) or (H, W, 3) uint8, or (H, W) uint16 image.

    With ``size`` (H, W), ``image`` is a crop whose top-left pixel sits at ``at`` (row, col) of
    an H x W image that is ``fill`` everywhere else (255: white). Only the crop's rows are
    filtered and deflated; the rows above and below are constant and come from a cache, as
    separate deflate blocks. The bytes depend on the pixels and the crop box (the renderer's
    bounding box, itself a function of the pixels); any PNG reader decodes them.
    Booleans are written as 1-bit greyscale (8x less data to deflate than 8-bit).
    """
    image = np.asarray(image)
    channels = 1 if image.ndim == 2 else image.shape[2]
    if image.ndim not in (2, 3) or channels not in _COLOR_TYPE:
        raise ValueError(f"encode_png: unsupported image shape {image.shape}")
    bit_depth = _BIT_DEPTH.get((image.dtype, channels))
    if bit_depth is None:
        raise ValueError(f"encode_png: unsupported dtype {image.dtype} for shape {image.shape}")
    top, left, H, W, n_band = _placement(image, at, size)  # noqa: N806
    fill_row = _fill_row(image.dtype.str, image.shape[2:], W, fill)
    band = _filtered_band(image, top, left, n_band, W, fill_row) if n_band else None
    return _png(band, fill_row, top, H, W, bit_depth, _COLOR_TYPE[channels])


def encode_depth_png(
    depth_m: np.ndarray,
    *,
    at: tuple[int, int] = (0, 0),
    size: tuple[int, int] | None = None,
    what: str = "depth",
) -> tuple[bytes, np.ndarray]:
    """The 16-bit PNG of ``depth_m`` (H, W) in millimetres (0 stays 0), placed as in
    :func:`encode_png` with fill 0, and its float32 values (N,) at the PNG's nonzero pixels in
    row-major order (what :func:`scatter_depth` puts back). The bytes equal
    ``encode_png(depth_to_mm(depth_m), ...)``; this is one pass over the pixels.

    Refuses depth that is NaN, negative, beyond the 16-bit range, or above 0 but below
    0.5 mm (the millimetre image could not index it); ``what`` names the image in the message.
    """
    depth = np.ascontiguousarray(depth_m, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"{what}: depth must be (H, W), got shape {depth.shape}")
    top, left, H, W, n_band = _placement(depth, at, size, what)  # noqa: N806
    fill_row = _fill_row("<u2", (), W, 0)
    band, values, bad, n_below_half = kernels.depth_mm_band(
        depth, _DEPTH_SCALE_F32, left, 2 * W, top, n_band
    )
    _check_depth(depth, bad, n_below_half, what)
    return _png(band if n_band else None, fill_row, top, H, W, 16, 0), values


def encode_view(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    mask: np.ndarray,
    *,
    at: tuple[int, int] = (0, 0),
    size: tuple[int, int] | None = None,
    what: str = "view",
) -> tuple[bytes, bytes, bytes, np.ndarray]:
    """A view's three PNGs and float depth values from its (h, w, 3) uint8 RGB, (h, w) depth
    and (h, w) bool mask, placed as in :func:`encode_png`: the RGB on white, the millimetre
    depth with its values (:func:`encode_depth_png`) and the 1-bit mask, the same bytes as
    those functions give, from one kernel call (datagen's per-view path)."""
    depth = np.ascontiguousarray(depth_m, dtype=np.float32)
    rgb, mask = np.ascontiguousarray(rgb), np.ascontiguousarray(mask)
    shape = depth.shape
    if depth.ndim != 2 or rgb.shape != (*shape, 3) or mask.shape != shape:
        raise ValueError(f"{what}: RGB {rgb.shape}, depth {shape} and mask {mask.shape} differ")
    if rgb.dtype != np.uint8 or mask.dtype != np.bool_:
        raise ValueError(
            f"{what}: RGB must be uint8 and the mask bool, got {rgb.dtype}, {mask.dtype}"
        )
    top, left, H, W, n_band = _placement(depth, at, size, what)  # noqa: N806
    rgb_fill, depth_fill, mask_fill = _view_fill_rows(W)
    rgb_fill_array, mask_fill_array = _view_fill_arrays(W)
    rgb_band, depth_band, mask_band, values, bad, n_below_half = kernels.view_bands(
        rgb.reshape(shape[0], 3 * shape[1]), depth, mask, _DEPTH_SCALE_F32, left, W, top, n_band,
        rgb_fill_array, mask_fill_array,
    )  # fmt: skip
    _check_depth(depth, bad, n_below_half, what)
    if not n_band:
        rgb_band = depth_band = mask_band = None
    return (
        _png(rgb_band, rgb_fill, top, H, W, 8, _COLOR_TYPE[3]),
        _png(depth_band, depth_fill, top, H, W, 16, _COLOR_TYPE[1]),
        _png(mask_band, mask_fill, top, H, W, 1, _COLOR_TYPE[1]),
        values,
    )


@functools.lru_cache(maxsize=8)
def _view_fill_rows(width: int) -> tuple[bytes, bytes, bytes]:
    """The scanlines of a view's background: white RGB, zero millimetres, a clear mask."""
    return (_fill_row("|u1", (3,), width, 255), _fill_row("<u2", (), width, 0),
            _fill_row("|b1", (), width, False))  # fmt: skip


@functools.lru_cache(maxsize=8)
def _view_fill_arrays(width: int) -> tuple[np.ndarray, np.ndarray]:
    """The RGB and mask background scanlines as the arrays the band kernel takes."""
    rgb_fill, _, mask_fill = _view_fill_rows(width)
    return _fill_array(rgb_fill), _fill_array(mask_fill)


def _check_depth(depth: np.ndarray, bad: bool, n_below_half: int, what: str) -> None:
    if bad:
        raise ValueError(f"{what}: depth {_worst(depth)} is outside the 16-bit millimetre range")
    if n_below_half:
        raise ValueError(f"{what}: depth between 0 and 0.5 mm has no PNG pixel to index it")


def _worst(depth: np.ndarray) -> str:
    if np.isnan(depth).any():
        return "NaN"
    worst = depth.min() if depth.min() < 0 else depth.max()
    return f"{worst:.3f} m"


def _png(
    band: np.ndarray | None, fill_row: bytes, top: int, height: int, width: int,
    bit_depth: int, color: int,
) -> bytes:  # fmt: skip
    """The PNG of a ``height`` x ``width`` image: constant ``fill_row`` rows, except the
    filtered ``band`` (rows from ``top``; None if none), each part its own deflate block."""
    n_band = 0 if band is None else len(band)
    n_below = height - top - n_band
    pieces, adler = [_ZLIB_HEADER], 1  # adler: of the rows so far
    if top:
        deflated, adler, _ = _constant_rows(fill_row, top, True, not n_band)
        pieces.append(deflated)
    if n_band:
        pieces.append(_deflate(band, final=not n_below))
        adler = deflate.adler32(band, adler)  # continues from the rows above (libdeflate)
    if n_below:
        deflated, below_adler, below_length = _constant_rows(fill_row, n_below, False, True)
        pieces.append(deflated)
        adler = adler32_combine(adler, below_adler, below_length)
    pieces.append(adler.to_bytes(4, "big"))
    idat = b"".join(pieces)
    return b"".join((_png_header(width, height, bit_depth, color), len(idat).to_bytes(4, "big"),
                     b"IDAT", idat, isal_zlib.crc32(idat, _IDAT_CRC).to_bytes(4, "big"),
                     _IEND))  # fmt: skip


_ZLIB_HEADER = b"\x78\x01"  # deflate, 32 KiB window, "fastest" level


@functools.lru_cache(maxsize=64)
def _png_header(width: int, height: int, bit_depth: int, color: int) -> bytes:
    """The signature and IHDR chunk (the same for every view of a kind)."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, color, 0, 0, 0)
    return PNG_SIGNATURE + _chunk(b"IHDR", ihdr)


def depth_to_mm(depth_m: np.ndarray, what: str = "depth") -> np.ndarray:
    """(H, W) uint16 millimetres, rounded; 0 stays 0 (no measurement)."""
    # float32 is exact enough: its spacing at 65535 mm is 0.004 mm.
    depth = np.ascontiguousarray(depth_m, dtype=np.float32)
    scale = _DEPTH_SCALE_F32
    largest = depth.max(initial=0.0) * scale  # NaN if any is NaN
    # 65535.5 would round to 65536 mm; a negative depth would wrap around.
    if not (largest < 65535.5 and depth.min(initial=0.0) >= 0):
        raise ValueError(f"{what}: depth {_worst(depth)} is outside the 16-bit millimetre range")
    return kernels.depth_mm(depth, scale)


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
    """The bytes ``np.save`` writes for ``array`` (format 1.0, C order), without its ~0.2 ms of
    argument handling and file-object writes per call: numpy's header, then the raw data."""
    array = np.ascontiguousarray(array)
    return _npy_header(array.dtype, array.shape) + array.tobytes()


def npy_pieces(parts: list[np.ndarray]) -> tuple:
    """The bytes of ``encode_npy(np.concatenate(parts))`` of 1-D arrays of one dtype, as pieces
    (the header, then each part's buffer) to be written one after the other: an object's
    float depth is ~1.1 MB, and joining it cost ~0.2 ms (a copy into fresh pages)."""
    dtypes = {p.dtype for p in parts}
    if len(dtypes) != 1 or any(p.ndim != 1 for p in parts):
        raise ValueError(f"npy_pieces: needs 1-D arrays of one dtype, got {dtypes}")
    n = sum(len(p) for p in parts)
    return (_npy_header(dtypes.pop(), (n,)), *(np.ascontiguousarray(p) for p in parts))


@functools.lru_cache(maxsize=256)  # ~30 us a header; an object's surface points have one shape
def _npy_header(dtype: np.dtype, shape: tuple[int, ...]) -> bytes:
    """numpy's own format-1.0 header for a C-ordered array of ``dtype`` and ``shape``."""
    if dtype.hasobject:
        raise ValueError(f"encode_npy: {dtype} arrays need pickling")
    buf = io.BytesIO()
    header = {"descr": npy_format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}
    npy_format.write_array_header_1_0(buf, header)
    return buf.getvalue()
