"""MuJoCo scenes for rendering one object: alone at the origin, or standing on the table.

Both scenes have the Kinect camera ``"kinect"`` (posed per view by the renderer), two
directional lights without shadows and no headlight. In the ``object`` scene the world frame
is the object frame; in the ``tabletop`` scene the object's origin stands at
``dims_m[2] / 2`` above the table top of ``assets/scene/table.xml``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

import masslift.assets
from masslift.assets.object_asset import ObjectAsset
from masslift.assets.object_spec import VISUAL_GROUP, load_object_spec
from masslift.sensor.camera import KinectCamera

SCENE_MODES = ("object", "tabletop")
CAMERA_NAME = "kinect"
OBJECT_PREFIX = "obj/"
PROBE_DIMS_M = (0.1, 0.08, 0.1)  # probe_scene: its box stands on the table, a sphere on top
TABLE_XML = Path(masslift.assets.__file__).parent / "scene" / "table.xml"
# (direction the light travels, diffuse, specular): a key light from the front above and a
# weaker fill from behind below, so that the bottom view is not black; low specular as in
# the paper's renderer.
_LIGHTS = (((0.35, 0.55, -0.76), 0.8, 0.1), ((-0.4, -0.45, 0.8), 0.4, 0.05))
_AMBIENT = 0.3


@dataclass(frozen=True)
class ObjectScene:
    """A compiled scene, its data at the initial pose, and where the object is."""

    model: mujoco.MjModel
    data: mujoco.MjData
    T_world_obj: np.ndarray  # (4, 4) object frame in the world
    object_geoms: np.ndarray  # (G,) ids of the object's visual geoms
    table_top_z_m: float | None  # None in the object scene


@functools.lru_cache(maxsize=8)
def _base_scene(mode: str, camera: KinectCamera) -> tuple[mujoco.MjSpec, float | None]:
    """The ``mode`` scene without the object (lights, camera, the table), and the height of the
    table top (its site ``table_surface``); copied for every object, never edited."""
    if mode not in SCENE_MODES:
        raise ValueError(f"scene mode {mode!r} not in {SCENE_MODES}")
    spec, top_z = mujoco.MjSpec(), None
    if mode == "tabletop":
        if not TABLE_XML.exists():
            raise FileNotFoundError(f"{TABLE_XML}: table scene not found")
        spec = mujoco.MjSpec.from_file(str(TABLE_XML))
        model = spec.compile()  # leaves the spec as it was
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        top_z = float(data.site("table_surface").xpos[2])
    spec.modelname = f"datagen_{mode}"
    spec.compiler.usethread = False  # a worker is meant to use one core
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
    camera.add_to_spec(spec, CAMERA_NAME)
    return spec, top_z


def scene_table_top_z_m(mode: str, camera: KinectCamera | None = None) -> float | None:
    """The table top's height in the ``mode`` scene (None without a table), before any object
    is added: what the scene's :attr:`ObjectScene.table_top_z_m` will be."""
    return _base_scene(mode, camera or KinectCamera())[1]


def build_scene(
    asset: ObjectAsset, camera: KinectCamera | None = None, mode: str = "object"
) -> ObjectScene:
    """Compile the ``mode`` scene for ``asset`` (visual geoms only); errors name its folder."""
    base, top_z = _base_scene(mode, camera or KinectCamera())
    try:
        child = load_object_spec(asset, visual_only=True)  # nothing collides in a render scene
    except ValueError as e:
        raise ValueError(f"{asset.folder}: cannot read {asset.mjcf}: {e}") from None
    spec = base.copy()
    origin = np.array([0.0, 0.0, 0.0 if top_z is None else top_z + asset.dims_m[2] / 2.0])
    frame = spec.worldbody.add_frame(pos=origin.tolist())
    try:
        frame.attach_body(child.body("object"), OBJECT_PREFIX, "")
    except ValueError as e:
        raise ValueError(f"{asset.folder}: scene does not compile: {e}") from None
    return _compiled(spec, origin, top_z, str(asset.folder))


def _compiled(spec: mujoco.MjSpec, origin: np.ndarray, top_z: float | None, where: str):
    """The :class:`ObjectScene` of a scene spec whose object body sits at ``origin``."""
    try:
        model = spec.compile()
    except ValueError as e:
        raise ValueError(f"{where}: scene does not compile: {e}") from None
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body_id = model.body(f"{OBJECT_PREFIX}object").id
    on_object = (model.geom_bodyid == body_id) & (model.geom_group == VISUAL_GROUP)
    T = np.eye(4)
    T[:3, 3] = origin
    return ObjectScene(model, data, T, np.flatnonzero(on_object), top_z)


def probe_scene(camera: KinectCamera | None = None, mode: str = "object") -> ObjectScene:
    """The ``mode`` scene with a textured box and a plain sphere as "the object", which a worker
    renders before its first object so that GL start-up is not counted in that object's time."""
    base, top_z = _base_scene(mode, camera or KinectCamera())
    spec = base.copy()
    spec.add_texture(
        name="probe", type=mujoco.mjtTexture.mjTEXTURE_2D, width=32, height=32,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.8, 0.2, 0.2], rgb2=[0.2, 0.2, 0.8],
    )  # fmt: skip
    material = spec.add_material(name="probe", specular=0.1)
    material.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = "probe"
    origin = np.array([0.0, 0.0, 0.0 if top_z is None else top_z + PROBE_DIMS_M[2] / 2.0])
    body = spec.worldbody.add_body(name=f"{OBJECT_PREFIX}object", pos=origin.tolist())
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.04, 0.05], material="probe",
                  group=VISUAL_GROUP)  # fmt: skip
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03], pos=[0, 0, 0.06],
                  rgba=[0.3, 0.6, 0.3, 1], group=VISUAL_GROUP)  # fmt: skip
    return _compiled(spec, origin, top_z, "the probe scene")
