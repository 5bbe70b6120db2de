import io
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from masslift.datagen.encode import (
    adler32_combine,
    depth_to_mm,
    encode_depth_png,
    encode_npy,
    encode_png,
    encode_view,
    npy_pieces,
    scatter_depth,
)


def _decode(data: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(data)) as img:
        return np.array(img)


@pytest.mark.parametrize(
    "image",
    [
        np.random.default_rng(0).integers(0, 256, (37, 53, 3), dtype=np.uint8),
        np.random.default_rng(1).integers(0, 256, (20, 9), dtype=np.uint8),
        np.random.default_rng(2).integers(0, 65536, (31, 17), dtype=np.uint16),
        np.random.default_rng(3).random((29, 13)) > 0.5,  # 1-bit, width not a multiple of 8
    ],
    ids=["rgb", "grey", "uint16", "bool"],
)
def test_png_roundtrips_through_pil(image):
    data = encode_png(image)
    decoded = _decode(data)
    if image.dtype == np.bool_:
        assert decoded.dtype == np.bool_  # PIL reads 1-bit PNGs as mode "1"
    np.testing.assert_array_equal(decoded.astype(image.dtype), image)
    assert encode_png(image.copy()) == data  # bytes depend only on the pixels


def test_png_rejects_unsupported_input():
    with pytest.raises(ValueError, match="unsupported"):
        encode_png(np.zeros((4, 4, 4), dtype=np.uint8))
    with pytest.raises(ValueError, match="unsupported dtype"):
        encode_png(np.zeros((4, 4), dtype=np.float32))


def test_depth_mm_rounding_and_range():
    depth = np.array([[0.0, 0.1234, 1.0005, 9.9996]], dtype=np.float32)
    np.testing.assert_array_equal(depth_to_mm(depth), [[0, 123, 1000, 10000]])
    with pytest.raises(ValueError, match="16-bit"):
        depth_to_mm(np.array([[70.0]]))


def test_adler32_combine_matches_zlib():
    rng = np.random.default_rng(5)
    for n1, n2 in [(0, 0), (0, 7), (5, 0), (1, 65521), (70000, 130000), (3, 1 << 20)]:
        a, b = rng.bytes(n1), rng.bytes(n2)
        assert adler32_combine(zlib.adler32(a), zlib.adler32(b), n2) == zlib.adler32(a + b)


@pytest.mark.parametrize(
    ("dtype", "channels", "fill"),
    [(np.uint8, 3, 255), (np.uint8, 1, 7), (np.uint16, 1, 0), (np.uint16, 1, 300),
     (np.bool_, 1, False), (np.bool_, 1, True)],
)  # fmt: skip
def test_png_of_a_crop_decodes_to_the_whole_image(dtype, channels, fill, boxes_of):
    """A crop at any place (edges, full frame, empty) decodes to the crop on a fill frame."""
    rng = np.random.default_rng(6)
    H, W = 12, 17  # noqa: N806
    for top, left, h, w in boxes_of(rng, H, W):
        shape = (h, w) if channels == 1 else (h, w, 3)
        if dtype == np.bool_:
            crop = rng.random(shape) > 0.5
        else:
            crop = rng.integers(0, np.iinfo(dtype).max + 1, shape, dtype=dtype)
        whole = np.full((H, W, *shape[2:]), fill, dtype=dtype)
        whole[top : top + h, left : left + w] = crop
        data = encode_png(crop, at=(top, left), size=(H, W), fill=fill)
        np.testing.assert_array_equal(
            _decode(data).astype(dtype), whole, err_msg=f"{top, left, h, w}"
        )
        assert encode_png(crop.copy(), at=(top, left), size=(H, W), fill=fill) == data
        zlib.decompress(_idat(data))  # checks the combined Adler-32, which PIL skips


