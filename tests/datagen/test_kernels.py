"""The compiled kernels against plain numpy, and their compile-once contract."""

import shutil

import numpy as np
import pytest

from masslift.assets.object_asset import ObjectAsset
from masslift.datagen import kernels
from masslift.datagen.encode import depth_to_mm, encode_depth_png, encode_png
from masslift.datagen.generate import DatagenConfig, RendererPool, render_object


def _gl_buffers(rng, h=40, w=56):
    """Bottom-up reversed-Z depth with holes (0 = nothing drawn) and random colour."""
    depth = rng.uniform(0.0, 1.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.3] = 0.0
    depth[:5], depth[:, -7:] = 0.0, 0.0  # background bands on two sides
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    return depth, rgb


def test_crop_view_matches_numpy():
    rng = np.random.default_rng(0)
    depth_gl, rgb_gl = _gl_buffers(rng)
    a, b = np.float32(9.9), np.float32(0.1)
    top, left, h, w = 3, 4, 30, 41
    flat = rgb_gl.reshape(len(rgb_gl), -1)
    rgb, depth, mask = kernels.crop_view(depth_gl, flat, None, top, left, h, w, a, b)
    z = depth_gl[::-1][top : top + h, left : left + w]
    hit = z > 0
    expected = np.reciprocal(z * a + b) * hit  # the float32 operations the kernel mirrors
    np.testing.assert_array_equal(mask, hit)
    np.testing.assert_array_equal(depth, expected)
    colour = rgb_gl[::-1][top : top + h, left : left + w]
    np.testing.assert_array_equal(rgb, np.where(hit[..., None], colour, 255))


def test_crop_view_puts_transparent_geoms_over_white():
    rng = np.random.default_rng(4)
    depth_gl, rgb_gl = _gl_buffers(rng)
    cover = np.repeat(rng.integers(0, 256, depth_gl.shape, dtype=np.uint8)[..., None], 3, 2)
    cover[rng.random(depth_gl.shape) < 0.4] = 0  # no transparent geom there
    flat, cover_flat = rgb_gl.reshape(len(rgb_gl), -1), cover.reshape(len(cover), -1)
    a, b = np.float32(4.0), np.float32(0.25)
    rgb, depth, mask = kernels.crop_view(depth_gl, flat, cover_flat, 2, 3, 33, 45, a, b)
    box = (slice(2, 35), slice(3, 48))
    hit, seen = depth_gl[::-1][box] > 0, cover[::-1][box][..., 0]
    white = np.where(hit, 0, 255 - seen.astype(np.uint16))  # 255 T where nothing opaque
    want = np.minimum(rgb_gl[::-1][box].astype(np.uint16) + white[..., None], 255)
    np.testing.assert_array_equal(rgb, want)
    np.testing.assert_array_equal(mask, hit | (seen > 0))
    np.testing.assert_array_equal(depth, np.reciprocal(depth_gl[::-1][box] * a + b) * hit)


def test_nonzero_box_is_the_tight_box_in_either_row_order():
    rng = np.random.default_rng(1)
    for _ in range(50):
        hit = np.zeros((23, 31), bool)
        n = int(rng.integers(0, 4))
        hit[rng.integers(0, 23, n), rng.integers(0, 31, n)] = True
        rows, cols = np.flatnonzero(hit.any(1)), np.flatnonzero(hit.any(0))
        want = (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) if n else (0, 0, 0, 0)
        assert kernels.nonzero_box(hit, 0, 23, 0, 31, False) == want
        assert kernels.nonzero_box(hit[::-1].copy(), 0, 23, 0, 31, True) == want
    hit = np.zeros((10, 10), bool)
    hit[2, 2] = hit[8, 8] = True
    assert kernels.nonzero_box(hit, 0, 5, 0, 5, False) == (2, 3, 2, 3)  # only the box given
    # Float depth (as read back) and uint8 coverage, wide rows (searched in blocks of 16),
    # any box inside the image, blobs and scattered pixels.
    for _ in range(300):
        h, w = (int(x) for x in rng.integers(1, 60, 2))
        image = (rng.random((h, w)) < rng.random() * 0.2).astype(np.float32)
        if rng.random() < 0.5:
            r, c = int(rng.integers(0, h)), int(rng.integers(0, w))
            image[r : r + 9, c : c + 23] = 0.5
        r0, r1 = sorted(int(x) for x in rng.integers(0, h + 1, 2))
        c0, c1 = sorted(int(x) for x in rng.integers(0, w + 1, 2))
        inside = image[r0:r1, c0:c1] != 0
        rows, cols = np.flatnonzero(inside.any(1)), np.flatnonzero(inside.any(0))
        want = (0, 0, 0, 0)
        if inside.any():
            want = (r0 + rows[0], r0 + rows[-1] + 1, c0 + cols[0], c0 + cols[-1] + 1)
        assert kernels.nonzero_box(image, r0, r1, c0, c1, False) == want
        assert kernels.nonzero_box(image[::-1].copy(), r0, r1, c0, c1, True) == want
        cover = (image * 200).astype(np.uint8)
        assert kernels.nonzero_box(cover, r0, r1, c0, c1, False) == want


