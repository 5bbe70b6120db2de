"""Predicted uncertainty: metrics against hand-computed values, the heads, fusion, training."""

import math

import numpy as np
import pytest
import torch

from masslift.core.fusion import MassEstimate, fuse_views
from masslift.estimator.checkpoint import load_checkpoint
from masslift.estimator.inference import MassEstimator
from masslift.estimator.metrics import (
    calibration_scale,
    coverage,
    interval_halfwidth,
    nll,
)
from masslift.estimator.model import ModelConfig, build_model, log_mass_nll
from masslift.estimator.pointcloud import principal_log_std
from masslift.estimator.train import TrainSource, split_training_caches, train
from tests.estimator.test_train import VIEWS2, tiny_config

FEATURES = {
    "model.geometry": True,
    "model.label_weight": 0.5,
    "model.heads.uncertainty": "laplace",
    "calibration_fraction": 0.3,
}


def test_interval_halfwidths():
    # Laplace, scale b = sigma / sqrt 2: P(|e| <= t b) = 1 - exp(-t), so the 90% interval is
    # +- ln(10) b; Gaussian: the 95th percentile of N(0, 1).
    assert interval_halfwidth(0.9, "laplace") == pytest.approx(math.log(10) / math.sqrt(2))
    assert interval_halfwidth(0.5, "laplace") == pytest.approx(math.log(2) / math.sqrt(2))
    assert interval_halfwidth(0.9, "gaussian") == pytest.approx(1.6448536, rel=1e-6)
    with pytest.raises(ValueError, match="family"):
        interval_halfwidth(0.9, "cauchy")
    with pytest.raises(ValueError, match="level"):
        interval_halfwidth(1.0, "laplace")


def test_coverage_and_nll_by_hand():
    true = np.ones(4)
    pred = np.exp([0.1, -0.3, 0.5, 1.0])  # |errors| 0.1, 0.3, 0.5, 1.0
    sigma = np.full(4, math.sqrt(2.0))  # Laplace b = 1
    # 50% Laplace interval: +- ln 2 = 0.693 -> covers 0.1, 0.3, 0.5.
    assert coverage(true, pred, sigma, 0.5, "laplace") == 0.75
    # Gaussian sigma 1.414, 50%: +- 0.954 -> the same three.
    assert coverage(true, pred, sigma, 0.5, "gaussian") == 0.75
    # Laplace NLL with b = 1: |e| + ln 2.
    assert nll(true, pred, sigma, "laplace") == pytest.approx(
        np.mean([0.1, 0.3, 0.5, 1.0]) + math.log(2)
    )
    # Gaussian NLL: e^2 / (2 s^2) + ln s + ln(2 pi) / 2.
    expected = np.mean(
        np.array([0.01, 0.09, 0.25, 1.0]) / 4 + math.log(math.sqrt(2)) + 0.5 * math.log(2 * math.pi)
    )
    assert nll(true, pred, sigma, "gaussian") == pytest.approx(expected)
    with pytest.raises(ValueError, match="sample 1"):
        coverage(true, pred, np.array([1.0, 0.0, 1.0, 1.0]), 0.5, "laplace")


def test_torch_nll_matches_numpy():
    errors = torch.tensor([0.2, -0.7, 1.3], dtype=torch.float64)
    sigma = torch.tensor([0.5, 1.0, 0.8], dtype=torch.float64)
    for family in ("laplace", "gaussian"):
        got = log_mass_nll(errors, sigma, family).mean().item()
        want = nll(np.ones(3), np.exp(errors.numpy()), sigma.numpy(), family)
        assert got == pytest.approx(want)


def test_calibration_scale_makes_90_percent_intervals_cover_90_percent():
    rng = np.random.default_rng(0)
    errors = rng.laplace(scale=0.6, size=2000)
    sigma = np.full(2000, 0.2)  # overconfident by ~4x
    true, pred = np.ones(2000), np.exp(errors)
    assert coverage(true, pred, sigma, 0.9, "laplace") < 0.5
    c = calibration_scale(true, pred, sigma, 0.9, "laplace")
    assert coverage(true, pred, c * sigma, 0.9, "laplace") == pytest.approx(0.9, abs=0.002)
    # The fitted Laplace scale is the true one: sigma * c / sqrt 2 ~ 0.6.
    assert 0.2 * c / math.sqrt(2) == pytest.approx(0.6, rel=0.08)


def test_fusing_identical_views_gives_the_single_view():
    fused = fuse_views(np.full(3, 0.4), np.full(3, 0.3))
    assert fused.mass_kg == pytest.approx(0.4) and fused.sigma_log == pytest.approx(0.3)
    # A confident view dominates; disagreement widens the result.
    fused = fuse_views(np.array([1.0, math.e**2]), np.array([0.1, 1.0]))
    assert math.log(fused.mass_kg) == pytest.approx(2 * 0.01 / 1.01, rel=1e-9)
    assert fused.sigma_log > 0.1
    # Without sigmas: the geometric mean, sigma unknown.
    fused = fuse_views(np.array([1.0, 4.0]), np.array([np.nan, np.nan]))
    assert fused.mass_kg == pytest.approx(2.0) and math.isnan(fused.sigma_log)
    with pytest.raises(ValueError, match="masses"):
        fuse_views(np.array([1.0, -1.0]), np.array([0.1, 0.1]))
    assert float(MassEstimate(0.5, 0.1)) == 0.5


