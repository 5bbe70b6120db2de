"""The renderer's pixel steps on synthetic read-backs: crop, depth, mask and boxes."""

import numpy as np

from masslift.sensor.camera import _crop_pixels, _projected_box, bounding_box


def _gl_buffers(rng, h=40, w=56):
    """Bottom-up reversed-Z depth with holes (0 = nothing drawn) and random colour."""
    depth = rng.uniform(0.0, 1.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.3] = 0.0
    depth[:5], depth[:, -7:] = 0.0, 0.0  # background bands on two sides
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    return depth, rgb


def test_crop_is_linear_depth_colour_on_white_and_the_drawn_pixels():
    rng = np.random.default_rng(0)
    depth_gl, rgb_gl = _gl_buffers(rng)
    a, b = np.float32(9.9), np.float32(0.1)  # near 0.1 m, far 10 m
    box = (slice(3, 33), slice(4, 45))
    z = depth_gl[::-1][box]  # GL's first row is the image's last
    rgb, depth, mask = _crop_pixels(z, rgb_gl[::-1][box], None, a, b)
    hit = z > 0
    np.testing.assert_array_equal(mask, hit)
    assert depth.dtype == np.float32 and rgb.dtype == np.uint8
    np.testing.assert_array_equal(depth, np.float32(1) / (z * a + b) * hit)
    np.testing.assert_allclose(depth[hit], 1 / (z[hit] * 9.9 + 0.1), rtol=1e-6)
    assert (depth[~hit] == 0).all()
    np.testing.assert_array_equal(rgb, np.where(hit[..., None], rgb_gl[::-1][box], 255))
    # Reversed Z: 1 at the near plane, 0 at the far one.
    ends = _crop_pixels(np.array([[1.0, 1e-30]], np.float32), np.zeros((1, 2, 3), np.uint8),
                        None, a, b)[1]  # fmt: skip
    np.testing.assert_allclose(ends, [[0.1, 10.0]], rtol=1e-6)


def test_crop_puts_transparent_geoms_over_white():
    rng = np.random.default_rng(4)
    depth_gl, rgb_gl = _gl_buffers(rng)
    cover = rng.integers(0, 256, depth_gl.shape, dtype=np.uint8)  # 255 (1 - T)
    cover[rng.random(depth_gl.shape) < 0.4] = 0  # no transparent geom there
    a, b = np.float32(4.0), np.float32(0.25)
    box = (slice(2, 35), slice(3, 48))
    z, colour, seen = depth_gl[::-1][box], rgb_gl[::-1][box], cover[::-1][box]
    rgb, depth, mask = _crop_pixels(z, colour, seen, a, b)
    hit = z > 0
    white = np.where(hit, 0, 255 - seen.astype(int))  # 255 T where nothing opaque
    np.testing.assert_array_equal(rgb, np.minimum(colour.astype(int) + white[..., None], 255))
    np.testing.assert_array_equal(mask, hit | (seen > 0))
    np.testing.assert_array_equal(depth, np.float32(1) / (z * a + b) * hit)  # glass: depth 0


def test_bounding_box_is_the_tight_box():
    rng = np.random.default_rng(1)
    for _ in range(200):
        h, w = (int(x) for x in rng.integers(1, 40, 2))
        image = (rng.random((h, w)) < rng.random() * 0.2).astype(np.float32)
        rows, cols = np.flatnonzero(image.any(1)), np.flatnonzero(image.any(0))
        want = (slice(0, 0), slice(0, 0))
        if image.any():
            want = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        assert bounding_box(image) == want
        assert bounding_box(image[::-1].copy()[::-1]) == want  # a GL read-back, rows reversed
        assert bounding_box((image * 200).astype(np.uint8)) == want
    hit = np.zeros((10, 10), bool)
    hit[2, 2] = hit[8, 8] = True
    assert bounding_box(hit) == (slice(2, 9), slice(2, 9))
    assert bounding_box(hit[:5, :5]) == (slice(2, 3), slice(2, 3))


def test_projected_box_holds_every_corner():
    rng = np.random.default_rng(3)
    K = np.array([[588.0, 0, 320], [0, 588, 240], [0, 0, 1]])
    T = np.eye(4)
    T[2, 3] = -2.0  # camera 2 m behind the origin, looking along +z
    pos = rng.normal(0, 0.1, (3, 3))
    xmat = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0].reshape(9) for _ in range(3)])
    aabb = np.concatenate([rng.normal(0, 0.02, (3, 3)), rng.uniform(0.01, 0.1, (3, 3))], 1)
    ids = np.array([0, 2])
    rows, cols = _projected_box((ids, aabb[ids]), (pos, xmat), T, K, (480, 640))
    v_all, u_all = [], []
    for i, box in zip(ids, aabb[ids], strict=True):
        for s in np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T:
            cam = xmat[i].reshape(3, 3) @ (box[:3] + s * box[3:]) + pos[i] - T[:3, 3]
            u_all.append(K[0, 0] * cam[0] / cam[2] + K[0, 2])
            v_all.append(K[1, 1] * cam[1] / cam[2] + K[1, 2])
    # Every corner inside, with a pixel of margin each side.
    assert rows == slice(int(np.floor(min(v_all))) - 1, int(np.floor(max(v_all))) + 2)
    assert cols == slice(int(np.floor(min(u_all))) - 1, int(np.floor(max(u_all))) + 2)
    # Clipped to the image; nothing in view is the empty box; no geoms, nothing drawn.
    T[0, 3] = 1.0  # the boxes now reach past the left edge
    assert _projected_box((ids, aabb[ids]), (pos, xmat), T, K, (480, 640))[1].start == 0
    T[0, 3] = 50.0
    empty = (slice(0, 0), slice(0, 0))
    assert _projected_box((ids, aabb[ids]), (pos, xmat), T, K, (480, 640)) == empty
    assert _projected_box((ids[:0], aabb[:0]), (pos, xmat), T, K, (480, 640)) == empty
    T[:3, 3] = 0.0  # the geoms straddle the image plane: no bound but the frame
    frame = (slice(0, 480), slice(0, 640))
    assert _projected_box((ids, aabb[ids]), (pos, xmat), T, K, (480, 640)) == frame
    assert _projected_box(None, (pos, xmat), T, K, (480, 640)) == frame
