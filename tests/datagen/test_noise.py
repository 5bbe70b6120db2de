import numpy as np
import pytest

from masslift.datagen.noise import KinectNoiseConfig, apply_kinect_v1_noise, incidence_angle_rad
from masslift.sensor.camera import KinectCamera

K = KinectCamera().K


def _plane(z_m: float, size=(200, 200)) -> np.ndarray:
    depth = np.zeros((480, 640), dtype=np.float32)
    h, w = size
    depth[240 - h // 2 : 240 + h // 2, 320 - w // 2 : 320 + w // 2] = z_m
    return depth


def test_axial_noise_and_quantization_match_the_model():
    cfg = KinectNoiseConfig(edge_dropout_prob=0.0)
    for z in (0.7, 1.5, 2.5):
        clean = _plane(z)
        noisy = apply_kinect_v1_noise(clean, K, np.random.default_rng(0), cfg)
        inner = noisy[200:280, 280:360]  # far from the edges: no lateral mixing
        assert (inner > 0).all()
        sigma_model = 0.0012 + 0.0019 * (z - 0.4) ** 2
        step = z**2 / (cfg.baseline_m * cfg.ir_focal_px / cfg.disparity_step_px)
        # Gaussian noise plus uniform quantization error.
        expected = np.sqrt(sigma_model**2 + step**2 / 12)
        assert inner.std() == pytest.approx(expected, rel=0.15)
        assert abs(inner.mean() - z) < 3 * expected / np.sqrt(inner.size) + step / 2
        # Values sit on the disparity grid.
        disparity = cfg.baseline_m * cfg.ir_focal_px / inner.astype(np.float64)
        k = disparity / cfg.disparity_step_px
        np.testing.assert_allclose(k, np.rint(k), atol=1e-3)


def test_seeded_and_dropout_at_edges_and_range():
    clean = _plane(1.0)
    a = apply_kinect_v1_noise(clean, K, np.random.default_rng(5))
    b = apply_kinect_v1_noise(clean, K, np.random.default_rng(5))
    c = apply_kinect_v1_noise(clean, K, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert clean.dtype == np.float32 and (clean[clean > 0] == 1.0).all()  # input untouched
    # Edge pixels of the square drop out about half the time; the interior almost never.
    rim = (a[140, 220:420] > 0).mean()
    assert 0.15 < rim < 0.85
    assert (a[200:280, 280:360] > 0).mean() > 0.999
    ranged = KinectNoiseConfig(enforce_range=True)
    assert not apply_kinect_v1_noise(_plane(3.5), K, np.random.default_rng(0), ranged).any()
    assert not apply_kinect_v1_noise(_plane(0.3), K, np.random.default_rng(0), ranged).any()
    assert (apply_kinect_v1_noise(_plane(0.3), K, np.random.default_rng(0))[240] > 0).any()


def test_grazing_surfaces_drop_out():
    # A plane tilted 80 deg to the view: beyond the grazing-dropout start.
    v, u = np.mgrid[0:480, 0:640]
    x = (u - K[0, 2]) / K[0, 0]
    tilt = np.tan(np.radians(80))
    depth = (1.0 / (1.0 - tilt * x)).astype(np.float32)  # z = 1 + tilt * X
    depth[(depth <= 0) | (depth > 2.5)] = 0
    angle = incidence_angle_rad(depth, K)
    centre = angle[240, 300:340]
    assert np.degrees(centre).mean() == pytest.approx(80.0, abs=1.5)
    noisy = apply_kinect_v1_noise(depth, K, np.random.default_rng(1))
    kept = (noisy[200:280, 300:340] > 0).mean()
    assert kept < 0.5