def test_principal_extents_of_a_box_cloud():
    rng = np.random.default_rng(1)
    sides = np.array([0.3, 0.2, 0.1])
    pts = torch.from_numpy((rng.random((4000, 3)) - 0.5) * sides).unsqueeze(0)  # (1, N, 3)
    pts = pts - pts.mean(1, keepdim=True)
    std = principal_log_std(pts, torch.tensor([4000])).exp()[0].numpy()
    np.testing.assert_allclose(std, sides / math.sqrt(12), rtol=0.05)  # largest first


def test_nll_trains_only_the_scale_head():
    config = ModelConfig(
        geometry=True,
        label_weight=0.5,
        categories=("box", "cylinder"),
        materials=("foam", "steel"),
        heads=tiny_config("densenet+pointnet", **FEATURES).model.heads,
    )
    model = build_model(config, seed=0, load_weights=False)
    images, points = torch.randn(4, 3, 32, 32), torch.randn(4, 64, 3) * 0.1
    geometry = torch.log(torch.full((4, 3), 0.03))
    labels = torch.tensor([[0, 1], [1, 0], [-1, 1], [0, -1]])
    pred, loss = model(images, points, torch.ones(4), geometry=geometry, labels=labels)
    assert pred.sigma_log.shape == (4,) and bool((pred.sigma_log > 0).all())
    assert pred.category_logits.shape == (4, 2) and torch.isfinite(loss)
    model.zero_grad()
    pred.nll.mean().backward()
    for part in (model.heads.density, model.heads.volume, model.rgb, model.points):
        assert all(p.grad is None or not p.grad.any() for p in part.parameters())
    assert any(p.grad is not None and p.grad.any() for p in model.heads.scale.parameters())
    with pytest.raises(ValueError, match="geometry"):
        model(images, points)


def test_training_with_uncertainty_labels_and_excluded_category(synthetic, tmp_path):
    # 24 objects: with half left out and 30% held out for calibration, a smaller set leaves
    # BatchNorm too few views for a sane eval-mode model.
    data = synthetic(n_objects=24, views=VIEWS2, split="train")
    test = synthetic(n_objects=8, views=VIEWS2, split="test")
    config = tiny_config("densenet+pointnet", exclude_categories=("cylinder",), **FEATURES)
    result = train(config, [TrainSource(data)], test, tmp_path / "run", progress=False)
    metrics = result["metrics"]
    assert 0 <= metrics["coverage_90"] <= 1 and math.isfinite(metrics["nll"])
    assert metrics["sigma_scale"] > 0 and metrics["calibration_views"] > 0
    state = load_checkpoint(tmp_path / "run" / "final.pt")
    saved = state["config"]
    assert saved.model.categories == ("box",)  # the excluded category never reached training
    assert float(state["model"]["heads.sigma_scale"]) == pytest.approx(metrics["sigma_scale"])
    est = MassEstimator.from_checkpoint(tmp_path / "run" / "final.pt")
    item = test[0]
    view = (item["rgb"], item["depth_m"], item["K"], item["mask"])
    one = est.predict(*view)
    assert one.sigma_log > 0
    fused = est.predict_views(*(np.stack([a, a]) for a in view))
    assert fused.mass_kg == pytest.approx(one.mass_kg, rel=1e-5)
    assert fused.sigma_log == pytest.approx(one.sigma_log, rel=1e-5)
    details = est.predict_details(*view)
    assert details["category"] == ["box"] and details["material"][0] in saved.model.materials


def test_calibration_split_is_object_level_and_seeded(synthetic):
    from masslift.estimator.data import build_cache

    config = tiny_config("densenet+pointnet", **FEATURES)
    cache = build_cache(
        synthetic(n_objects=12, views=VIEWS2, split="train"), config.preprocess, 0, False
    )
    train_part, calib = split_training_caches(config, [cache])
    train_ids = set(train_part[0].labels["object_id"])
    calib_ids = set(calib[0].labels["object_id"])
    assert calib_ids and not train_ids & calib_ids
    assert len(train_part[0]) + len(calib[0]) == len(cache)
    again, _ = split_training_caches(config, [cache])
    assert again[0].labels["object_id"] == train_part[0].labels["object_id"]
    with pytest.raises(ValueError, match="no training views left"):
        split_training_caches(
            tiny_config("densenet+pointnet", exclude_categories=("box", "cylinder")), [cache]
        )
