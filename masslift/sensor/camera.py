"""The simulated Kinect: its intrinsics and a one-pass RGB-D renderer on MuJoCo.

Conventions (shared with the dataset contract):
- ``K`` is in the OpenCV convention: pixel ``(u, v)`` (column, row) has its centre at integer
  coordinates, so ``x = (u - cx) * d / fx`` back-projects the pixel centre. MuJoCo's pinhole
  puts the principal point at the geometric image centre ((W-1)/2 in pixel-centre coordinates);
  cameras made by :meth:`KinectCamera.add_to_spec` shift it by half a pixel so that the rendered
  images obey the Kinect's nominal ``cx = 320, cy = 240`` exactly.
- Camera poses are 4x4 ``T_world_cam`` (camera-to-world) with OpenCV camera axes (see
  geometry.py for the conversion to MuJoCo's).
- Depth is planar (distance to the camera plane, along the optical axis) in metres, 0 where the
  ray hits nothing within ``[znear_m, zfar_m]``; the RGB background is white.

MuJoCo's ``vis.map.znear/zfar`` are fractions of the model extent; the renderer sets them from
the wanted metres on the model it is given, because the defaults silently clip near objects.
Multisampling is switched off: MSAA resolves depth from one sub-sample, which shifts the depth
image by 1/8 pixel against K.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from masslift.sensor.geometry import (
    check_poses,
    model_camera_K,
    mujoco_to_pose,
    pose_to_mujoco,
    pose_to_mujoco_xmat,
)


@dataclass(frozen=True)
class KinectCamera:
    """Intrinsics and clip range of the simulated Kinect v1 (defaults: docs/paper_notes.md,
    "Simulated Kinect")."""

    width_px: int = 640
    height_px: int = 480
    fx_px: float = 588.0
    fy_px: float = 588.0
    cx_px: float = 320.0
    cy_px: float = 240.0
    znear_m: float = 0.1
    zfar_m: float = 10.0

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0:
                raise ValueError(f"KinectCamera.{name} must be a positive int, got {value!r}")
        for name in ("fx_px", "fy_px", "znear_m", "zfar_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"KinectCamera.{name} must be positive and finite, got {value!r}")
        if not (0 <= self.cx_px <= self.width_px and 0 <= self.cy_px <= self.height_px):
            raise ValueError(
                f"KinectCamera principal point ({self.cx_px}, {self.cy_px}) lies outside the "
                f"{self.width_px} x {self.height_px} image"
            )
        if self.zfar_m <= self.znear_m:
            raise ValueError(
                f"KinectCamera.zfar_m ({self.zfar_m}) must exceed znear_m ({self.znear_m})"
            )

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix (a fresh array)."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    @property
    def fovy_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.height_px / (2.0 * self.fy_px)))

    def add_to_spec(
        self,
        spec: mujoco.MjSpec,
        name: str,
        *,
        body: mujoco.MjsBody | None = None,
        T_parent_cam: np.ndarray | None = None,
    ) -> mujoco.MjsCamera:
        """Add a MuJoCo camera with these intrinsics to ``spec`` (on ``body``, default world).

        ``T_parent_cam`` (4, 4) is the camera pose in the parent body's frame, OpenCV axes.
        Also enlarges the offscreen buffer to the image size and turns multisampling off.
        """
        parent = spec.worldbody if body is None else body
        T = np.eye(4) if T_parent_cam is None else check_poses([T_parent_cam], "T_parent_cam")[0]
        pos, quat = pose_to_mujoco(T)
        cam = parent.add_camera(name=name, pos=pos, quat=quat)
        # Intrinsics in pixels need a sensor size to switch MuJoCo from fovy to the pinhole
        # model; its physical scale is arbitrary (1 um pixels) because only ratios are used.
        pitch_m = 1e-6
        cam.resolution = [self.width_px, self.height_px]
        cam.sensor_size = [self.width_px * pitch_m, self.height_px * pitch_m]
        cam.focal_pixel = [self.fx_px, self.fy_px]
        # Offsets from the image centre; signs measured against rendered depth (see tests).
        cam.principal_pixel = [
            (self.width_px - 1) / 2.0 - self.cx_px,
            (self.height_px - 1) / 2.0 - self.cy_px,
        ]
        g = spec.visual.global_
        g.offwidth = max(int(g.offwidth), self.width_px)
        g.offheight = max(int(g.offheight), self.height_px)
        spec.visual.quality.offsamples = 0
        return cam


@dataclass(frozen=True)
class RGBDFrame:
    """One rendered view, stored as its box ``roi``: outside it there is only background
    (white, depth 0, mask False). The full (H, W) images are made on first use."""

    crop_rgb: np.ndarray  # (h, w, 3) uint8
    crop_depth_m: np.ndarray  # (h, w) float32, planar, 0 = no surface
    crop_mask: np.ndarray  # (h, w) bool: pixels of the masked geoms (all geoms by default)
    # (rows, cols) with explicit bounds: the tight box around every pixel that is not
    # background (an empty box when nothing is in view). Datagen stores just it.
    roi: tuple[slice, slice]
    shape_hw: tuple[int, int]  # (H, W)
    K: np.ndarray  # (3, 3) float64
    T_world_cam: np.ndarray  # (4, 4) float64, camera-to-world, OpenCV axes

    @functools.cached_property
    def rgb(self) -> np.ndarray:  # (H, W, 3) uint8
        return self._full(self.crop_rgb, 255)

    @functools.cached_property
    def depth_m(self) -> np.ndarray:  # (H, W) float32
        return self._full(self.crop_depth_m, 0)

    @functools.cached_property
    def mask(self) -> np.ndarray:  # (H, W) bool
        return self._full(self.crop_mask, False)

    def _full(self, crop: np.ndarray, background) -> np.ndarray:
        image = np.full((*self.shape_hw, *crop.shape[2:]), background, dtype=crop.dtype)
        image[self.roi] = crop
        return image


_EMPTY_BOX = (slice(0, 0), slice(0, 0))
_CATMASK = int(mujoco.mjtCatBit.mjCAT_STATIC) | int(mujoco.mjtCatBit.mjCAT_DYNAMIC)
_GEOM_GROUPS = (0, 1, 2)  # the geom groups drawn: MjvOption's default
_UNBOUNDED_GEOMS = (int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_HFIELD))
_CORNER_SIGNS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def bounding_box(hit: np.ndarray) -> tuple[slice, slice]:
    """(rows, cols) of the smallest box holding every nonzero pixel of (h, w) ``hit``."""
    rows, cols = np.flatnonzero(hit.any(axis=1)), np.flatnonzero(hit.any(axis=0))
    if rows.size == 0:
        return _EMPTY_BOX
    return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)


def _crop_pixels(
    z: np.ndarray, colour: np.ndarray, cover: np.ndarray | None, a: np.float32, b: np.float32
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB on white (h, w, 3) uint8, planar depth (h, w) float32 and the mask (h, w) bool of
    pixels showing a geom, from read-back pixels in image row order.

    z (h, w) float32 is reversed-Z (0 at the far plane, where nothing is drawn): depth =
    1 / (z a + b), in float32, with ``a = 1/near - 1/far`` and ``b = 1/far`` (finite at z = 0).
    colour (h, w, 3) uint8 is the colour pass over black. cover (h, w) uint8, or None when
    nothing transparent is drawn, is 255 (1 - T) with T the transmittance of transparent geoms
    (which write no depth): adding 255 T puts them over white, and they are in the mask, with
    depth 0 (a Kinect sees through glass).
    """
    hit = z > 0
    depth_m = np.reciprocal(z * a + b) * hit
    if cover is None:
        return np.where(hit[..., None], colour, np.uint8(255)), depth_m, hit
    white = np.where(hit, 0, 255 - cover.astype(np.uint16))  # 255 T where nothing opaque
    rgb = np.minimum(colour + white[..., None], 255).astype(np.uint8)
    return rgb, depth_m, hit | (cover > 0)


