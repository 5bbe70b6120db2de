"""The heuristic mass baselines on analytically rendered depth images."""

import numpy as np
import pytest

from masslift.benchmarks.baselines import (
    BoxDensityBaseline,
    BoxEstimate,
    MedianMassBaseline,
    StructuredBaseline,
    visible_box,
)

W, H = 320, 240
K = np.array([[294.0, 0.0, 160.0], [0.0, 294.0, 120.0], [0.0, 0.0, 1.0]])


def _rays():
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    return (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]  # ray (rx, ry, 1) per pixel


def face_on_box(sx, sy, z0):
    """Planar depth of a box whose front face (sx by sy, centred on the axis) is at z0."""
    rx, ry = _rays()
    mask = (np.abs(rx * z0) <= sx / 2) & (np.abs(ry * z0) <= sy / 2)
    return np.where(mask, z0, 0.0).astype(np.float32), mask


def sphere(r, zc):
    """Planar depth of a sphere of radius r centred on the optical axis at distance zc."""
    rx, ry = _rays()
    a = rx**2 + ry**2 + 1.0
    disc = zc**2 - a * (zc**2 - r**2)  # ray t*(rx, ry, 1) hits |p - c| = r; t is the planar depth
    mask = disc >= 0
    t = (zc - np.sqrt(np.where(mask, disc, 0.0))) / a
    return np.where(mask, t, 0.0).astype(np.float32), mask


def test_face_on_cube_volume():
    depth, mask = face_on_box(0.10, 0.10, 0.5)
    box = visible_box(depth, K, mask)
    assert box.relief_m == pytest.approx(0.0, abs=1e-6)
    # Flat face: no relief, so the unseen extent is floored at the smaller visible extent.
    assert box.depth_m == pytest.approx(box.height_m)
    assert box.width_m == pytest.approx(0.10, rel=0.03)
    assert box.volume_m3 == pytest.approx(0.001, rel=0.08)


def test_rectangle_orientation_is_found():
    depth, mask = face_on_box(0.20, 0.05, 0.6)
    box = visible_box(depth, K, mask)
    assert box.width_m == pytest.approx(0.20, rel=0.03)
    assert box.height_m == pytest.approx(0.05, rel=0.06)
    # Transposing the image swaps the image axes; the oriented box does not care.
    box_t = visible_box(depth.T.copy(), K, mask.T.copy())
    assert box_t.width_m == pytest.approx(box.width_m, rel=0.03)


def test_sphere_relief_is_mirrored():
    r, zc = 0.05, 0.5
    depth, mask = sphere(r, zc)
    box = visible_box(depth, K, mask)
    # Visible relief runs from the near pole (zc - r) to the silhouette (zc - r^2/zc).
    assert box.relief_m == pytest.approx(r - r * r / zc, rel=0.08)
    assert box.depth_m == max(2 * box.relief_m, box.height_m)
    assert box.depth_m == pytest.approx(2 * r, rel=0.1)
    # The 0.5/99.5 percentile extents trim a disk by a few percent (its edges are thin).
    assert box.width_m == pytest.approx(2 * r, rel=0.1)


def test_visible_box_rejects_bad_views():
    depth, mask = face_on_box(0.1, 0.1, 0.5)
    with pytest.raises(ValueError, match="object pixels"):
        visible_box(np.zeros_like(depth), K, mask)
    with pytest.raises(ValueError, match="equal 2-D shapes"):
        visible_box(depth, K, mask[:10])
    with pytest.raises(ValueError, match="intrinsics"):
        visible_box(depth, np.eye(2), mask)
    bad = depth.copy()
    bad[mask] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        visible_box(bad, K, mask)


def test_median_mass_baseline():
    b = MedianMassBaseline.fit([1.0, 10.0, 2.0])
    assert b.mass_kg == pytest.approx(2.0)
    assert b.predict(None, None, None) == b.mass_kg
    assert MedianMassBaseline.fit([1.0, 4.0]).mass_kg == pytest.approx(2.0)  # geometric middle
    with pytest.raises(ValueError, match="positive"):
        MedianMassBaseline.fit([1.0, -1.0])
    with pytest.raises(ValueError, match=r"positive finite masses, got \[\]"):
        MedianMassBaseline.fit([])


