"""Camera viewpoints of the dataset: the paper's 14 object views and the robot's table views.

Object views are expressed in the object frame (+Z up, front towards -Y, origin at the
bounding-box centre; see assets/object_asset.py):
- ``turntable_000`` ... ``turntable_315``: 30 deg elevation, azimuth every 45 deg, azimuth 0
  in front of the object (camera on the -Y side), increasing counter-clockwise seen from above;
- ``top``, ``bottom``, ``front`` (camera at -Y), ``back`` (+Y), ``left`` (-X), ``right`` (+X).
The camera distance is ``distance_factor`` times the bounding-box diagonal (the paper) or times
the largest dimension (the paper's published code), always measured to the object's origin.
Objects so small that this would put them nearer than the camera's near clip plane (diagonal
under ~6 cm with the defaults) are viewed from ``znear + radius + 2 cm`` instead; the distance
used is recorded with every view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from masslift.datagen.scene import object_origin_m
from masslift.sensor.camera import KinectCamera
from masslift.sensor.geometry import kinect_rig_pose, look_at

VIEW_SETS = ("paper", "turntable", "canonical")
DISTANCE_MODES = ("bbox_diag", "max_dim")
TURNTABLE_ELEVATION_DEG = 30.0
# The object's turn in the tabletop views: the full circle in 72 deg steps, because the lift
# envs draw the object's yaw from the full turn (LiftConfig.object_yaw_range_rad): turns kept
# within +-30 deg leave most sides of an object unseen in training, and a wrench seen end-on
# in the env is then badly under-estimated (benchmarks/RESULTS.md). TABLE_AZIMUTHS_V1_DEG are
# those +-30 deg turns, which the mass protocols render.
TABLE_AZIMUTHS_DEG = (-144.0, -72.0, 0.0, 72.0, 144.0)
TABLE_AZIMUTHS_V1_DEG = (-30.0, -15.0, 0.0, 15.0, 30.0)
NEAR_MARGIN_M = 0.02  # clearance between the near clip plane and a tiny object's bounding sphere
# Canonical directions from the object to the camera, and the world direction shown as "up".
_CANONICAL = {
    "top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "bottom": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "front": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "back": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
}


@dataclass(frozen=True)
class View:
    """A named camera pose: ``T_ref_cam`` (4, 4) camera-to-reference, OpenCV axes."""

    name: str
    T_ref_cam: np.ndarray
    azimuth_deg: float
    elevation_deg: float
    distance_m: float


def unit_direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """(3,) unit vector from the object towards ``azimuth_deg``, ``elevation_deg`` (the views'
    convention above; lights use it too)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)])


def camera_distance_m(
    dims_m, distance_mode: str = "bbox_diag", distance_factor: float = 2.1
) -> float:
    dims = np.asarray(dims_m, dtype=float)
    if distance_mode == "bbox_diag":
        return float(distance_factor * np.linalg.norm(dims))
    if distance_mode == "max_dim":
        return float(distance_factor * dims.max())
    raise ValueError(f"distance_mode {distance_mode!r} not in {DISTANCE_MODES}")


def object_views(
    dims_m,
    view_set: str = "paper",
    distance_mode: str = "bbox_diag",
    distance_factor: float = 2.1,
    znear_m: float = 0.0,
) -> tuple[View, ...]:
    """The views of ``view_set`` (paper = 8 turntable + 6 canonical) around an object.

    With ``znear_m`` > 0, tiny objects are moved back to stay beyond the near clip plane.
    """
    if view_set not in VIEW_SETS:
        raise ValueError(f"view set {view_set!r} not in {VIEW_SETS}")
    distance = camera_distance_m(dims_m, distance_mode, distance_factor)
    if znear_m > 0:
        radius = 0.5 * float(np.linalg.norm(dims_m))
        distance = max(distance, znear_m + radius + NEAR_MARGIN_M)
    views = []
    if view_set in ("paper", "turntable"):
        elevation = TURNTABLE_ELEVATION_DEG
        for azimuth in range(0, 360, 45):
            T = _pose_at(unit_direction(azimuth, elevation), (0.0, 0.0, 1.0), distance)
            views.append(View(f"turntable_{azimuth:03d}", T, float(azimuth), elevation, distance))
    if view_set in ("paper", "canonical"):
        for name, (direction, up) in _CANONICAL.items():
            d = np.asarray(direction)
            elevation = math.degrees(math.asin(d[2]))
            azimuth_deg = math.degrees(math.atan2(d[0], -d[1])) % 360 if abs(d[2]) < 1 else 0.0
            views.append(View(name, _pose_at(d, up, distance), azimuth_deg, elevation, distance))
    return tuple(views)


def _pose_at(direction: np.ndarray, up, distance_m: float) -> np.ndarray:
    """(4, 4) pose of a camera at ``distance_m`` along unit ``direction``, facing the origin."""
    T = look_at(direction, (0.0, 0.0, 0.0), up)
    T[:3, 3] *= distance_m  # scaled after: every object's views share the exact orientations
    return T


def check_clip_range(dims_m, views: tuple[View, ...], camera: KinectCamera, what: str) -> None:
    """Raise ValueError if part of the object's bounding sphere could leave the clip range."""
    radius = 0.5 * float(np.linalg.norm(dims_m))
    for view in views:
        near, far = view.distance_m - radius, view.distance_m + radius
        if near < camera.znear_m or far > camera.zfar_m:
            raise ValueError(
                f"{what}: view {view.name!r} at {view.distance_m:.3f} m sees the object between "
                f"{near:.3f} and {far:.3f} m, outside the camera clip range [{camera.znear_m}, "
                f"{camera.zfar_m}] m (bounding-box diagonal {2 * radius:.3f} m)"
            )


def tabletop_views(
    table_top_z_m: float,
    object_height_m: float,
    azimuths_deg: tuple[float, ...] = TABLE_AZIMUTHS_DEG,
) -> tuple[View, ...]:
    """The robot's own Kinect (:func:`kinect_rig_pose`, world frame) seeing an object that stands
    at the table centre turned by each of ``azimuths_deg``: the rig pose rotated about the
    table's vertical axis through the object, so that the estimator is trained on the camera the
    robot uses. Distance and elevation are the rig's, to the object's centre."""
    rig = kinect_rig_pose()
    target = object_origin_m(table_top_z_m, object_height_m)
    offset = rig[:3, 3] - target
    distance = float(np.linalg.norm(offset))
    elevation = math.degrees(math.asin(offset[2] / distance))
    views = []
    for azimuth in azimuths_deg:
        c, s = math.cos(math.radians(azimuth)), math.sin(math.radians(azimuth))
        turn = np.eye(4)
        turn[:2, :2] = ((c, -s), (s, c))
        name = f"table_{'m' if azimuth < 0 else 'p'}{abs(azimuth):03.0f}"
        views.append(View(name, turn @ rig, float(azimuth), elevation, distance))
    return tuple(views)