def _idat(png: bytes) -> bytes:
    """The zlib stream of a PNG (all IDAT chunks, each chunk's CRC checked)."""
    pos, stream = 8, b""
    while pos < len(png):
        (length,) = struct.unpack(">I", png[pos : pos + 4])
        tag, payload = png[pos + 4 : pos + 8], png[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", png[pos + 8 + length : pos + 12 + length])
        assert zlib.crc32(payload, zlib.crc32(tag)) == crc, tag
        stream += payload if tag == b"IDAT" else b""
        pos += 12 + length
    return stream


def test_png_crop_outside_the_image_is_refused():
    with pytest.raises(ValueError, match="does not fit"):
        encode_png(np.zeros((4, 4), dtype=np.uint8), at=(2, 0), size=(5, 5))


def test_scatter_depth_puts_values_on_the_png_pixels():
    depth_mm = np.array([[0, 1200, 0], [950, 0, 1]], dtype=np.uint16)
    values = np.array([1.2003, 0.9497, 0.0006], dtype=np.float32)
    np.testing.assert_array_equal(
        scatter_depth(depth_mm, values),
        np.array([[0, 1.2003, 0], [0.9497, 0, 0.0006]], dtype=np.float32),
    )
    with pytest.raises(ValueError, match="3 pixels with depth but 2 float values"):
        scatter_depth(depth_mm, values[:2], "view x")


@pytest.mark.parametrize(
    "array",
    [np.arange(6144, dtype=np.float32).reshape(2048, 3), np.zeros(0, np.float32),
     np.array([1.5], ">f8"), np.arange(12, dtype=np.uint16).reshape(3, 4)[:, ::2],
     np.zeros((2, 3, 4), np.int64)],
)  # fmt: skip
def test_npy_bytes_are_what_numpy_saves(array):
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    assert encode_npy(array) == buf.getvalue()
    np.testing.assert_array_equal(np.load(io.BytesIO(encode_npy(array))), array)


def test_encode_view_gives_the_bytes_of_the_separate_encoders(boxes_of):
    rng = np.random.default_rng(10)
    H, W = 14, 21  # noqa: N806
    for top, left, h, w in boxes_of(rng, H, W, n_random=15):
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        mask = rng.random((h, w)) > 0.4
        depth = np.where(mask, rng.uniform(0.2, 5.0, (h, w)), 0).astype(np.float32)
        got = encode_view(rgb, depth, mask, at=(top, left), size=(H, W))
        depth_png, values = encode_depth_png(depth, at=(top, left), size=(H, W))
        assert got[0] == encode_png(rgb, at=(top, left), size=(H, W), fill=255)
        assert got[1] == depth_png
        assert got[2] == encode_png(mask, at=(top, left), size=(H, W))
        np.testing.assert_array_equal(got[3], values)
    rgb, mask = np.zeros((3, 4, 3), np.uint8), np.ones((3, 4), bool)
    with pytest.raises(ValueError, match="view 'top'.*differ"):
        encode_view(rgb, np.ones((2, 4), np.float32), mask, what="view 'top'")
    with pytest.raises(ValueError, match="view 'top'.*16-bit"):
        encode_view(rgb, np.full((3, 4), np.nan, np.float32), mask, what="view 'top'")


def test_npy_pieces_of_concatenated_parts_are_what_numpy_would_save():
    rng = np.random.default_rng(11)
    parts = [rng.random(n).astype(np.float32) for n in (5, 0, 17)] + [np.ones(40, np.float32)[::2]]
    buf = io.BytesIO()
    np.save(buf, np.concatenate(parts), allow_pickle=False)
    assert b"".join(bytes(p) for p in npy_pieces(parts)) == buf.getvalue()
    with pytest.raises(ValueError, match="one dtype"):
        npy_pieces([np.ones(2, np.float32), np.ones(2)])


def test_constant_rows_adler32_is_composed_exactly():
    from masslift.datagen.encode import _constant_rows, _repeat_adler

    # Short and long pieces, sums that wrap modulo 65521 many times over.
    for piece in (bytes(range(7)) * 3, b"\x02" + bytes(1920), bytes([255]) * 5000, b"\xfe"):
        for count in (0, 1, 2, 5, 64, 481, 1000, 20000):
            expected = zlib.adler32(piece * count)
            assert _repeat_adler(zlib.adler32(piece), len(piece), count) == expected
    row = bytes([255] * 30)
    for n_rows, first in [(1, True), (1, False), (7, True), (64, False), (65, True), (300, True)]:
        filtered = np.zeros((n_rows, 31), np.uint8)
        filtered[:, 0] = 2
        if first:
            filtered[0, 1:] = 255
        deflated, adler, size = _constant_rows(row, n_rows, first, True)
        assert adler == zlib.adler32(filtered.tobytes()) and size == filtered.size
        assert zlib.decompress(deflated, -15) == filtered.tobytes()
