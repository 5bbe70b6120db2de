"""Render one object's views and write its dataset folder atomically.

Folder layout (``DATA/objects/<id>/``)::

    rgb_<view>.png      # (h, w, 3) uint8: the view's crop of the (H, W) frame, which is
                        # white outside it
    depth_<view>.png    # (h, w) uint16 planar depth in millimetres, 0 = no measurement
    mask_<view>.png     # (h, w) 1-bit, 1 on object pixels
    depth_m.npy         # (N,) float32 planar depth in metres at full precision: for each
                        # view, the depth PNG's nonzero pixels in row-major order
    cameras.json        # K, image size (H, W) and per view: T_obj_cam (OpenCV axes, the
                        # pose rendered, jitter included), the nominal view's angles, the
                        # distance_m rendered, crop_top_left_px (where the crop lies in the
                        # frame) and depth_values (the [start, stop) of the view's run in
                        # depth_m.npy); with randomisation, the draws (randomize.py): the
                        # object's under "randomization", each view's under its own
    surface_points.npy  # (N, 3) float32 points uniform on the object's surface, object frame
    object.json         # the ObjectAsset record the views were rendered from
    meta.json           # format version, fingerprint of options + object and every file's
                        # CRC-32: written last, so a matching meta.json means "complete"

The folder is built in a scratch directory and renamed into place, so a killed run never
leaves a half-written object visible. Everything depends only on the object, the options and
the seed, so any worker (process, Ray task) writes the same bytes.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from masslift.assets.object_asset import ObjectAsset
from masslift.datagen.encode import encode_npy, encode_view
from masslift.datagen.noise import NOISE_MODELS, KinectNoiseConfig, noisy_frame
from masslift.datagen.randomize import (
    RandomizeConfig,
    ViewDraw,
    apply_lights,
    apply_materials,
    draw_materials,
    draw_view,
    jitter_pose,
)
from masslift.datagen.scene import (
    CAMERA_NAME,
    PROBE_DIMS_M,
    SCENE_MODES,
    ObjectScene,
    build_scene,
    object_origin_m,
    probe_scene,
    scene_table_top_z_m,
)
from masslift.datagen.views import (
    DISTANCE_MODES,
    TABLE_AZIMUTHS_DEG,
    VIEW_SETS,
    View,
    check_clip_range,
    object_views,
    tabletop_views,
)
from masslift.fileio import atomic_directory, derive_seed, sha256_bytes, sha256_file
from masslift.sensor.camera import KinectCamera, RGBDFrame, RGBDRenderer
from masslift.sensor.geometry import invert_pose

# Bumped whenever the bytes of an object folder change: meta.json records it, so a folder
# of another format counts as unfinished and is rendered again. Format 8: randomisation and
# Kinect noise on by default, their draws in cameras.json.
FORMAT_VERSION = 8
META_JSON = "meta.json"
CAMERAS_JSON = "cameras.json"
DEPTH_NPY = "depth_m.npy"
SURFACE_NPY = "surface_points.npy"
OBJECT_JSON = "object.json"
VIEW_KINDS = ("rgb", "depth", "mask")


def view_png(kind: str, view: str) -> str:
    """File name of a view's ``kind`` PNG inside its object folder (``rgb_top.png``)."""
    return f"{kind}_{view}.png"


@dataclass(frozen=True)
class DatagenConfig:
    """Options that determine the bytes of a dataset (everything else is scheduling)."""

    view_set: str = "paper"  # 8 turntable + 6 canonical views
    distance_mode: str = "bbox_diag"  # the paper; "max_dim" is the published code's choice
    distance_factor: float = 2.1
    scene: str = "object"  # or "tabletop" (robot-mounted views of the object on the table)
    # The tabletop views' turns of the object (views.py): the full circle the envs draw from.
    table_azimuths_deg: tuple[float, ...] = TABLE_AZIMUTHS_DEG
    # A real Kinect's depth for training sets; "none" is the paper's clean depth.
    noise: str = "kinect_v1"
    noise_config: KinectNoiseConfig = field(default_factory=KinectNoiseConfig)
    # Lights, colours and camera pose drawn per object and view; None: the fixed key and fill
    # lights, the objects' own colours and the nominal poses.
    randomize: RandomizeConfig | None = field(default_factory=RandomizeConfig)
    camera: KinectCamera = field(default_factory=KinectCamera)
    seed: int = 0
    surface_points: int = 2048
    test_fraction: float = 0.1

    def __post_init__(self) -> None:
        choices = {
            "view_set": VIEW_SETS,
            "distance_mode": DISTANCE_MODES,
            "scene": SCENE_MODES,
            "noise": NOISE_MODELS,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} {getattr(self, name)!r} not in {allowed}")
        turns = self.table_azimuths_deg
        if not turns or len(set(turns)) != len(turns):
            raise ValueError(f"table_azimuths_deg must be non-empty and distinct: {turns}")
        if not self.distance_factor > 0:
            raise ValueError(f"distance_factor must be positive, got {self.distance_factor}")
        if not 0 <= self.test_fraction < 1:
            raise ValueError(f"test_fraction must lie in [0, 1), got {self.test_fraction}")
        if self.surface_points < 1:
            raise ValueError(f"surface_points must be >= 1, got {self.surface_points}")

    def to_json_dict(self) -> dict:
        # Through JSON: tuples become lists, as dataset.json reads back. The turns are left out
        # where they do not apply (object views), so that they never change those bytes' key.
        d = {"format_version": FORMAT_VERSION, **asdict(self)}
        if self.scene != "tabletop":
            d.pop("table_azimuths_deg")
        return json.loads(json.dumps(d))

    def fingerprint(self) -> str:
        # test_fraction only affects the split, which is rebuilt at the end of every run.
        d = self.to_json_dict()
        d.pop("test_fraction")
        return sha256_bytes(json.dumps(d, sort_keys=True).encode())


