"""Camera geometry without rendering: OpenCV poses, MuJoCo conversions, K, back-projection,
and the pose of the robot's Kinect (``assets/scene/kinect_rig.xml``).

Poses are 4x4 camera-to-world (or camera-to-parent) matrices with OpenCV camera axes: x right,
y down, z forward. MuJoCo cameras look down their -z axis with +y up; converting between the
two is a rotation by 180 degrees about x, which negates the rotation's y and z columns.
"""

from __future__ import annotations

import functools
import math
from importlib import resources

import mujoco
import numpy as np

_FLIP_YZ = np.array([1.0, -1.0, -1.0])  # R_mujoco = R_opencv * _FLIP_YZ, and back
# The OpenCV camera in a MuJoCo camera's (or camera mount's) frame, as a (4, 4) pose.
T_MOUNT_CV = np.diag([1.0, -1.0, -1.0, 1.0])
KINECT_MOUNT = "kinect_mount"  # the rig's body, whose frame is a MuJoCo camera frame


@functools.cache
def kinect_rig_pose() -> np.ndarray:
    """(4, 4) camera-to-world pose, OpenCV axes, of the robot's Kinect in the lift scene's world
    (the rig's body; lift.xml includes the rig at the world level). Read-only: it is cached."""
    path = resources.files("masslift.assets") / "scene" / "kinect_rig.xml"
    model = mujoco.MjSpec.from_file(str(path)).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    body = data.body(KINECT_MOUNT)
    T = mujoco_to_pose(body.xpos, body.xmat)
    T.flags.writeable = False
    return T


def backproject(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) float64 points, OpenCV camera frame, from planar depth (H, W) and K (3, 3)."""
    depth_m = np.asarray(depth_m)
    valid = depth_m > 0
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    v, u = np.nonzero(valid)
    d = depth_m[v, u].astype(np.float64)
    x = (u - K[0, 2]) * d / K[0, 0]
    y = (v - K[1, 2]) * d / K[1, 1]
    return np.stack([x, y, d], axis=1)


def look_at(eye_m, target_m, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) camera-to-world pose, OpenCV axes, at ``eye_m`` looking at ``target_m``.

    ``up`` is the world direction that appears upward in the image; when it is parallel to the
    viewing direction a fallback (+y, then +x) is used so top and bottom views are defined.
    """
    eye = np.asarray(eye_m, dtype=float)
    forward = np.asarray(target_m, dtype=float) - eye
    norm = math.sqrt(float(forward @ forward))
    if not norm > 0:
        raise ValueError(f"look_at: eye {eye.tolist()} coincides with the target")
    forward /= norm
    for candidate in (up, (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)):
        right = np.cross(forward, np.asarray(candidate, dtype=float))
        if math.sqrt(float(right @ right)) > 1e-6:
            break
    right /= math.sqrt(float(right @ right))
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, forward, eye
    return T


def pose_to_mujoco(T_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV camera pose (4, 4) -> MuJoCo camera ``pos`` (3,) and ``quat`` (4,) (w, x, y, z)."""
    pos, xmat = pose_to_mujoco_xmat(T_cam)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, xmat)
    return pos, quat


def pose_to_mujoco_xmat(T_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV camera pose (4, 4) -> MuJoCo ``cam_xpos`` (3,) and ``cam_xmat`` (9,), new arrays.
    Signs only, so :func:`mujoco_to_pose` gives back exactly ``T_cam``."""
    return T_cam[:3, 3].copy(), (T_cam[:3, :3] * _FLIP_YZ).reshape(9)


def mujoco_to_pose(pos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    """MuJoCo camera position (3,) and rotation matrix (9,) or (3, 3) -> OpenCV pose (4, 4)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(xmat, dtype=float).reshape(3, 3) * _FLIP_YZ
    T[:3, 3] = pos
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """The inverse (4, 4) of a rigid pose ``T`` (4, 4): ``[R^T, -R^T t]``."""
    R_inv = T[:3, :3].T
    inv = np.eye(4)
    inv[:3, :3] = R_inv
    inv[:3, 3] = -(R_inv @ T[:3, 3])
    return inv


def check_poses(Ts, what: str) -> np.ndarray:
    """The poses ``Ts`` (each (4, 4)) as one new (N, 4, 4) float64 array, refused unless all are
    finite with proper rotations (orthonormal to 1e-6, determinant > 0)."""
    shapes = {np.shape(P) for P in Ts} - {(4, 4)}
    if shapes:
        raise ValueError(f"{what} must be a finite 4x4 matrix, got shape {min(shapes)}")
    T = np.array(Ts, dtype=float).reshape(-1, 4, 4)
    if not np.isfinite(T).all():
        raise ValueError(f"{what} must be a finite 4x4 matrix, got non-finite entries")
    R = T[:, :3, :3]  # (N, 3, 3)
    off_identity = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(initial=0.0)
    if not (off_identity <= 1e-6 and np.linalg.det(R).min(initial=1.0) > 0):
        raise ValueError(f"{what} rotation is not a proper rotation matrix")
    return T


def model_camera_K(model: mujoco.MjModel, cam_id: int, width_px: int, height_px: int) -> np.ndarray:
    """The (3, 3) K that MuJoCo really renders with for camera ``cam_id`` at this image size."""
    sensor = np.asarray(model.cam_sensorsize[cam_id], dtype=float)
    if sensor[1] > 0:
        res = np.asarray(model.cam_resolution[cam_id], dtype=float)
        if tuple(res) != (width_px, height_px):
            raise ValueError(
                f"camera {cam_id}: resolution {res.astype(int).tolist()} differs from the "
                f"rendered {width_px} x {height_px}"
            )
        focal_x, focal_y, pp_x, pp_y = (float(v) for v in model.cam_intrinsic[cam_id])
        fx = focal_x / sensor[0] * width_px
        fy = focal_y / sensor[1] * height_px
        cx = (width_px - 1) / 2.0 - pp_x / sensor[0] * width_px
        cy = (height_px - 1) / 2.0 - pp_y / sensor[1] * height_px
    else:
        fy = height_px / 2.0 / math.tan(math.radians(float(model.cam_fovy[cam_id])) / 2.0)
        fx, cx, cy = fy, (width_px - 1) / 2.0, (height_px - 1) / 2.0
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