def test_millimetres_round_half_to_even_like_numpy():
    rng = np.random.default_rng(2)
    depth = rng.uniform(0.0, 9.0, (17, 29)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0.0
    depth[0, :6] = [0.0035, 0.0015, 0.0025, 1.0005, 0.0004, 65.5349]  # ties and tiny values
    depth[0, 4] = 0.0  # a 0.4 mm depth has no pixel to index it: tested below
    want = np.rint(depth * np.float32(1000)).astype(np.uint16)
    np.testing.assert_array_equal(depth_to_mm(depth), want)
    png, values = encode_depth_png(depth)
    assert png == encode_png(want)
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


def test_depth_png_of_a_crop_is_the_millimetre_png_anywhere_in_the_frame(boxes_of):
    rng = np.random.default_rng(7)
    H, W = 13, 19  # noqa: N806
    for top, left, h, w in boxes_of(rng, H, W):
        crop = rng.uniform(0.3, 60.0, (h, w)).astype(np.float32)
        crop[rng.random((h, w)) < 0.3] = 0.0
        png, values = encode_depth_png(crop, at=(top, left), size=(H, W))
        mm = depth_to_mm(crop)
        assert png == encode_png(mm, at=(top, left), size=(H, W)), (top, left, h, w)
        np.testing.assert_array_equal(values, crop[mm > 0])


def test_depth_values_of_object_like_rows_are_those_of_every_pixel_above_0_mm():
    # Rows as an object's crop has them: solid runs between background (copied whole), runs
    # with holes, all background, all object; sub-millimetre depth in the background parts.
    rng = np.random.default_rng(11)
    crop = rng.uniform(0.3, 9.0, (8, 23)).astype(np.float32)
    crop[0, :5] = crop[0, 20:] = 0.0  # a solid run
    crop[1, :3] = 0.0
    crop[1, 10] = crop[1, 12] = 0.0  # a run with holes
    crop[2] = 0.0  # no object
    crop[4, :2] = 0.0  # background on one side only
    crop[5, 21:] = 0.0
    crop[6, 0], crop[6, 22], crop[6, 11] = 0.0003, 0.0002, 0.0001  # below 0.5 mm: no pixel
    crop[7, :4], crop[7, 4] = 0.0, 0.0004
    mm = depth_to_mm(crop)
    for at, size in [((0, 0), None), ((3, 5), (14, 40))]:
        with pytest.raises(ValueError, match="0.5 mm"):
            encode_depth_png(crop, at=at, size=size)
        fine = np.where((crop > 0) & (mm == 0), np.float32(0), crop)
        png, values = encode_depth_png(fine, at=at, size=size)
        assert png == encode_png(mm, at=at, size=size)
        np.testing.assert_array_equal(values, fine[mm > 0])
    for col in (0, 22):  # the only such pixel in the background left or right of a run
        edge = np.where((crop > 0) & (mm == 0), np.float32(0), crop)
        edge[6, col] = 0.0003
        with pytest.raises(ValueError, match="0.5 mm"):
            encode_depth_png(edge)


def test_projected_box_holds_every_corner():
    rng = np.random.default_rng(3)
    K = np.array([[588.0, 0, 320], [0, 588, 240], [0, 0, 1]])
    T = np.eye(4)
    T[2, 3] = -2.0  # camera 2 m behind the origin, looking along +z
    pos = rng.normal(0, 0.1, (3, 3))
    xmat = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0].reshape(9) for _ in range(3)])
    aabb = np.concatenate([rng.normal(0, 0.02, (3, 3)), rng.uniform(0.01, 0.1, (3, 3))], 1)
    ids = np.array([0, 2])
    r0, r1, c0, c1 = kernels.projected_box(pos, xmat, ids, aabb[ids], T, K, 480, 640)
    for i, box in zip(ids, aabb[ids], strict=True):
        for s in np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T:
            world = xmat[i].reshape(3, 3) @ (box[:3] + s * box[3:]) + pos[i]
            cam = world - T[:3, 3]
            u, v = K[0, 0] * cam[0] / cam[2] + K[0, 2], K[1, 1] * cam[1] / cam[2] + K[1, 2]
            assert r0 <= v < r1 - 1 and c0 <= u < c1 - 1
    T[2, 3] = 0.0  # now the geoms straddle the image plane: no bound
    assert kernels.projected_box(pos, xmat, ids, aabb[ids], T, K, 480, 640)[0] == -1


@pytest.mark.parametrize(("scene", "glass"), [("object", False), ("tabletop", False),
                                              ("object", True)])  # fmt: skip