def sample_surface(scene: ObjectScene, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) float32 points uniform over the area of the object's visual meshes, object frame.

    The triangles come from the compiled model: MuJoCo re-centres mesh vertices, and the geom
    poses undo that.
    """
    model, data, geoms = scene.model, scene.data, scene.object_geoms
    if len(geoms) == 0:
        raise ValueError("the scene has no visual geoms of the object")
    not_mesh = geoms[model.geom_type[geoms] != int(mujoco.mjtGeom.mjGEOM_MESH)]
    if len(not_mesh):
        raise ValueError(f"{model.geom(int(not_mesh[0])).name}: visual geom is not a mesh")
    # The geoms' poses in the object frame: T_obj_world @ T_world_geom.
    T_obj_world = invert_pose(scene.T_world_obj)
    R, t = T_obj_world[:3, :3], T_obj_world[:3, 3]
    triangles = []
    for geom in geoms:
        mesh = model.geom_dataid[geom]
        face0, n_faces = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        faces = model.mesh_face[face0 : face0 + n_faces] + model.mesh_vertadr[mesh]  # (F, 3)
        corners = model.mesh_vert[faces].astype(np.float64)  # (F, 3, 3), the geom's frame
        rotation = R @ data.geom_xmat[geom].reshape(3, 3)
        triangles.append(corners @ rotation.T + (R @ data.geom_xpos[geom] + t))
    points, area_m2 = sample_triangles(np.concatenate(triangles), n, rng)
    if not area_m2 > 0:
        raise ValueError("the object's visual meshes have no surface area")
    return points


def sample_triangles(
    triangles: np.ndarray, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    """(n, 3) float32 points uniform over the area of (F, 3, 3) ``triangles``, and that area
    (zeros and 0 when there is none). A face is picked with probability proportional to its
    area, then a point in it (Osada et al. 2002: s = sqrt(r1), p = (1 - s) a + s (1 - r2) b +
    s r2 c), from one ``rng.random((3, n))`` draw."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]  # (F, 3) each
    double_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)  # (F,)
    cdf = np.cumsum(double_area)
    total = float(cdf[-1]) if len(cdf) else 0.0
    if not total > 0:
        return np.zeros((n, 3), np.float32), 0.0
    u, r1, r2 = rng.random((3, n))
    # side="right": the first face whose cumulative area exceeds u * total, never one without
    # area; the clip catches u * total rounding up to the last entry.
    face = np.minimum(np.searchsorted(cdf, u * total, side="right"), len(cdf) - 1)
    s, r2 = np.sqrt(r1)[:, None], r2[:, None]
    points = (1 - s) * a[face] + s * (1 - r2) * b[face] + s * r2 * c[face]
    return points.astype(np.float32), 0.5 * total


def asset_digest(asset: ObjectAsset) -> str:
    """SHA-256 over every file of the object's folder but hidden ones: editing a mesh or
    texture shows too."""
    root = asset.folder
    lines = []
    for path in root.rglob("*"):
        rel = path.relative_to(root)
        if path.is_file() and not any(part.startswith(".") for part in rel.parts):
            lines.append(f"{rel.as_posix()} {sha256_file(path)}")
    return sha256_bytes("\n".join(sorted(lines)).encode())


