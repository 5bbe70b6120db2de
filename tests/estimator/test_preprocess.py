import numpy as np

from masslift.estimator.preprocess import PreprocessConfig, prepare_view


def _view(background: np.ndarray):
    rng = np.random.default_rng(3)
    mask = np.zeros((48, 64), dtype=bool)
    mask[10:30, 20:44] = True
    rgb = background.copy()
    rgb[mask] = rng.integers(0, 255, (int(mask.sum()), 3), dtype=np.uint8)
    depth = np.where(mask, np.float32(0.5), np.float32(0.0))
    K = np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]])
    return rgb, depth, K, mask


def test_isolation_removes_the_scene_around_the_mask():
    rng = np.random.default_rng(4)
    cluttered = _view(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    clean = _view(np.full((48, 64, 3), 255, dtype=np.uint8))
    before = cluttered[0].copy()
    config = PreprocessConfig(image_size=32, crop="mask")
    image, points = prepare_view(*cluttered, config)
    np.testing.assert_array_equal(image, prepare_view(*clean, config)[0])
    np.testing.assert_array_equal(points, prepare_view(*clean, config)[1])
    raw = PreprocessConfig(image_size=32, crop="mask", isolate=False)
    assert not np.array_equal(prepare_view(*cluttered, raw)[0], image)
    np.testing.assert_array_equal(cluttered[0], before)  # the caller's array is untouched
