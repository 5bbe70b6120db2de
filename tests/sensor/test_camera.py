import math

import mujoco
import numpy as np
import pytest

from masslift.sensor.camera import KinectCamera, RGBDRenderer, _geom_boxes
from masslift.sensor.geometry import (
    backproject,
    check_poses,
    invert_pose,
    look_at,
    mujoco_to_pose,
    pose_to_mujoco,
    pose_to_mujoco_xmat,
)

CAM = KinectCamera()


def _render(spec: mujoco.MjSpec, T_world_cam: np.ndarray, **kwargs):
    CAM.add_to_spec(spec, "kinect", T_parent_cam=T_world_cam)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with RGBDRenderer(model, CAM) as renderer:
        return renderer.render(data, "kinect", **kwargs)


def test_intrinsics_defaults_match_the_kinect():
    np.testing.assert_array_equal(CAM.K, [[588, 0, 320], [0, 588, 240], [0, 0, 1]])
    assert CAM.fovy_deg == pytest.approx(44.4, abs=0.01)
    K = CAM.K
    K[0, 0] = 1.0  # a copy: the camera stays intact
    assert CAM.K[0, 0] == 588.0


@pytest.mark.parametrize("axis", ["x", "y"])
def test_tilted_plane_recovers_principal_point_and_focal(axis):
    # A plane through (0, 0, z0) tilted by 30 deg: 1/depth is linear in the pixel coordinate and
    # equals 1/z0 exactly at the principal point; its slope gives tan(30 deg) / f.
    from scipy.spatial.transform import Rotation

    spec = mujoco.MjSpec()
    quat = Rotation.from_euler(axis, 30, degrees=True).as_quat(scalar_first=True)
    half_t = 0.001
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[2, 2, half_t], pos=[0, 0, half_t], quat=quat
    )
    frame = _render(spec, look_at([0, 0, 1], [0, 0, 0], up=(0, 1, 0)))
    z0 = 1.0 - (half_t + half_t / math.cos(math.radians(30)))
    depth = frame.depth_m.astype(np.float64)
    if axis == "y":  # tilt about y: depth varies along image columns
        profile, coord, centre, f = 1 / depth[200:280].mean(0), np.arange(640), 320.0, 588.0
    else:
        profile, coord, centre, f = 1 / depth[:, 280:360].mean(1), np.arange(480), 240.0, 588.0
    slope, intercept = np.polyfit(coord, profile, 1)
    assert (1 / z0 - intercept) / slope == pytest.approx(centre, abs=0.02)
    assert abs(slope) * f * z0 == pytest.approx(math.tan(math.radians(30)), rel=1e-4)


def test_box_depth_within_1mm_and_backprojection_within_2pct():
    size = np.array([0.2, 0.1, 0.16])
    distance = 0.6
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=size / 2, rgba=[1, 0, 0, 1])
    frame = _render(spec, look_at([0, -distance, 0], [0, 0, 0]))
    face = frame.depth_m[frame.mask]
    assert frame.mask.sum() > 10_000
    # Looking along +y at the -y face: planar depth is the same on the whole face.
    assert np.abs(face - (distance - size[1] / 2)).max() < 1e-3
    points = backproject(frame.depth_m, frame.K, frame.mask)
    extent = points.max(0) - points.min(0)
    # Image x is world x, image y is world -z; pixel sampling loses under one pixel per side.
    assert extent[0] == pytest.approx(size[0], rel=0.02)
    assert extent[1] == pytest.approx(size[2], rel=0.02)
    world = points @ frame.T_world_cam[:3, :3].T + frame.T_world_cam[:3, 3]
    assert np.abs(world[:, 1] + size[1] / 2).max() < 1e-3
    # White background, coloured object.
    assert (frame.rgb[~frame.mask] == 255).all()
    assert frame.rgb[frame.mask][:, 0].mean() > 2 * frame.rgb[frame.mask][:, 2].mean()
    _assert_roi_holds_everything(frame)


def _assert_roi_holds_everything(frame):
    """Outside frame.roi there is only background: white, no depth, no mask."""
    outside = np.ones(frame.mask.shape, dtype=bool)
    outside[frame.roi] = False
    assert outside.any() and not outside.all()
    assert (frame.rgb[outside] == 255).all()
    assert not frame.depth_m[outside].any() and not frame.mask[outside].any()
    rows, cols = frame.roi  # tight: the box's border rows and columns hold object pixels
    assert frame.mask[rows.start].any() and frame.mask[rows.stop - 1].any()
    assert frame.mask[:, cols.start].any() and frame.mask[:, cols.stop - 1].any()