def object_fingerprint(asset: ObjectAsset, config: DatagenConfig) -> dict:
    """What a finished object folder must have been made from (stored in its meta.json)."""
    return {
        "format_version": FORMAT_VERSION,
        "config_fingerprint": config.fingerprint(),
        "asset_sha256": asset_digest(asset),
    }


def file_check(data: bytes) -> str:
    """What meta.json records of a file: its CRC-32, a check against truncation and damage (a
    power cut before the page cache reached the disk), not against tampering."""
    return f"crc32:{zlib.crc32(data):08x}"


def is_complete(folder: Path, asset: ObjectAsset, config: DatagenConfig) -> bool:
    """True if ``folder`` holds a finished object made from ``asset`` with ``config``: every
    file matches its check in meta.json (a truncated or edited file: unfinished)."""
    try:
        meta = json.loads((folder / META_JSON).read_text())
    except (OSError, ValueError):
        return False
    if any(meta.get(k) != v for k, v in object_fingerprint(asset, config).items()):
        return False
    files = meta.get("files")
    if not isinstance(files, dict) or not files:
        return False
    try:
        return all(file_check((folder / name).read_bytes()) == c for name, c in files.items())
    except OSError:
        return False


def _json_bytes(obj) -> bytes:
    # Sorted keys and shortest round-trip floats: the same object gives the same bytes.
    return (json.dumps(obj, sort_keys=True) + "\n").encode()


def _write_file(path: Path, data: bytes) -> None:
    # No fsync in the scratch folder: its rename publishes the files, and meta.json's checks
    # catch anything a crash damaged.
    with open(path, "xb") as f:
        f.write(data)


def render_object(
    asset: ObjectAsset, out_folder: Path, config: DatagenConfig, renderer_pool: RendererPool
) -> int:
    """Render all views of ``asset`` and write ``out_folder`` atomically (see module docs);
    returns the number of views."""
    views, draws = _planned_views(asset, config)
    check_clip_range(asset.dims_m, views, config.camera, str(asset.folder))
    slots = 0 if config.randomize is None else config.randomize.light_slots
    scene = build_scene(asset, config.camera, config.scene, slots)
    rng = np.random.default_rng(derive_seed(config.seed, asset.id, "surface"))
    try:
        files = {SURFACE_NPY: encode_npy(sample_surface(scene, config.surface_points, rng))}
    except ValueError as e:
        raise ValueError(f"{asset.folder}: {e}") from None
    object_draw = _randomize_materials(scene, asset.id, config)  # before the renderer takes it
    frames = _render(renderer_pool, scene, views, config, draws)
    T_obj_world = invert_pose(scene.T_world_obj)
    depth_values, n_values, camera_views = [], 0, {}
    for i, (view, frame) in enumerate(zip(views, frames, strict=True)):
        if not frame.crop_mask.any():
            raise RuntimeError(f"{asset.folder}: the object is not visible in view {view.name!r}")
        if config.noise == "kinect_v1":
            seed = derive_seed(config.seed, asset.id, view.name, "noise")
            frame = noisy_frame(frame, np.random.default_rng(seed), config.noise_config,
                                object_only=config.scene == "object")  # fmt: skip
        values = _encode_view(frame, view.name, files)  # (N,) float32
        camera_views[view.name] = {
            "T_obj_cam": (T_obj_world @ frame.T_world_cam).tolist(),
            "azimuth_deg": view.azimuth_deg,
            "elevation_deg": view.elevation_deg,
            "distance_m": view.distance_m,
            "depth_values": [n_values, n_values + len(values)],
            "crop_top_left_px": [frame.roi[0].start, frame.roi[1].start],
        }
        if draws is not None:
            camera_views[view.name]["randomization"] = draws[i].to_json()
        depth_values.append(values)
        n_values += len(values)
    files[DEPTH_NPY] = encode_npy(np.concatenate(depth_values))
    files[CAMERAS_JSON] = _json_bytes(
        {
            "K": config.camera.K.tolist(),
            "width_px": config.camera.width_px,
            "height_px": config.camera.height_px,
            "scene": config.scene,
            "noise": config.noise,
            "T_world_obj": scene.T_world_obj.tolist(),
            "views": camera_views,
            **object_draw,
        }
    )
    files[OBJECT_JSON] = (asset.folder / OBJECT_JSON).read_bytes()
    meta = {
        **object_fingerprint(asset, config),
        "views": [v.name for v in views],
        "files": {name: file_check(data) for name, data in sorted(files.items())},
    }
    with atomic_directory(out_folder) as tmp:
        for name, data in files.items():
            _write_file(tmp / name, data)
        _write_file(tmp / META_JSON, _json_bytes(meta))  # last: it marks the folder complete
    return len(views)


