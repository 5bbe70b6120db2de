"""Depth estimator pieces without training: metrics, targets, crops and K, flips, input errors."""

import math

import numpy as np
import pytest
import torch
from PIL import Image

from masslift.estimator.config import with_overrides
from masslift.estimator.depth.config import DepthConfig, preset
from masslift.estimator.depth.data import flip_batch, prepare_view, uncrop
from masslift.estimator.depth.metrics import mean_over_views, view_metrics
from masslift.estimator.depth.model import load_pretrained, silog_loss
from masslift.estimator.depth.predict import (
    check_K,
    default_K,
    read_K,
    read_rgb,
    white_background_mask,
)
from masslift.estimator.depth.targets import depth_target, target_to_metres
from masslift.sensor.geometry import backproject


def test_metrics_match_hand_computed_values_on_valid_pixels():
    pred = np.array([[1.0, 2.0], [4.0, 3.0]])
    true = np.array([[1.0, 1.0], [2.0, 2.0]])
    valid = np.array([[True, True], [True, False]])  # the 3 / 2 pixel is left out
    m = view_metrics(pred, true, valid)
    ln2 = math.log(2)
    assert m["n_px"] == 3
    assert m["mape"] == pytest.approx(2 / 3)  # |rel| = 0, 1, 1
    assert m["mspe"] == pytest.approx(2 / 3)
    assert m["rmse_m"] == pytest.approx(math.sqrt(5 / 3))  # errors 0, 1, 2
    assert m["log10"] == pytest.approx(2 / 3 * math.log10(2))
    assert m["rmse_ln"] == pytest.approx(math.sqrt(2 / 3) * ln2)
    logs = np.log1p([1.0, 1.0, 2.0]) - np.log1p([1.0, 2.0, 4.0])
    assert m["rmse_log"] == pytest.approx(math.sqrt(np.mean(logs**2)))
    # d = 0, -ln2, -ln2: mean d^2 = 2/3 ln2^2, (mean d)^2 = 4/9 ln2^2
    assert m["silog"] == pytest.approx(2 / 9 * ln2**2)
    assert m["silog_loss"] == pytest.approx(math.sqrt(2 / 3 - 0.5 * 4 / 9) * ln2)
    assert (m["delta1"], m["delta2"], m["delta3"]) == pytest.approx((1 / 3, 1 / 3, 1 / 3))

    other = view_metrics(np.full((2, 2), 2.0), np.full((2, 2), 2.0))
    mean = mean_over_views([m, other])  # views count once each, whatever their pixel count
    assert mean["mape"] == pytest.approx(1 / 3) and mean["n_views"] == 2 and mean["n_px"] == 7


def test_silog_is_scale_invariant_and_the_torch_loss_matches_numpy():
    rng = np.random.default_rng(0)
    true = rng.uniform(0.5, 2.0, (2, 8, 8))
    pred = true * rng.uniform(0.8, 1.2, true.shape)
    valid = rng.random(true.shape) > 0.3
    per_view = [view_metrics(pred[i], true[i], valid[i]) for i in range(2)]
    scaled = view_metrics(3.0 * pred[0], true[0], valid[0])
    assert scaled["silog"] == pytest.approx(per_view[0]["silog"])
    loss = silog_loss(torch.tensor(pred), torch.tensor(true), torch.tensor(valid))
    assert float(loss) == pytest.approx(np.mean([r["silog_loss"] for r in per_view]))


def test_empty_masks_are_refused_by_name():
    with pytest.raises(ValueError, match=r"view\(s\) \[1\]"):
        silog_loss(
            torch.ones(2, 4, 4),
            torch.ones(2, 4, 4),
            torch.tensor([True, False])[:, None, None].expand(2, 4, 4),
        )
    with pytest.raises(ValueError, match="no valid pixels"):
        view_metrics(np.ones((4, 4)), np.zeros((4, 4)), name="obj/top")


def test_normalized_and_raw_targets_round_trip_to_metres():
    depth_m = np.array([[0.0, 0.5], [0.75, 1.2]], dtype=np.float32)
    diag = 0.4
    norm = depth_target(depth_m, "normalized", diag)
    assert norm[1, 1] == pytest.approx(3.0) and norm[0, 0] == 0
    back = target_to_metres(torch.tensor(norm)[None], "normalized", torch.tensor([diag]))
    np.testing.assert_allclose(back[0].numpy(), depth_m, rtol=1e-6)
    raw = depth_target(depth_m, "metric", None)
    np.testing.assert_array_equal(target_to_metres(torch.tensor(raw), "metric").numpy(), depth_m)
    with pytest.raises(ValueError, match="bbox_diag_m"):  # no silent scale for a robot
        target_to_metres(torch.tensor(norm), "normalized")
    with pytest.raises(ValueError, match="bbox_diag_m"):
        depth_target(depth_m, "normalized", None)