def test_override_pose_and_segmentation_mask():
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(
        name="a", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05], pos=[0.1, 0, 0]
    )
    spec.worldbody.add_geom(
        name="b", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05], pos=[-0.1, 0, 0]
    )
    CAM.add_to_spec(spec, "kinect")  # at the origin: sees nothing until moved
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    T = look_at([0, -0.8, 0], [0, 0, 0])
    saved = data.cam_xpos.copy()
    with RGBDRenderer(model, CAM) as renderer:
        frame = renderer.render(data, "kinect", T_world_cam=T, mask_geoms=[model.geom("a").id])
    np.testing.assert_array_equal(data.cam_xpos, saved)  # the override is not left behind
    np.testing.assert_allclose(frame.T_world_cam, T, atol=1e-9)
    hit = frame.depth_m > 0
    # Geom "a" (x = +0.1) appears in the right half of the image, "b" in the left.
    assert frame.mask.any() and (frame.mask <= hit).all()
    assert frame.mask[:, 320:].sum() > 0 and frame.mask[:, :320].sum() == 0
    assert hit[:, :320].sum() > 0


def _full_frame_box(hit: np.ndarray) -> tuple[slice, slice]:
    rows = np.flatnonzero(hit.any(axis=1))
    cols = np.flatnonzero(hit.any(axis=0))
    if rows.size == 0:
        return slice(0, 0), slice(0, 0)
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


def test_roi_is_the_tight_box_from_near_far_and_partial_views():
    """The renderer scans only the projection of the geoms' boxes: that must never cut pixels."""
    spec = mujoco.MjSpec()
    # Boxes: their bounding boxes are themselves, so the scanned region is tight. The rotated
    # body makes their frames differ from the world's.
    body = spec.worldbody.add_body(pos=[0.02, -0.01, 0.03], quat=[0.9, 0.1, 0.3, 0.2])
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.02, 0.08])
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.015, 0.03, 0.02], pos=[0.07, 0, 0])
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.1, 0.07], pos=[0.5, 0, 0.3]
    )
    CAM.add_to_spec(spec, "kinect")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(7)
    poses = []
    for i in range(24):
        eye = rng.normal(size=3)
        eye *= (0.15 + 0.05 * i) / np.linalg.norm(eye)  # 0.15 m (clipped) to 1.3 m
        target = rng.normal(size=3) * 0.1  # off-centre: the object may leave the frame
        poses.append(look_at(eye, target))
    # Face-on views of the world-aligned box: its silhouette has straight horizontal and
    # vertical edges, so every row and column of the box's projection holds pixels.
    for dx, dz in rng.uniform(-0.003, 0.003, (12, 2)):
        poses.append(look_at([0.5 + dx, -0.6, 0.3 + dz], [0.5 + dx, 0.0, 0.3 + dz]))
    with RGBDRenderer(model, CAM) as boxed, RGBDRenderer(model, CAM) as full:
        full._geom_boxes = None  # as if something drawn were unbounded: reads whole frames
        for i, T in enumerate(poses):
            frame = boxed.render(data, "kinect", T_world_cam=T)  # reads back the box only
            reference = full.render(data, "kinect", T_world_cam=T)
            assert frame.roi == _full_frame_box(reference.depth_m > 0), (i, T)
            for name in ("rgb", "depth_m", "mask"):
                np.testing.assert_array_equal(getattr(frame, name), getattr(reference, name))


def test_no_box_bound_when_something_drawn_is_not_a_bounded_geom():
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    assert _geom_boxes(spec.compile()) is None
    spec = mujoco.MjSpec()
    a, b = (spec.worldbody.add_site(name=n, pos=[x, 0, 0]) for n, x in (("a", 0), ("b", 0.1)))
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01])
    tendon = spec.add_tendon(name="t")
    tendon.wrap_site("a")
    tendon.wrap_site("b")
    assert _geom_boxes(spec.compile()) is None
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01])
    ids, boxes = _geom_boxes(spec.compile())
    assert ids.tolist() == [0] and boxes.shape == (1, 6)


def test_pose_conversion_roundtrip():
    T = look_at([0.3, -0.5, 0.4], [0.01, 0.02, 0.0])
    pos, quat = pose_to_mujoco(T)
    xmat = np.zeros(9)
    mujoco.mju_quat2Mat(xmat, quat)
    np.testing.assert_allclose(mujoco_to_pose(pos, xmat), T, atol=1e-12)
    np.testing.assert_array_equal(mujoco_to_pose(*pose_to_mujoco_xmat(T)), T)  # exact
    # OpenCV z axis points at the target.
    forward = T[:3, 2]
    to_target = np.array([0.01, 0.02, 0.0]) - T[:3, 3]
    np.testing.assert_allclose(forward, to_target / np.linalg.norm(to_target), atol=1e-12)
    top = look_at([0, 0, 1], [0, 0, 0])  # up parallel to the view: fallback keeps it defined
    np.testing.assert_allclose(top[:3, :3] @ top[:3, :3].T, np.eye(3), atol=1e-12)


