import numpy as np
import pytest

from masslift.datagen.views import camera_distance_m, check_clip_range, object_views, tabletop_views
from masslift.sensor.camera import KinectCamera
from masslift.sensor.geometry import mujoco_to_pose

DIMS = (0.1, 0.2, 0.3)


def test_paper_views_names_angles_and_distance():
    views = object_views(DIMS)
    names = [v.name for v in views]
    assert names == [f"turntable_{a:03d}" for a in range(0, 360, 45)] + [
        "top",
        "bottom",
        "front",
        "back",
        "left",
        "right",
    ]
    diag = float(np.linalg.norm(DIMS))
    for v in views:
        eye, forward = v.T_ref_cam[:3, 3], v.T_ref_cam[:3, 2]
        assert np.linalg.norm(eye) == pytest.approx(2.1 * diag)
        np.testing.assert_allclose(forward, -eye / np.linalg.norm(eye), atol=1e-12)  # looks at 0
        R = v.T_ref_cam[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
    for v in views[:8]:
        elevation = np.degrees(np.arcsin(v.T_ref_cam[2, 3] / np.linalg.norm(v.T_ref_cam[:3, 3])))
        assert elevation == pytest.approx(30.0)
        # World +z appears upward in the image: the camera's y axis (down) points to -z.
        assert v.T_ref_cam[2, 1] < 0
    by_name = {v.name: v for v in views}
    np.testing.assert_allclose(
        by_name["front"].T_ref_cam[:3, 3] / (2.1 * diag), [0, -1, 0], atol=1e-12
    )
    np.testing.assert_allclose(by_name["turntable_000"].T_ref_cam[0, 3], 0.0, atol=1e-12)
    assert by_name["turntable_000"].T_ref_cam[1, 3] < 0  # azimuth 0 is in front (-y)
    np.testing.assert_allclose(by_name["top"].T_ref_cam[:3, 2], [0, 0, -1], atol=1e-12)


def test_distance_modes_and_subsets():
    assert camera_distance_m(DIMS, "max_dim") == pytest.approx(2.1 * 0.3)
    assert len(object_views(DIMS, "turntable")) == 8
    assert len(object_views(DIMS, "canonical")) == 6
    with pytest.raises(ValueError, match="distance_mode"):
        camera_distance_m(DIMS, "sphere")
    with pytest.raises(ValueError, match="view set"):
        object_views(DIMS, "all")


def test_clip_range_errors_name_the_object_and_view():
    camera = KinectCamera()
    check_clip_range(DIMS, object_views(DIMS), camera, "ok")
    big = (4.0, 4.0, 4.0)
    with pytest.raises(ValueError, match=r"huge: view 'turntable_000'.*clip range"):
        check_clip_range(big, object_views(big), camera, "huge")
    tiny = (0.01, 0.01, 0.01)
    with pytest.raises(ValueError, match="tiny"):
        check_clip_range(tiny, object_views(tiny, distance_mode="max_dim"), camera, "tiny")
    # Given the near plane, tiny objects are moved back just beyond it (large ones are not).
    moved = object_views(tiny, znear_m=camera.znear_m)
    check_clip_range(tiny, moved, camera, "tiny")
    radius = np.linalg.norm(tiny) / 2
    assert moved[0].distance_m == pytest.approx(camera.znear_m + radius + 0.02)
    assert object_views(DIMS, znear_m=0.1)[0].distance_m == pytest.approx(
        2.1 * np.linalg.norm(DIMS)
    )


def test_tabletop_views_are_the_robots_kinect_turned_about_the_object():
    from masslift.envs.lift import MassLiftEnv

    views = tabletop_views(0.75, 0.2)
    assert [v.name for v in views] == ["table_m144", "table_m072", "table_p000", "table_p072",
                                       "table_p144"]  # fmt: skip
    # The env turns the object anywhere on the full circle, so the views leave no gap wider
    # than 72 deg between turns seen in training.
    turns = sorted(v.azimuth_deg % 360 for v in views)
    assert max(np.diff([*turns, turns[0] + 360])) <= 72 + 1e-9
    # The centre view is exactly the camera the env renders its observation with.
    env = MassLiftEnv(obs_mode="rgbd")
    try:
        env.reset(seed=0)
        cam = env.scene.data.camera("kinect_obs")
        np.testing.assert_allclose(views[2].T_ref_cam, mujoco_to_pose(cam.xpos, cam.xmat),
                                   atol=1e-9)  # fmt: skip
    finally:
        env.close()
    target = np.array([0.0, 0.0, 0.85])
    for v in views:
        eye = v.T_ref_cam[:3, 3]
        assert np.linalg.norm(eye - target) == pytest.approx(v.distance_m)
        assert abs(eye[2] - views[2].T_ref_cam[2, 3]) < 1e-12  # turned about the vertical
        # The rig looks from -x; azimuth turns it counter-clockwise seen from above.
        bearing = np.degrees(np.arctan2(eye[1], eye[0])) % 360
        assert bearing == pytest.approx(180 + v.azimuth_deg)