def test_warm_up_compiles_everything_datagen_calls(scene, glass, library, tmp_path):
    """A new type signature costs a second of compiling inside the first object's timing."""
    folder = library / "box_a"
    if glass:  # see-through: the whole-frame read-back, the coverage pass and its box
        folder = tmp_path / "glass_box"
        shutil.copytree(library / "box_a", folder)
        mjcf = folder / "object.xml"
        text = mjcf.read_text()
        assert 'rgba="0.8 0.3 0.2 1.0"' in text
        mjcf.write_text(text.replace('rgba="0.8 0.3 0.2 1.0"', 'rgba="0.8 0.3 0.2 0.5"'))
    kernels.warm_up()
    before = kernels.signatures()
    pool = RendererPool()
    try:
        asset = ObjectAsset.load(folder)
        config = DatagenConfig(scene=scene, view_set="canonical")
        assert render_object(asset, tmp_path / "box_a", config, pool).error is None
    finally:
        pool.close()
    assert kernels.signatures() == before


def test_surface_points_are_area_uniform_on_the_placed_meshes():
    # Mesh 0: a unit right triangle (area 0.5) and a degenerate one; mesh 1: a triangle of
    # area 1.5, placed by a rotation of 90 deg about z and a shift of +5 in x.
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 2, 0],  # mesh 0
                      [0, 0, 0], [3, 0, 0], [0, 1, 0]], np.float32)  # fmt: skip
    faces = np.array([[0, 1, 2], [0, 3, 3], [0, 1, 2]], np.int32)
    vert0, face0, n_faces = (np.array(x, np.int32) for x in ([0, 4], [0, 2], [2, 1]))
    rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    xmat, xpos = np.stack([np.eye(3).reshape(9), rz.reshape(9)]), np.array([[0.0] * 3, [5, 0, 0]])
    rng = np.random.default_rng(8)
    n = 40000
    points, area = kernels.surface_points(
        verts, faces, vert0, face0, n_faces, xmat, xpos, rng.random(n), rng.random(n),
        rng.random(n),
    )  # fmt: skip
    assert area == pytest.approx(2.0) and points.dtype == np.float32
    on_second = points[:, 0] > 2.5
    assert on_second.mean() == pytest.approx(0.75, abs=0.01)  # 1.5 of the 2 m^2
    first, second = points[~on_second], points[on_second] - [5, 0, 0]
    assert (first[:, :2] >= 0).all() and (first[:, :2].sum(1) <= 1 + 1e-6).all()
    local = second @ rz  # back into mesh 1's frame: x in [0, 3], y in [0, 1], x / 3 + y <= 1
    assert (local[:, 0] >= -1e-6).all() and (local[:, 1] >= -1e-6).all()
    assert (local[:, 0] / 3 + local[:, 1] <= 1 + 1e-5).all()
    assert np.abs(first[:, 0].mean() - 1 / 3) < 0.01  # uniform: the centroid of the triangle
    flat = np.zeros((3, 3), np.float32)
    _, none = kernels.surface_points(flat, faces[:1], vert0[:1], face0[:1], n_faces[:1] - 1,
                                     xmat[:1], xpos[:1], *rng.random((3, 4)))  # fmt: skip
    assert none == 0.0


def test_surface_points_pick_faces_as_searchsorted_does():
    # Triangles 10 m apart, some without area: the point tells which face was picked.
    rng = np.random.default_rng(4)
    for n_faces in (1, 2, 3, 8, 300):
        areas = rng.random(n_faces)
        areas[rng.random(n_faces) < 0.3] = 0.0  # never picked
        areas[0] = max(areas[0], 0.1)
        verts = np.zeros((3 * n_faces, 3), np.float32)
        verts[:, 0] = np.repeat(10.0 * np.arange(n_faces), 3)
        verts[1::3, 1] = 1.0
        verts[2::3, 2] = 2.0 * areas
        faces = np.arange(3 * n_faces, dtype=np.int32).reshape(-1, 3)
        u, r1, r2 = rng.random((3, 2000))
        u[:4] = [0.0, 0.5, 1.0 - 1e-16, 1e-300]
        one = np.zeros(1, np.int32)
        points, area = kernels.surface_points(
            verts, faces, one, one, np.array([n_faces], np.int32), np.eye(3).reshape(1, 9),
            np.zeros((1, 3)), u, r1, r2,
        )  # fmt: skip
        tri = verts.astype(float)[faces]
        cdf = np.cumsum(
            np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        )
        want = np.minimum(np.searchsorted(cdf, u * cdf[-1], side="right"), n_faces - 1)
        np.testing.assert_array_equal(np.floor(points[:, 0] / 10.0 + 0.5).astype(int), want)
        assert area == pytest.approx(0.5 * cdf[-1])