def test_median_is_the_alde_optimal_constant():
    m = np.array([0.1, 0.3, 1.0, 2.0, 9.0])
    best = MedianMassBaseline.fit(m).mass_kg
    alde = lambda c: np.mean(np.abs(np.log(c) - np.log(m)))  # noqa: E731
    for c in (best * 0.8, best * 1.25, m.mean()):
        assert alde(best) < alde(c)


def test_box_density_fit_recovers_density_of_cubes():
    rho = 700.0
    train = []
    for side in (0.05, 0.08, 0.12, 0.15):
        depth, mask = face_on_box(side, side, 2.1 * side * np.sqrt(3))
        train.append((depth, K, mask, rho * side**3))
    # A view with too few pixels is skipped, not fatal.
    tiny, tiny_mask = face_on_box(0.001, 0.001, 0.5)
    train.append((tiny, K, tiny_mask, 1.0))
    b = BoxDensityBaseline.fit(train)
    assert b.n_fit_views == 4
    assert b.density_kg_m3 == pytest.approx(rho, rel=0.08)
    depth, mask = face_on_box(0.1, 0.1, 0.6)
    assert b.predict(depth, K, mask) == pytest.approx(rho * 0.001, rel=0.12)


def test_box_density_fit_absorbs_shape_bias():
    # Spheres fill pi/6 of their box (and the box is built from partial relief); fitting on
    # spheres gives a lower density, and predictions of other spheres are right again.
    rho = 1000.0
    train = []
    for r in (0.03, 0.05, 0.08):
        depth, mask = sphere(r, 2.1 * 2 * r * np.sqrt(3))
        train.append((depth, K, mask, rho * 4 / 3 * np.pi * r**3))
    b = BoxDensityBaseline.fit(train)
    assert b.density_kg_m3 < 0.75 * rho
    r = 0.06
    depth, mask = sphere(r, 2.1 * 2 * r * np.sqrt(3))
    assert b.predict(depth, K, mask) == pytest.approx(rho * 4 / 3 * np.pi * r**3, rel=0.1)
    with pytest.raises(ValueError, match="no training view"):
        BoxDensityBaseline.fit([])


def _box(w, h, d):
    return BoxEstimate(width_m=w, height_m=h, depth_m=d, relief_m=d / 2, n_points=100)


def test_structured_baseline_recovers_an_exact_log_linear_law():
    rng = np.random.default_rng(0)
    density = {"wood": 600.0, "steel": 7800.0}
    fill = {"box": 1.0, "cup": 0.1}
    boxes, cats, mats, masses = [], [], [], []
    for _ in range(200):
        w, h, d = rng.uniform(0.02, 0.3, size=3)
        c, m = rng.choice(list(fill)), rng.choice(list(density))
        boxes.append(_box(w, h, d))
        cats.append(c)
        mats.append(m)
        masses.append(density[m] * fill[c] * w * h * d)
    model = StructuredBaseline.fit(boxes, cats, mats, masses, ridge=1e-9)
    test = [_box(0.1, 0.05, 0.2), _box(0.2, 0.2, 0.02)]
    pred = model.predict_many(test, ["cup", "box"], ["steel", "wood"])
    np.testing.assert_allclose(pred, [7800 * 0.1 * 0.001, 600 * 1.0 * 0.0008], rtol=1e-5)
    # An unseen category falls back to the intercept (no crash, a finite mass).
    unseen = model.predict_many(test[:1], ["vase"], ["steel"])
    assert np.isfinite(unseen).all() and unseen[0] > 0
    assert model.categories == ("box", "cup") and model.n_fit_views == 200
    with pytest.raises(ValueError, match="zero extent"):
        model.predict_many([_box(0.1, 0.0, 0.1)], ["box"], ["wood"])