def _geom_boxes(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray] | None:
    """Ids (G,) of the drawn geoms and their bounding boxes (G, 6) in their own frames (centre,
    half sizes); None if something drawn is not bounded by them (a plane, a height field,
    tendons, flexes or skins)."""
    if model.ntendon or model.nflex or model.nskin:
        return None
    ids = np.flatnonzero(np.isin(model.geom_group, _GEOM_GROUPS))
    if np.isin(model.geom_type[ids], _UNBOUNDED_GEOMS).any():
        return None
    return ids, model.geom_aabb[ids].copy()


def _projected_box(
    geom_boxes, geom_poses, T_world_cam: np.ndarray, K: np.ndarray, shape_hw
) -> tuple[slice, slice]:
    """A pixel box holding the image of every geom box (ids (G,), boxes (G, 6) from
    :func:`_geom_boxes`) posed by data's ``geom_xpos`` (ngeom, 3) and ``geom_xmat``
    (ngeom, 9), with a pixel of margin for the rasteriser's rounding. The whole frame when
    nothing bounds the drawing or a corner is not in front of the camera (no bounded image).
    """
    h, w = shape_hw
    if geom_boxes is None:
        return slice(0, h), slice(0, w)
    ids, aabb = geom_boxes
    if len(ids) == 0:
        return _EMPTY_BOX
    xpos, xmat = geom_poses[0][ids], geom_poses[1][ids].reshape(-1, 3, 3)
    local = aabb[:, None, :3] + _CORNER_SIGNS * aabb[:, None, 3:]  # (G, 8, 3)
    world = local @ xmat.transpose(0, 2, 1) + xpos[:, None]  # (G, 8, 3)
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    cam = (world.reshape(-1, 3) - t) @ R  # (8 G, 3): R^T (world - t)
    if not (cam[:, 2] > 1e-6).all():
        return slice(0, h), slice(0, w)
    u = K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2]
    v = K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]
    r0, r1 = max(0, math.floor(v.min()) - 1), min(h, math.floor(v.max()) + 2)
    c0, c1 = max(0, math.floor(u.min()) - 1), min(w, math.floor(u.max()) + 2)
    return (slice(r0, r1), slice(c0, c1)) if r0 < r1 and c0 < c1 else _EMPTY_BOX