@pytest.mark.parametrize("crop", ["mask", "full"])
def test_the_crop_K_back_projects_crop_depth_onto_the_frame_points(synthetic, crop):
    item = synthetic(n_objects=2, views=("turntable_000",))[0]
    config = DepthConfig(crop=crop, image_size_px=64, target="metric")
    view = prepare_view(item, config)
    assert view["rgb"].shape[:2] == view["target"].shape == view["valid"].shape
    crop_points = backproject(view["target"], view["K_crop"], view["valid"])
    # Each crop pixel took its depth from the frame pixel containing its centre, so its ray is
    # within half a frame pixel of that pixel's own ray.
    frame_points = backproject(item["depth_m"], item["K"], item["mask"])
    d = np.linalg.norm(crop_points[:, None, :] - frame_points[None, :, :], axis=2).min(axis=1)
    half_px_m = 0.5 * crop_points[:, 2] / item["K"][0, 0] * np.sqrt(2)
    assert np.all(d <= half_px_m + 1e-9)
    # And the crop put back on the frame lands on the object again.
    frame = uncrop(torch.from_numpy(view["target"]), view["window"], item["depth_m"].shape)
    inner = item["mask"] & (frame.numpy() > 0)
    err = np.abs(frame.numpy()[inner] - item["depth_m"][inner]) / item["depth_m"][inner]
    assert inner.sum() > 0.5 * item["mask"].sum() and np.median(err) < 0.02


def test_flips_are_joint_and_a_function_of_the_generator():
    rgb = torch.arange(2 * 4 * 8 * 3, dtype=torch.int64).reshape(2, 4, 8, 3).to(torch.uint8)
    target = torch.rand(2, 4, 8)
    batch = {"rgb": rgb, "target": target, "valid": target > 0.5}
    a = flip_batch(batch, 1.0, torch.Generator().manual_seed(3))
    assert torch.equal(a["rgb"], rgb.flip(2)) and torch.equal(a["valid"], (target > 0.5).flip(2))
    b = flip_batch(batch, 0.5, torch.Generator().manual_seed(3))
    c = flip_batch(batch, 0.5, torch.Generator().manual_seed(3))
    assert all(torch.equal(b[k], c[k]) for k in b)
    assert torch.equal(batch["rgb"], rgb)  # the input batch is not modified


def test_white_background_removal_drops_specks_and_keeps_the_object():
    rgb = np.full((40, 40, 3), 255, dtype=np.uint8)
    rgb[10:30, 12:28] = (120, 80, 40)
    rgb[2, 2] = (200, 200, 200)  # a speck of JPEG noise on the background
    mask = white_background_mask(rgb)
    assert not mask[2, 2] and mask[15:25, 15:25].all() and mask.sum() == 20 * 16


def test_bad_inputs_get_clear_errors(tmp_path):
    gray = tmp_path / "gray.png"
    Image.fromarray(np.zeros((40, 40), dtype=np.uint8)).save(gray)
    with pytest.raises(ValueError, match="not an RGB image"):
        read_rgb(gray)
    small = tmp_path / "small.png"
    Image.fromarray(np.zeros((10, 12, 3), dtype=np.uint8)).save(small)
    with pytest.raises(ValueError, match="12 x 10 px"):
        read_rgb(small)
    bad_k = tmp_path / "K.npy"
    np.save(bad_k, np.eye(4))
    with pytest.raises(ValueError, match="3 x 3"):
        read_K(bad_k)
    with pytest.raises(ValueError, match="3 x 3"):
        check_K([[588.0, 0, 320], [0, 588, 240]], "K.json")
    K = default_K(480, 640)
    assert K[0, 0] == 588.0 and (K[0, 2], K[1, 2]) == (320.0, 240.0)
    with pytest.raises(FileNotFoundError, match="folder not found"):
        load_pretrained(str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="image_size_px"):
        with_overrides(preset("cpu"), image_size_px=100)


def test_a_hub_id_without_network_fails_with_a_clear_message(monkeypatch):
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    with pytest.raises(RuntimeError, match="save_pretrained"):
        load_pretrained("masslift-tests/no-such-glpn")
