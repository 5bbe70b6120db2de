import io

import numpy as np
import pytest
from PIL import Image

from masslift.datagen.encode import (
    depth_to_mm,
    encode_depth_png,
    encode_npy,
    encode_png,
    encode_view,
    scatter_depth,
)
from masslift.datagen.reader import read_png


def _decode(data: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(data)) as img:
        return np.array(img)


@pytest.mark.parametrize(
    ("image", "mode"),
    [
        (np.random.default_rng(0).integers(0, 256, (37, 53, 3), dtype=np.uint8), "RGB"),
        (np.random.default_rng(1).integers(0, 256, (20, 9), dtype=np.uint8), "L"),
        (np.random.default_rng(2).integers(0, 65536, (31, 17), dtype=np.uint16), "I;16"),
        (np.random.default_rng(3).random((29, 13)) > 0.5, "1"),  # width not a multiple of 8
    ],
    ids=["rgb", "grey", "uint16", "bool"],
)
def test_png_roundtrips_with_its_dtype(image, mode, tmp_path):
    data = encode_png(image)
    with Image.open(io.BytesIO(data)) as img:
        assert img.mode == mode  # 16-bit grey and 1-bit PNGs, not widened ones
    path = tmp_path / "x.png"
    path.write_bytes(data)
    decoded = read_png(path)
    assert decoded.dtype == image.dtype  # the reader gets uint16 and bool back as they were
    np.testing.assert_array_equal(decoded, image)
    assert encode_png(image.copy()) == data  # bytes depend only on the pixels


def test_png_rejects_unsupported_input():
    with pytest.raises(ValueError, match="unsupported uint8 image of shape"):
        encode_png(np.zeros((4, 4, 4), dtype=np.uint8))
    with pytest.raises(ValueError, match="unsupported float32"):
        encode_png(np.zeros((4, 4), dtype=np.float32))


def test_millimetres_round_half_to_even_like_numpy():
    depth = np.array([[0.0, 0.1234, 1.0005, 9.9996]], dtype=np.float32)
    np.testing.assert_array_equal(depth_to_mm(depth), [[0, 123, 1000, 10000]])
    rng = np.random.default_rng(2)
    depth = rng.uniform(0.0, 9.0, (17, 29)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0.0
    depth[0, :5] = [0.0035, 0.0015, 0.0025, 1.0005, 65.5349]  # ties and the largest
    want = np.rint(depth * np.float32(1000)).astype(np.uint16)
    np.testing.assert_array_equal(depth_to_mm(depth), want)
    png, values = encode_depth_png(depth)
    assert png == encode_png(want)
    np.testing.assert_array_equal(_decode(png), want)
    np.testing.assert_array_equal(values, depth[want > 0])
    assert depth_to_mm(np.array([[0.0004]], np.float32)).tolist() == [[0]]
    assert depth_to_mm(np.array([[65.5349]], np.float32)).tolist() == [[65535]]


@pytest.mark.parametrize(
    ("bad", "message"),
    [(0.0004, "0.5 mm"), (65.5355, "16-bit"), (np.inf, "16-bit"), (np.nan, "NaN"),
     (-0.002, "-0.002 m")],
)  # fmt: skip
def test_depth_that_millimetres_cannot_hold_is_refused(bad, message):
    depth = np.array([[1.0, bad], [0.0, 2.0]], np.float32)
    with pytest.raises(ValueError, match=f"view 'top'.*{message}"):
        encode_depth_png(depth, what="view 'top'")
    if message != "0.5 mm":  # depth_to_mm gives 0 there: it does not index float values
        with pytest.raises(ValueError, match=message):
            depth_to_mm(depth)


def test_depth_values_are_those_of_every_pixel_above_0_mm_in_row_major_order():
    rng = np.random.default_rng(11)
    depth = rng.uniform(0.3, 9.0, (8, 23)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = 0.0
    depth[2] = 0.0  # a row without object
    png, values = encode_depth_png(depth)
    mm = _decode(png)
    np.testing.assert_array_equal(values, depth[depth > 0])
    np.testing.assert_array_equal(scatter_depth(mm, values), depth)


def test_encode_view_gives_the_bytes_of_the_separate_encoders():
    rng = np.random.default_rng(10)
    rgb = rng.integers(0, 256, (14, 21, 3), dtype=np.uint8)
    mask = rng.random((14, 21)) > 0.4
    depth = np.where(mask, rng.uniform(0.2, 5.0, mask.shape), 0).astype(np.float32)
    got = encode_view(rgb, depth, mask)
    depth_png, values = encode_depth_png(depth)
    assert got[:3] == (encode_png(rgb), depth_png, encode_png(mask))
    np.testing.assert_array_equal(got[3], values)
    rgb, mask = np.zeros((3, 4, 3), np.uint8), np.ones((3, 4), bool)
    with pytest.raises(ValueError, match="view 'top'.*differ"):
        encode_view(rgb, np.ones((2, 4), np.float32), mask, what="view 'top'")
    with pytest.raises(ValueError, match="view 'top'.*mask bool"):
        encode_view(rgb, np.ones((3, 4), np.float32), mask.astype(np.uint8), what="view 'top'")
    with pytest.raises(ValueError, match="view 'top'.*16-bit"):
        encode_view(rgb, np.full((3, 4), np.nan, np.float32), mask, what="view 'top'")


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
     np.array([1.5], ">f8"), np.arange(12, dtype=np.uint16).reshape(3, 4)[:, ::2]],
)  # fmt: skip
def test_npy_bytes_load_back(array):
    np.testing.assert_array_equal(np.load(io.BytesIO(encode_npy(array))), array)
