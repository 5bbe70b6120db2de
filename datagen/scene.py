"""MuJoCo scenes for rendering one object: alone at the origin, or standing on the table.

Both scenes have the Kinect camera ``"kinect"`` (posed per view by the renderer), two
directional lights without shadows and no headlight. In the ``object`` scene the world frame
is the object frame; in the ``tabletop`` scene the object's origin stands at
``dims_m[2] / 2`` above the table top of ``assets/scene/table.xml``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

import masslift.assets
from masslift.assets.object_asset import ObjectAsset
from masslift.assets.writer import VISUAL_GROUP, load_object_spec
from masslift.datagen.camera import KinectCamera

SCENE_MODES = ("object", "tabletop")
CAMERA_NAME = "kinect"
OBJECT_PREFIX = "obj/"
TABLE_XML = Path(masslift.assets.__file__).parent / "scene" / "table.xml"
# (direction the light travels, diffuse, specular): a key light from the front above and a
# weaker fill from behind below, so that the bottom view is not black; low specular as in
# the paper's renderer.
_LIGHTS = (
    ((0.35, 0.55, -0.76), 0.8, 0.1),
    ((-0.4, -0.45, 0.8), 0.4, 0.05),
)
_AMBIENT = 0.3


@dataclass(frozen=True)
class ObjectScene:
    """A compiled scene, its data at the initial pose, and where the object is."""

    model: mujoco.MjModel
    data: mujoco.MjData
    T_world_obj: np.ndarray  # (4, 4) object frame in the world
    object_geoms: np.ndarray  # (G,) ids of the object's visual geoms
    table_top_z_m: float | None  # None in the object scene


def _add_lights(spec: mujoco.MjSpec) -> None:
    for i, (direction, diffuse, specular) in enumerate(_LIGHTS):
        d = np.asarray(direction) / np.linalg.norm(direction)
        spec.worldbody.add_light(
            name=f"light_{i}",
            type=int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL),
            pos=(-3.0 * d).tolist(),
            dir=d.tolist(),
            castshadow=0,
            diffuse=[diffuse] * 3,
            specular=[specular] * 3,
            ambient=[_AMBIENT / len(_LIGHTS)] * 3,
        )


def table_top_z_m(table: mujoco.MjSpec) -> float:
    """Height of the table top from the site ``table_surface`` (not hard-coded)."""
    model = table.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return float(data.site("table_surface").xpos[2])


def build_scene(
    asset: ObjectAsset, camera: KinectCamera | None = None, mode: str = "object"
) -> ObjectScene:
    """Compile the ``mode`` scene for ``asset`` (visual geoms only); errors name its folder."""
    if mode not in SCENE_MODES:
        raise ValueError(f"scene mode {mode!r} not in {SCENE_MODES}")
    camera = camera or KinectCamera()
    where = f"{asset.folder}"
    try:
        child = load_object_spec(asset, visual_only=True)  # nothing collides in a render scene
    except ValueError as e:
        raise ValueError(f"{where}: cannot read {asset.mjcf}: {e}") from None
    if mode == "tabletop":
        if not TABLE_XML.exists():
            raise FileNotFoundError(f"{TABLE_XML}: table scene not found")
        spec = mujoco.MjSpec.from_file(str(TABLE_XML))
        top_z = table_top_z_m(mujoco.MjSpec.from_file(str(TABLE_XML)))
        origin = np.array([0.0, 0.0, top_z + asset.dims_m[2] / 2.0])
    else:
        spec = mujoco.MjSpec()
        top_z = None
        origin = np.zeros(3)
    spec.modelname = f"datagen_{mode}"
    _add_lights(spec)
    camera.add_to_spec(spec, CAMERA_NAME)
    frame = spec.worldbody.add_frame(pos=origin.tolist())
    try:
        frame.attach_body(child.body("object"), OBJECT_PREFIX, "")
        model = spec.compile()
    except ValueError as e:
        raise ValueError(f"{where}: scene does not compile: {e}") from None
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body_id = model.body(f"{OBJECT_PREFIX}object").id
    geoms = np.flatnonzero(
        (model.geom_bodyid == body_id) & (model.geom_group == VISUAL_GROUP)
    ).astype(np.int64)
    T = np.eye(4)
    T[:3, 3] = origin
    return ObjectScene(model, data, T, geoms, top_z)