class RGBDRenderer:
    """Offscreen RGB, planar depth and mask of a model camera from one ``mjr_render`` pass,
    plus one pass for a segmentation mask and one when transparent geoms are in view.

    Only the box the geoms' bounding boxes project to is read back (the whole frame when
    something drawn is unbounded, such as a floor plane): everything drawn lies inside it.
    Owns one GL context, reused across models with :meth:`set_model` (``mujoco.Renderer``
    makes one per model and reads back whole frames), and the MuJoCo render context of the
    current model. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, model: mujoco.MjModel, camera: KinectCamera | None = None) -> None:
        self.camera = camera or KinectCamera()
        self._gl = mujoco.GLContext(self.camera.width_px, self.camera.height_px)
        self._con: mujoco.MjrContext | None = None
        self._rect = mujoco.MjrRect(0, 0, self.camera.width_px, self.camera.height_px)
        self.option = mujoco.MjvOption()  # draws geom groups _GEOM_GROUPS
        self.option.sitegroup[:] = 0
        self._pert = mujoco.MjvPerturb()
        self._vcam = mujoco.MjvCamera()
        self._vcam.type = int(mujoco.mjtCamera.mjCAMERA_FIXED)
        self.set_model(model)

    def set_model(self, model: mujoco.MjModel) -> None:
        """Render ``model`` from now on: upload its meshes and textures (the GL context is kept)."""
        cam = self.camera
        extent = float(model.stat.extent)
        if not extent > 0:
            raise ValueError(f"model extent {extent} must be positive")
        if model.vis.global_.offwidth < cam.width_px or model.vis.global_.offheight < cam.height_px:
            raise ValueError(
                f"model offscreen buffer {model.vis.global_.offwidth} x "
                f"{model.vis.global_.offheight} is smaller than the {cam.width_px} x "
                f"{cam.height_px} image (add the camera with KinectCamera.add_to_spec)"
            )
        model.vis.map.znear = cam.znear_m / extent
        model.vis.map.zfar = cam.zfar_m / extent
        model.vis.quality.offsamples = 0
        # Shadows are off (below): without this MjrContext allocates an unused 4096^2 shadow map.
        model.vis.quality.shadowsize = 0
        model.vis.headlight.active = 0
        self.model = model
        self._geom_boxes = _geom_boxes(model)
        self._gl.make_current()
        if self._con is not None:
            self._con.free()
        self._con = mujoco.MjrContext(model, int(mujoco.mjtFontScale.mjFONTSCALE_100))
        mujoco.mjr_setBuffer(int(mujoco.mjtFramebuffer.mjFB_OFFSCREEN), self._con)
        # Reversed-Z float depth: 0 at the far plane, full float precision near the camera.
        self._con.readDepthMap = int(mujoco.mjtDepthMap.mjDEPTH_ZEROFAR)
        self._scene = mujoco.MjvScene(model, maxgeom=max(100, 2 * model.ngeom))
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_FOG"):
            self._scene.flags[int(getattr(mujoco.mjtRndFlag, flag))] = 0

    def render(
        self,
        data: mujoco.MjData,
        camera: str | int,
        *,
        T_world_cam: np.ndarray | None = None,
        mask_geoms: np.ndarray | None = None,
    ) -> RGBDFrame:
        """Render model camera ``camera`` at its pose in ``data`` (or at ``T_world_cam``).

        The model camera supplies the intrinsics (checked against ``self.camera``). With
        ``mask_geoms`` (geom ids), the mask is those geoms' pixels from a segmentation pass;
        otherwise it is every pixel showing a geom.
        """
        return self.render_views(data, camera, [T_world_cam], mask_geoms=mask_geoms)[0]

    def render_views(
        self,
        data: mujoco.MjData,
        camera: str | int,
        poses: list[np.ndarray | None],
        *,
        mask_geoms: np.ndarray | None = None,
    ) -> list[RGBDFrame]:
        """:meth:`render` at each of ``poses`` (``T_world_cam`` (4, 4), or None for the camera's
        pose in ``data``). Every pose is checked before the first render; ``data`` is left as
        it was."""
        cam_id, K = self._camera(camera)
        saved = (data.cam_xpos[cam_id].copy(), data.cam_xmat[cam_id].copy())
        own = mujoco_to_pose(*saved)
        T_all = check_poses([own if T is None else T for T in poses], "camera pose")  # (N, 4, 4)
        seg_ids = None if mask_geoms is None else np.asarray(mask_geoms, int)
        self._gl.make_current()
        self._vcam.fixedcamid = cam_id
        try:
            frames = []
            for T in T_all:
                data.cam_xpos[cam_id], data.cam_xmat[cam_id] = pose_to_mujoco_xmat(T)
                frames.append(self._render_one(data, T, K, seg_ids))
        finally:
            data.cam_xpos[cam_id], data.cam_xmat[cam_id] = saved
        return frames

    def _render_one(self, data, T_world_cam, K, seg_ids) -> RGBDFrame:
        """The frame of the camera as posed in ``data`` (its pose ``T_world_cam``)."""
        mujoco.mjv_updateScene(
            self.model, data, self.option, self._pert, self._vcam, _CATMASK, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._con)
        h, w = self.camera.height_px, self.camera.width_px
        geom_poses = (data.geom_xpos, data.geom_xmat)
        box = _projected_box(self._geom_boxes, geom_poses, T_world_cam, K, (h, w))
        (r0, r1), (c0, c1) = (box[0].start, box[0].stop), (box[1].start, box[1].stop)
        rect = mujoco.MjrRect(c0, h - r1, c1 - c0, r1 - r0)  # GL counts rows from the bottom
        colour, z = self._read(rect)  # (h', w', 3) uint8, (h', w') float32
        # The segmentation first: the transparency pass edits the scene's geoms.
        seg = None if seg_ids is None else self._segment(rect, seg_ids)
        cover = self._transparent_coverage(rect) if self._any_transparent() else None
        # The reversed-Z coefficients of the frustum MuJoCo used (see _crop_pixels); float32
        # keeps the buffer's ~1e-7 relative precision (0.1 um at 1 m).
        near, far = self._scene.camera[0].frustum_near, self._scene.camera[0].frustum_far
        a, b = np.float32(1.0 / near - 1.0 / far), np.float32(1.0 / far)
        rgb, depth_m, drawn = _crop_pixels(z, colour, cover, a, b)
        mask = drawn if seg is None else seg
        seen = drawn if seg is None else drawn | seg
        rows, cols = bounding_box(seen)  # in the box's coordinates
        roi = slice(r0 + rows.start, r0 + rows.stop), slice(c0 + cols.start, c0 + cols.stop)
        crop = (rgb[rows, cols], depth_m[rows, cols], mask[rows, cols])
        return RGBDFrame(*crop, roi, (h, w), K.copy(), T_world_cam)

    def _read(self, rect: mujoco.MjrRect) -> tuple[np.ndarray, np.ndarray]:
        """Colour (h, w, 3) uint8 and reversed-Z depth (h, w) float32 of ``rect``, in image row
        order (GL returns the bottom row first)."""
        rgb = np.empty((rect.height, rect.width, 3), dtype=np.uint8)
        z = np.empty((rect.height, rect.width), dtype=np.float32)
        mujoco.mjr_readPixels(rgb, z, rect, self._con)
        return rgb[::-1], z[::-1]

    def _extra_pass(self, rect: mujoco.MjrRect) -> np.ndarray:
        """Colour (h, w, 3) uint8 of ``rect`` after rendering the scene as it stands (no update)."""
        mujoco.mjr_render(self._rect, self._scene, self._con)
        return self._read(rect)[0]

    def _camera(self, camera: str | int) -> tuple[int, np.ndarray]:
        """The model camera's id and K (3, 3), checked against ``self.camera``."""
        cam_id = camera if isinstance(camera, int) else self.model.camera(camera).id
        K = model_camera_K(self.model, cam_id, self.camera.width_px, self.camera.height_px)
        if not np.allclose(K, self.camera.K, rtol=0.0, atol=1e-3):  # NaN is refused too
            raise ValueError(
                f"model camera {camera!r} renders with K {K.round(3).tolist()}, not the "
                f"configured {self.camera.K.tolist()} (add it with KinectCamera.add_to_spec)"
            )
        return cam_id, K

    def _any_transparent(self) -> bool:
        """Whether the scene just updated holds a transparent geom."""
        model = self.model
        if min(model.geom_rgba[:, 3].min(initial=1.0), model.mat_rgba[:, 3].min(initial=1.0)) == 1:
            return False  # no alpha below 1 (read each call: a caller may edit the colours)
        return any(self._scene.geoms[i].transparent for i in range(self._scene.ngeom))

    def _transparent_coverage(self, rect: mujoco.MjrRect) -> np.ndarray:
        """(h, w) uint8 of ``rect``: 255 * (1 - T), T the transmittance of the transparent geoms.

        MuJoCo draws transparent geoms without writing depth, blending them over a black
        clear colour: the pixel is F + T * 0, with F their summed contribution. A second pass
        with the transparent geoms white and unlit (and the opaque ones invisible) gives
        1 - T, so F + T * 255 (the geoms over white) follows exactly, in any draw order.
        """
        scene = self._scene
        # Edited in place, not restored: mjv_updateScene rebuilds every geom before the next render.
        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if g.transparent:
                g.rgba[:3] = 1.0
                g.emission, g.matid, g.texid = 1.0, -1, -1
            else:
                g.rgba[3], g.transparent = 0.0, 1
        return self._extra_pass(rect)[..., 0]  # every channel the same

    def _segment(self, rect: mujoco.MjrRect, geom_ids: np.ndarray) -> np.ndarray:
        """(h, w) bool of ``rect``: the pixels showing geoms ``geom_ids``."""
        seg_flags = (int(mujoco.mjtRndFlag.mjRND_SEGMENT), int(mujoco.mjtRndFlag.mjRND_IDCOLOR))
        for f in seg_flags:
            self._scene.flags[f] = 1
        try:
            c = self._extra_pass(rect).astype(np.int64)
        finally:
            for f in seg_flags:
                self._scene.flags[f] = 0
        segid = c[..., 0] + (c[..., 1] << 8) + (c[..., 2] << 16) - 1  # -1 = background
        ngeom = self._scene.ngeom
        wanted = np.zeros(ngeom + 1, dtype=bool)  # by segid; the last slot is the background
        for g in (self._scene.geoms[i] for i in range(ngeom)):
            wanted[g.segid] = g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid in geom_ids
        return wanted[np.where((segid < 0) | (segid >= ngeom), ngeom, segid)]

    def close(self) -> None:
        if self._con is not None:
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> RGBDRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