def test_invert_pose_is_the_rigid_inverse():
    T = look_at([0.3, -0.5, 0.4], [0.01, 0.02, 0.0])
    inv = invert_pose(T)
    np.testing.assert_allclose(inv, np.linalg.inv(T), atol=1e-12)
    np.testing.assert_allclose(inv @ T, np.eye(4), atol=1e-12)
    assert inv[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    T_before = T.copy()
    invert_pose(T)
    np.testing.assert_array_equal(T, T_before)  # the input is not edited


def test_render_views_refuses_bad_poses_before_rendering():
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05])
    CAM.add_to_spec(spec, "kinect")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    good = look_at([0, -0.8, 0], [0, 0, 0])
    flipped, stretched, nan = good.copy(), good.copy(), good.copy()
    flipped[:3, 1] *= -1  # a reflection
    stretched[:3, :3] *= 1.01  # not orthonormal
    nan[3, 3] = np.nan  # outside the rotation: only the finiteness check sees it
    with RGBDRenderer(model, CAM) as renderer:
        for bad, message in [(good[:3], "finite 4x4 matrix, got shape"),
                             (flipped, "not a proper rotation"), (stretched, "not a proper rotation"),
                             (nan, "non-finite")]:  # fmt: skip
            with pytest.raises(ValueError, match=message):
                renderer.render_views(data, "kinect", [good, bad])
        frames = renderer.render_views(data, "kinect", [good, None])
    np.testing.assert_array_equal(frames[0].T_world_cam, good)
    # None: the camera's own pose in data (at the origin, inside the sphere: nothing seen).
    assert frames[0].mask.any() and not frames[1].mask.any()


def test_a_model_camera_with_other_intrinsics_is_refused():
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05])
    CAM.add_to_spec(spec, "kinect")
    KinectCamera(fx_px=590.0).add_to_spec(spec, "other")  # 2 px off: beyond the 1e-3 tolerance
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with RGBDRenderer(model, CAM) as renderer:
        with pytest.raises(ValueError, match="'other' renders with K"):
            renderer.render_views(data, "other", [None])
        assert len(renderer.render_views(data, "kinect", [None])) == 1


def test_bad_configuration_is_named():
    with pytest.raises(ValueError, match="zfar_m"):
        KinectCamera(znear_m=2.0, zfar_m=1.0)
    with pytest.raises(ValueError, match="width_px"):
        KinectCamera(width_px=0)
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05])
    spec.worldbody.add_camera(name="plain", pos=[0, 0, 1])  # fovy camera: other intrinsics
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 640, 480
    model = spec.compile()
    data = mujoco.MjData(model)
    with RGBDRenderer(model, CAM) as renderer, pytest.raises(ValueError, match="add_to_spec"):
        renderer.render(data, "plain")


def test_transparent_geoms_over_white_and_in_the_mask():
    spec = mujoco.MjSpec()
    spec.add_material(name="glass", rgba=[1, 0, 0, 0.5], emission=1.0, specular=0.0)
    spec.worldbody.add_geom(
        name="glass", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05], material="glass"
    )
    spec.worldbody.add_geom(
        name="solid", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03] * 3, pos=[0.15, 0, 0]
    )
    CAM.add_to_spec(spec, "kinect", T_parent_cam=look_at([0.05, -0.6, 0], [0.05, 0, 0]))
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with RGBDRenderer(model, CAM) as renderer:
        frame = renderer.render(data, "kinect")
        seg = renderer.render(data, "kinect", mask_geoms=np.arange(model.ngeom)).mask
    np.testing.assert_array_equal(frame.mask, seg)  # the glass is in the mask...
    glass = frame.mask & (frame.depth_m == 0)  # ...but writes no depth, like glass to a Kinect
    assert glass.sum() > 3000 and (frame.depth_m > 0).sum() > 1000
    # Emissive red, alpha 0.5, over white: red stays saturated; green and blue are the white
    # seen through both faces of the sphere, 255 * (1 - 0.5) ** 2.
    colour = frame.rgb[glass].astype(float).mean(axis=0)
    assert colour[0] > 250
    assert colour[1] == pytest.approx(255 * 0.25, abs=3) and abs(colour[1] - colour[2]) < 1
    assert (frame.rgb[~frame.mask] == 255).all()
    _assert_roi_holds_everything(frame)


def test_check_poses_refuses_any_bad_pose_and_copies_the_good_ones():
    good = [look_at([0.3, -0.5, 0.4], [0, 0, 0]), look_at([0, 0, 1], [0, 0, 0])]
    T = check_poses(good, "pose")
    assert T.shape == (2, 4, 4) and not np.shares_memory(T, good[0])
    np.testing.assert_array_equal(T[1], good[1])
    assert check_poses([], "pose").shape == (0, 4, 4)
    flipped, skew, inf = good[0].copy(), good[0].copy(), good[0].copy()
    flipped[:3, 0] *= -1
    skew[0, 1] += 1e-5  # orthonormal to 1e-5 only
    inf[1, 3] = np.inf
    for bad, message in [(flipped, "proper rotation"), (skew, "proper rotation"),
                         (inf, "non-finite"), (np.eye(3), r"shape \(3, 3\)")]:  # fmt: skip
        with pytest.raises(ValueError, match=message):
            check_poses([*good, bad], "pose")
    slightly = good[0].copy()
    slightly[0, 1] += 1e-7  # within the tolerance
    check_poses([slightly], "pose")
