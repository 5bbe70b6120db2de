"""Surface points: uniform over the meshes' area, in the object frame, the same for a seed."""

import numpy as np
import pytest

from masslift.assets.object_asset import ObjectAsset
from masslift.datagen.generate import sample_surface, sample_triangles
from masslift.datagen.scene import build_scene


def test_points_are_area_uniform_and_never_on_faces_without_area():
    # A unit right triangle (area 0.5), a degenerate one, and one of area 1.5 at x = 5.
    triangles = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                          [[0, 0, 0], [2, 2, 0], [2, 2, 0]],
                          [[5, 0, 0], [8, 0, 0], [5, 1, 0]]], float)  # fmt: skip
    points, area = sample_triangles(triangles, 40000, np.random.default_rng(8))
    assert area == pytest.approx(2.0) and points.dtype == np.float32 and points.shape == (40000, 3)
    on_third = points[:, 0] >= 5
    assert on_third.mean() == pytest.approx(0.75, abs=0.01)  # 1.5 of the 2 m^2
    first, third = points[~on_third], points[on_third] - [5, 0, 0]
    for tri, x_max in ((first, 1), (third, 3)):  # inside: x, y >= 0, x / x_max + y <= 1
        assert (tri[:, :2] >= -1e-6).all() and (tri[:, 0] / x_max + tri[:, 1] <= 1 + 1e-6).all()
        assert np.abs(tri[:, :2].mean(0) - [x_max / 3, 1 / 3]).max() < 0.02  # the centroid
    flat = np.zeros((1, 3, 3))
    assert sample_triangles(flat, 4, np.random.default_rng(0))[1] == 0.0
    assert sample_triangles(flat[:0], 4, np.random.default_rng(0))[1] == 0.0


def test_object_points_lie_on_the_box_and_repeat_for_a_seed(library):
    asset = ObjectAsset.load(library / "box_a")
    scene = build_scene(asset)
    points = sample_surface(scene, 4096, np.random.default_rng(3))
    half = np.asarray(asset.dims_m) / 2
    on_face = np.abs(points) / half  # object frame: the box is centred on its origin
    assert (on_face <= 1 + 1e-5).all() and np.allclose(on_face.max(1), 1, atol=1e-5)
    axis = on_face.argmax(1)  # each face's share is its share of the area
    areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
    np.testing.assert_allclose(np.bincount(axis, minlength=3) / len(axis),
                               areas / areas.sum(), atol=0.02)  # fmt: skip
    again = sample_surface(build_scene(asset), 4096, np.random.default_rng(3))
    assert again.tobytes() == points.tobytes()
    assert sample_surface(scene, 4096, np.random.default_rng(4)).tobytes() != points.tobytes()