def _planned_views(
    asset: ObjectAsset, config: DatagenConfig
) -> tuple[tuple[View, ...], list[ViewDraw] | None]:
    """The views to render and their randomisation draws (None without randomisation). A
    jittered view's ``distance_m`` is its camera's distance to the object's origin as rendered,
    which the clip-range check needs."""
    top_z = scene_table_top_z_m(config.scene, config.camera)
    views = _scene_views(top_z, asset.dims_m, config)
    if config.randomize is None:
        return views, None
    draws = [draw_view(config.randomize, config.seed, asset.id, v.name) for v in views]
    origin_m = object_origin_m(top_z, asset.dims_m[2])
    jittered = []
    for view, draw in zip(views, draws, strict=True):
        T = jitter_pose(view.T_ref_cam, draw)
        distance_m = float(np.linalg.norm(T[:3, 3] - origin_m))
        jittered.append(replace(view, T_ref_cam=T, distance_m=distance_m))
    return tuple(jittered), draws


def _randomize_materials(scene: ObjectScene, object_id: str, config: DatagenConfig) -> dict:
    """Jitter the object's colours and textures in ``scene`` (with randomisation); returns what
    cameras.json records of it. Before the renderer takes the model: it uploads textures then."""
    if config.randomize is None:
        return {}
    materials = draw_materials(config.randomize, config.seed, object_id, scene)
    apply_materials(scene, materials)
    return {"randomization": {"materials": {k: asdict(v) for k, v in materials.items()}}}


def _encode_view(frame: RGBDFrame, name: str, files: dict[str, bytes]) -> np.ndarray:
    """Add the view's three PNGs (its crop) to ``files``; returns its float depth values (N,)."""
    *pngs, values = encode_view(
        frame.crop_rgb, frame.crop_depth_m, frame.crop_mask, what=f"view {name!r}"
    )
    for kind, png in zip(VIEW_KINDS, pngs, strict=True):  # rgb, depth, mask
        files[view_png(kind, name)] = png
    return values  # row-major, as the reader scatters them back


def warm_up(pool: RendererPool, config: DatagenConfig) -> None:
    """Render and encode one view of :func:`probe_scene` with ``pool``'s renderer, so that GL
    start-up is not in the first object's time. Best effort: if rendering cannot work here,
    every object records why (a failing worker initializer would look like dead workers)."""
    try:
        scene = probe_scene(config.camera, config.scene)
        view = _scene_views(scene.table_top_z_m, PROBE_DIMS_M, config)[0]
        (frame,) = _render(pool, scene, [view], config)
        _encode_view(frame, view.name, {})
    except Exception:
        pool.close()


def _scene_views(table_top_z_m: float | None, dims_m, config: DatagenConfig) -> tuple[View, ...]:
    # The tabletop scene's views look at an object standing on the table at that height.
    if config.scene == "tabletop":
        if table_top_z_m is None:
            raise ValueError("tabletop views need the table top's height")
        return tabletop_views(table_top_z_m, dims_m[2], config.table_azimuths_deg)
    options = (config.view_set, config.distance_mode, config.distance_factor)
    return object_views(dims_m, *options, znear_m=config.camera.znear_m)


def _render(
    pool: RendererPool,
    scene: ObjectScene,
    views,
    config: DatagenConfig,
    draws: list[ViewDraw] | None = None,
) -> list:
    """The RGBDFrames of ``views`` (object views: world = object frame) by ``pool``'s renderer,
    each view under its ``draws`` lights when given."""
    # Alone in its scene every geom is the object's; on the table a segmentation pass is needed.
    mask_geoms = scene.object_geoms if config.scene == "tabletop" else None
    renderer = pool.get(scene.model, config.camera)
    if draws is None:
        poses = [view.T_ref_cam for view in views]
        return renderer.render_views(scene.data, CAMERA_NAME, poses, mask_geoms=mask_geoms)
    frames = []
    for view, draw in zip(views, draws, strict=True):
        apply_lights(scene, draw)
        pose = [view.T_ref_cam]
        frames += renderer.render_views(scene.data, CAMERA_NAME, pose, mask_geoms=mask_geoms)
    return frames


class RendererPool:
    """One renderer (one GL context) per process, re-targeted to each object's model."""

    _renderer: RGBDRenderer | None = None

    def get(self, model, camera: KinectCamera) -> RGBDRenderer:
        if self._renderer is None or self._renderer.camera != camera:
            self.close()
            self._renderer = RGBDRenderer(model, camera)
        else:
            self._renderer.set_model(model)  # uploads its meshes and textures
        return self._renderer

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
