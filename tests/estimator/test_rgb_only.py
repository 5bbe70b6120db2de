"""RGB-only readers: a folder with labels.csv and image2mass's two file layouts, on files
written here (the real image2mass data is not shipped)."""

from __future__ import annotations

import io
import pickle

import lz4.frame
import numpy as np
import pytest
from PIL import Image

from masslift.estimator.rgb_only import (
    KG_PER_LB,
    M_PER_IN,
    RGBOnlyDataset,
    check_K,
    default_K,
    white_background_mask,
)


def product_photo(h: int = 40, w: int = 60) -> np.ndarray:
    """White background, a red 20 x 30 block at rows 10-29, columns 15-44, one white speck
    inside it and one dark speck in the background."""
    rgb = np.full((h, w, 3), 255, np.uint8)
    rgb[10:30, 15:45] = (200, 30, 30)
    rgb[20, 30] = 255
    rgb[3, 3] = 0
    return rgb


def png_bytes(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    return buf.getvalue()


def test_white_background_mask_keeps_the_object_and_drops_specks():
    mask = white_background_mask(product_photo())
    expected = np.zeros((40, 60), bool)
    expected[10:30, 15:45] = True
    np.testing.assert_array_equal(mask, expected)


def test_default_K_scales_the_kinect_focal_length_to_the_width():
    np.testing.assert_allclose(default_K(480, 640), [[588, 0, 320], [0, 588, 240], [0, 0, 1]])
    np.testing.assert_allclose(default_K(100, 320)[[0, 1, 0, 1], [0, 1, 2, 2]], [294, 294, 160, 50])


@pytest.mark.parametrize("K", [np.eye(2), np.zeros((3, 3)), [[1, 0, 0], [0, 1, 0], [0, 1, 1]]])
def test_a_K_that_is_not_a_pinhole_3x3_is_refused(K):
    with pytest.raises(ValueError, match="K"):
        check_K(K, "K")


def write_folder(tmp_path, rows: str):
    Image.fromarray(product_photo()).save(tmp_path / "a.png")
    Image.fromarray(product_photo()).save(tmp_path / "b.jpg", quality=95)
    mask = np.zeros((40, 60), np.uint8)
    mask[10:30, 10:50] = 255
    Image.fromarray(mask).save(tmp_path / "b_mask.png")
    (tmp_path / "labels.csv").write_text(rows)
    return tmp_path


def test_csv_folder_reads_masses_dims_masks_and_labels(tmp_path):
    folder = write_folder(
        tmp_path,
        "image,mask,mass_kg,dim_x_m,dim_y_m,dim_z_m,category\n"
        "a.png,,0.25,0.1,0.2,0.3,mug\n"
        "b.jpg,b_mask.png,1.5,0.3,0.4,1.2,\n",
    )
    with pytest.warns(UserWarning, match="default_K"):
        data = RGBOnlyDataset.from_csv(folder)
        a = data[0]
    b = data[1]
    assert len(data) == 2 and a["object_id"] == "a" and a["view"] == "rgb"
    assert a["mass_kg"] == 0.25 and a["category"] == "mug" and b["category"] == "?"
    assert a["rgb"].shape == (40, 60, 3) and a["rgb"].dtype == np.uint8
    assert a["mask"].sum() == 20 * 30  # from the white background
    assert b["mask"].sum() == 20 * 40  # from its mask file
    np.testing.assert_allclose(b["dims_m"], [0.3, 0.4, 1.2])
    assert b["bbox_diag_m"] == pytest.approx(1.3)
    np.testing.assert_allclose(a["K"], default_K(40, 60))


def test_csv_with_known_K_does_not_warn(tmp_path, recwarn):
    folder = write_folder(tmp_path, "image,mass_kg\na.png,0.25\n")
    K = [[100.0, 0, 30], [0, 100.0, 20], [0, 0, 1]]
    item = RGBOnlyDataset.from_csv(folder, K=K)[0]
    np.testing.assert_allclose(item["K"], K)
    assert item["dims_m"] is None and item["bbox_diag_m"] is None
    assert not [w for w in recwarn if "default_K" in str(w.message)]


@pytest.mark.parametrize(
    ("rows", "match"),
    [
        ("image\na.png\n", r"missing column\(s\) \['mass_kg'\]"),
        ("image,mass_kg\na.png,-1\n", r"row 2: mass_kg=-1.0 must be finite and > 0"),
        ("image,mass_kg\na.png,heavy\n", r"row 2: mass_kg='heavy' is not a number"),
        ("image,mass_kg\nmissing.png,1\n", r"row 2: image .*missing.png not found"),
    ],
)
def test_csv_bad_rows_name_the_row_and_field(tmp_path, rows, match):
    folder = write_folder(tmp_path, rows)
    with pytest.raises((ValueError, FileNotFoundError), match=match):
        RGBOnlyDataset.from_csv(folder)


def test_an_empty_mask_is_refused(tmp_path):
    Image.fromarray(np.full((40, 60, 3), 255, np.uint8)).save(tmp_path / "white.png")
    (tmp_path / "labels.csv").write_text("image,mass_kg\nwhite.png,1\n")
    data = RGBOnlyDataset.from_csv(tmp_path, K=default_K(40, 60))
    with pytest.raises(ValueError, match="white: empty mask"):
        data[0]


def test_image2mass_training_folder_converts_pounds_and_inches(tmp_path):
    for i, (lb, dims) in enumerate([(2.0, [4, 5, 6]), (0.5, [1, 2, 3])]):
        item = {"weight": lb, "image_data": png_bytes(product_photo()), "dimensions": dims}
        (tmp_path / f"item{i}.lz4").write_bytes(lz4.frame.compress(pickle.dumps(item)))
    data = RGBOnlyDataset.from_image2mass(tmp_path)
    with pytest.warns(UserWarning, match="default_K"):
        first = data[0]
    assert first["mass_kg"] == pytest.approx(2.0 * KG_PER_LB)
    np.testing.assert_allclose(first["dims_m"], np.array([4, 5, 6]) * M_PER_IN)
    assert first["mask"].sum() == 600 and data[1]["object_id"] == "item1"


def test_image2mass_test_pickle_uses_its_masks(tmp_path):
    mask = np.zeros((40, 60), bool)
    mask[0:5, 0:5] = True
    items = [(product_photo(), mask, 500.0, [2, 2, 2], (0, 0, 5, 5), 1.0)]
    path = tmp_path / "test.pkl"
    path.write_bytes(pickle.dumps(items))
    item = RGBOnlyDataset.from_image2mass(path, K=default_K(40, 60))[0]
    assert item["mask"].sum() == 25 and item["mass_kg"] == pytest.approx(KG_PER_LB)


def test_image2mass_bad_files_are_named(tmp_path):
    (tmp_path / "junk.lz4").write_bytes(b"not lz4")
    with pytest.raises(ValueError, match="junk.lz4: not an lz4-compressed image2mass pickle"):
        RGBOnlyDataset.from_image2mass(tmp_path)
    bad = tmp_path / "t.pkl"
    bad.write_bytes(pickle.dumps([(1, 2, 3)]))
    with pytest.raises(ValueError, match="t.pkl item 0: expected a"):
        RGBOnlyDataset.from_image2mass(bad)
