"""MuJoCo scenes for rendering one object: alone at the origin, or standing on the table.

Both scenes have the Kinect camera ``"kinect"`` (posed per view by the renderer), directional
lights without shadows and no headlight: the fixed key and fill pair, or ``light_slots``
lights that domain randomisation sets per view (datagen/randomize.py). In the ``object``
scene the world frame is the object frame; in the ``tabletop`` scene the object's origin
stands at ``dims_m[2] / 2`` above the table top of ``assets/scene/table.xml``.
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
RANDOM_LIGHT_PREFIX = "random_light_"


@dataclass(frozen=True)
class ObjectScene:
    """A compiled scene, its data at the initial pose, and where the object is."""

    model: mujoco.MjModel
    data: mujoco.MjData
    T_world_obj: np.ndarray  # (4, 4) object frame in the world
    object_geoms: np.ndarray  # (G,) ids of the object's visual geoms
    table_top_z_m: float | None  # None in the object scene
    light_slots: np.ndarray  # (L,) ids of the lights randomisation sets; empty: fixed lights


def object_origin_m(table_top_z_m: float | None, object_height_m: float) -> np.ndarray:
    """(3,) where the object's origin is in the world: the origin without a table, else
    standing at the table centre."""
    z = 0.0 if table_top_z_m is None else table_top_z_m + object_height_m / 2.0
    return np.array([0.0, 0.0, z])


@functools.lru_cache(maxsize=8)
def _base_scene(
    mode: str, camera: KinectCamera, light_slots: int = 0
) -> tuple[mujoco.MjSpec, float | None]:
    """The ``mode`` scene without the object (lights, camera, the table), and the height of the
    table top (its site ``table_surface``); copied for every object, never edited. With
    ``light_slots`` > 0 the lights are that many inactive slots instead of the fixed pair."""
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
    if light_slots:
        _add_light_slots(spec, light_slots)
    else:
        _add_fixed_lights(spec)
    camera.add_to_spec(spec, CAMERA_NAME)
    return spec, top_z


def _add_fixed_lights(spec: mujoco.MjSpec) -> None:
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


def _add_light_slots(spec: mujoco.MjSpec, n: int) -> None:
    # Off and black until a view's draw sets them (randomize.apply_lights).
    for i in range(n):
        spec.worldbody.add_light(
            name=f"{RANDOM_LIGHT_PREFIX}{i}",
            type=int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL),
            pos=[0.0, 0.0, 3.0],
            dir=[0.0, 0.0, -1.0],
            castshadow=0,
            active=0,
            diffuse=[0.0] * 3,
            specular=[0.0] * 3,
            ambient=[0.0] * 3,
        )


def scene_table_top_z_m(mode: str, camera: KinectCamera | None = None) -> float | None:
    """The table top's height in the ``mode`` scene (None without a table), before any object
    is added: what the scene's :attr:`ObjectScene.table_top_z_m` will be."""
    return _base_scene(mode, camera or KinectCamera())[1]


def build_scene(
    asset: ObjectAsset,
    camera: KinectCamera | None = None,
    mode: str = "object",
    light_slots: int = 0,
) -> ObjectScene:
    """Compile the ``mode`` scene for ``asset`` (visual geoms only); errors name its folder.
    ``light_slots`` > 0: that many lights for randomisation instead of the fixed pair."""
    base, top_z = _base_scene(mode, camera or KinectCamera(), light_slots)
    try:
        child = load_object_spec(asset, visual_only=True)  # nothing collides in a render scene
    except ValueError as e:
        raise ValueError(f"{asset.folder}: cannot read {asset.mjcf}: {e}") from None
    spec = base.copy()
    origin = object_origin_m(top_z, asset.dims_m[2])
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
    slots = [i for i in range(model.nlight) if model.light(i).name.startswith(RANDOM_LIGHT_PREFIX)]
    return ObjectScene(model, data, T, np.flatnonzero(on_object), top_z, np.array(slots, int))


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
    origin = object_origin_m(top_z, PROBE_DIMS_M[2])
    body = spec.worldbody.add_body(name=f"{OBJECT_PREFIX}object", pos=origin.tolist())
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.04, 0.05], material="probe",
                  group=VISUAL_GROUP)  # fmt: skip
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03], pos=[0, 0, 0.06],
                  rgba=[0.3, 0.6, 0.3, 1], group=VISUAL_GROUP)  # fmt: skip
    return _compiled(spec, origin, top_z, "the probe scene")
