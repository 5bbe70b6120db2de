"""The simulated Kinect: intrinsics, camera poses and a one-pass RGB-D renderer on MuJoCo.

Conventions (shared with the dataset contract):
- ``K`` is in the OpenCV convention: pixel ``(u, v)`` (column, row) has its centre at integer
  coordinates, so ``x = (u - cx) * d / fx`` back-projects the pixel centre. MuJoCo's pinhole
  puts the principal point at the geometric image centre ((W-1)/2 in pixel-centre coordinates);
  cameras made by :meth:`KinectCamera.add_to_spec` shift it by half a pixel so that the rendered
  images obey the Kinect's nominal ``cx = 320, cy = 240`` exactly.
- Camera poses are 4x4 ``T_world_cam`` (camera-to-world) with OpenCV camera axes: x right,
  y down, z forward. MuJoCo cameras look down their -z axis with +y up; the conversion is a
  rotation by 180 degrees about x.
- Depth is planar (distance to the camera plane, along the optical axis) in metres, 0 where the
  ray hits nothing within ``[znear_m, zfar_m]``; the RGB background is white.

MuJoCo's ``vis.map.znear/zfar`` are fractions of the model extent; the renderer sets them from
the wanted metres on the model it is given, because the defaults silently clip near objects.
Multisampling is switched off: MSAA resolves depth from one sub-sample, which shifts the depth
image by 1/8 pixel against K.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from masslift.sensor.geometry import (
    backproject,
    check_pose,
    check_poses,
    look_at,
    model_camera_K,
    mujoco_to_pose,
    pose_to_mujoco,
    poses_to_mujoco_xmat,
)

__all__ = [
    "KinectCamera",
    "RGBDFrame",
    "RGBDRenderer",
    "backproject",
    "look_at",
    "model_camera_K",
    "mujoco_to_pose",
    "pose_to_mujoco",
]


@dataclass(frozen=True)
class KinectCamera:
    """Intrinsics and clip range of the simulated Kinect v1 (defaults: seed_notes.md)."""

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
        T = np.eye(4) if T_parent_cam is None else check_pose(T_parent_cam, "T_parent_cam")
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

    def backproject(self, depth_m: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Camera-frame points (N, 3) of pixels with depth > 0 (and in ``mask``), row-major."""
        return backproject(depth_m, self.K, mask)


@dataclass(frozen=True)
class RGBDFrame:
    """One rendered view. ``T_world_cam`` is camera-to-world, OpenCV axes."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth_m: np.ndarray  # (H, W) float32, planar, 0 = no surface
    mask: np.ndarray  # (H, W) bool: pixels of the masked geoms (all geoms by default)
    K: np.ndarray  # (3, 3) float64
    T_world_cam: np.ndarray  # (4, 4) float64
    # (rows, cols) box holding every pixel that is not plain background in rgb, depth or mask:
    # callers can process just this crop (an object view fills about a quarter of the frame).
    roi: tuple[slice, slice] = (slice(None), slice(None))


@dataclass(frozen=True)
class RGBDCrop:
    """A view as its ``roi`` box only: outside it the image is white, depth 0, mask False.

    Datagen encodes views from this directly, which saves building and scanning full frames.
    """

    rgb: np.ndarray  # (h, w, 3) uint8
    depth_m: np.ndarray  # (h, w) float32
    mask: np.ndarray  # (h, w) bool
    roi: tuple[slice, slice]  # where the crop lies in the frame, slices with explicit bounds
    shape_hw: tuple[int, int]  # (H, W) of the full frame
    K: np.ndarray  # (3, 3) float64
    T_world_cam: np.ndarray  # (4, 4) float64

    @property
    def top_left(self) -> tuple[int, int]:
        return self.roi[0].start, self.roi[1].start

    def to_frame(self) -> RGBDFrame:
        """The full-frame view (new arrays)."""
        h, w = self.shape_hw
        rgb = np.full((h, w, 3), 255, dtype=np.uint8)
        depth = np.zeros((h, w), dtype=np.float32)
        mask = np.zeros((h, w), dtype=bool)
        rgb[self.roi], depth[self.roi], mask[self.roi] = self.rgb, self.depth_m, self.mask
        return RGBDFrame(rgb, depth, mask, self.K.copy(), self.T_world_cam.copy(), self.roi)


_EMPTY_BOX = (slice(0, 0), slice(0, 0))
_CATMASK = int(mujoco.mjtCatBit.mjCAT_STATIC) | int(mujoco.mjtCatBit.mjCAT_DYNAMIC)


def _box_slices(r0: int, r1: int, c0: int, c1: int) -> tuple[slice, slice]:
    return (slice(r0, r1), slice(c0, c1)) if r0 < r1 else _EMPTY_BOX


def bounding_box(hit: np.ndarray, within: tuple[slice, slice] | None = None) -> tuple[slice, slice]:
    """(rows, cols) slices of the smallest box holding every nonzero pixel of (H, W) ``hit``,
    or the empty box. ``within``: a box known to hold all of them (only it is scanned)."""
    r0, c0 = (0, 0) if within is None else (within[0].start, within[1].start)
    nonzero = (hit if within is None else hit[within]) != 0  # (h, w) bool
    rows, cols = np.flatnonzero(nonzero.any(axis=1)), np.flatnonzero(nonzero.any(axis=0))
    if rows.size == 0:
        return _EMPTY_BOX
    return (slice(r0 + int(rows[0]), r0 + int(rows[-1]) + 1),
            slice(c0 + int(cols[0]), c0 + int(cols[-1]) + 1))  # fmt: skip


def _image_rows(gl_buffer: np.ndarray) -> np.ndarray:
    """A view of an OpenGL read-back in image row order: GL returns the bottom row first."""
    return gl_buffer[::-1]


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


def _geom_boxes(
    model: mujoco.MjModel, groups: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray] | None:
    """Ids (G,) of the geoms in ``groups`` and their bounding boxes (G, 6) in their own frames
    (centre, half sizes); None if something drawn is not bounded by them (a plane, a height
    field, tendons, flexes or skins)."""
    if model.ntendon or model.nflex or model.nskin:
        return None  # drawn too, but not geoms: no box bounds them here
    ids = np.flatnonzero(np.isin(model.geom_group, groups))
    if np.isin(model.geom_type[ids], _UNBOUNDED_GEOMS).any():
        return None
    return ids, model.geom_aabb[ids].copy()


_UNBOUNDED_GEOMS = (int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_HFIELD))


# The 8 corners of a unit box, (8, 3) signs.
_CORNER_SIGNS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def _projected_box(
    geom_boxes, geom_poses, T_world_cam: np.ndarray, K: np.ndarray, shape_hw
) -> tuple[slice, slice] | None:
    """A pixel box holding the image of every geom box, or None (unbounded, or a corner lies
    on or behind the image plane, where the pinhole projection bounds nothing).

    ``geom_boxes``: ids (G,) and boxes (G, 6) as :func:`_geom_boxes` gives them;
    ``geom_poses``: data's ``geom_xpos`` (ngeom, 3) and ``geom_xmat`` (ngeom, 9);
    ``T_world_cam`` (4, 4) OpenCV axes, K (3, 3). One pixel of margin on each side absorbs
    rounding in the rasteriser.
    """
    if geom_boxes is None:
        return None
    ids, aabb = geom_boxes
    if len(ids) == 0:
        return _EMPTY_BOX
    xpos, xmat = geom_poses[0][ids], geom_poses[1][ids].reshape(-1, 3, 3)
    local = aabb[:, None, :3] + _CORNER_SIGNS * aabb[:, None, 3:]  # (G, 8, 3)
    world = local @ xmat.transpose(0, 2, 1) + xpos[:, None]  # (G, 8, 3)
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    cam = (world.reshape(-1, 3) - t) @ R  # (8 G, 3): R^T (world - t)
    if not (cam[:, 2] > 1e-6).all():
        return None
    u = K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2]
    v = K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]
    h, w = shape_hw
    r0, r1 = max(0, math.floor(v.min()) - 1), min(h, math.floor(v.max()) + 2)
    c0, c1 = max(0, math.floor(u.min()) - 1), min(w, math.floor(u.max()) + 2)
    return _box_slices(r0, r1, c0, c1) if c0 < c1 else _EMPTY_BOX


def union_box(a: tuple[slice, slice], b: tuple[slice, slice]) -> tuple[slice, slice]:
    if a[0].start == a[0].stop:
        return b
    if b[0].start == b[0].stop:
        return a
    return tuple(
        slice(min(x.start, y.start), max(x.stop, y.stop)) for x, y in zip(a, b, strict=True)
    )


class RGBDRenderer:
    """Offscreen RGB + planar depth from one ``mjr_render`` pass and one ``mjr_readPixels``
    (of the box the geoms can cover when their boxes bound everything drawn, else the frame).

    Owns a GL context (reused across models with :meth:`set_model`) and the MuJoCo render
    context of the current model. Use as a context manager or call :meth:`close`.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: KinectCamera | None = None,
        *,
        geom_groups: tuple[int, ...] = (0, 1, 2),
        headlight: bool = False,
        box_readback: bool = True,
    ) -> None:
        self.camera = camera or KinectCamera()
        self.geom_groups = tuple(geom_groups)
        self.headlight = headlight
        # Read back only the projection of the geoms' boxes when it bounds everything drawn;
        # False reads whole frames (the same images, slower: the reference for tests).
        self.box_readback = box_readback
        self._gl = mujoco.GLContext(self.camera.width_px, self.camera.height_px)
        self._gl.make_current()
        self._con: mujoco.MjrContext | None = None
        self._rect = mujoco.MjrRect(0, 0, self.camera.width_px, self.camera.height_px)
        h, w = self.camera.height_px, self.camera.width_px
        self._rgb_gl = np.empty((h, w, 3), dtype=np.uint8)  # bottom-up, as GL returns it
        # The segmentation and transparency passes have their own buffer: reading them into
        # _rgb_gl would replace the colour image (the mask_geoms path returned near-black RGB).
        self._seg_gl = np.empty((h, w, 3), dtype=np.uint8)
        self._depth_gl = np.empty((h, w), dtype=np.float32)
        # Read-back of one box of the frame (any size up to the frame): flat, sliced per view.
        self._rgb_box = np.empty(3 * h * w, dtype=np.uint8)
        self._depth_box = np.empty(h * w, dtype=np.float32)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = 0
        for g in self.geom_groups:
            self.option.geomgroup[g] = 1
        self.option.sitegroup[:] = 0
        self._pert = mujoco.MjvPerturb()
        self._vcam = mujoco.MjvCamera()
        self._vcam.type = int(mujoco.mjtCamera.mjCAMERA_FIXED)
        self.set_model(model)

    def set_model(self, model: mujoco.MjModel) -> None:
        """Switch to another model (its meshes and textures are uploaded at the next render;
        the GL context is kept)."""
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
        # Shadows are off (see _upload): without this MjrContext allocates an unused 4096^2
        # shadow map for every model.
        model.vis.quality.shadowsize = 0
        model.vis.headlight.active = int(self.headlight)
        self._geom_boxes = _geom_boxes(model, self.geom_groups)
        self._cameras: dict[str | int, tuple[int, np.ndarray]] = {}  # name or id -> id, K
        self.model = model
        self._uploaded = False  # see _upload

    def _upload(self) -> None:
        """Upload the model's meshes and textures and make its scene buffers (MuJoCo's calls).

        Done at the first render after :meth:`set_model`, once that call's poses and camera
        are checked.
        """
        model = self.model
        self._gl.make_current()
        if self._con is not None:
            self._con.free()
        self._con = mujoco.MjrContext(model, int(mujoco.mjtFontScale.mjFONTSCALE_100))
        mujoco.mjr_setBuffer(int(mujoco.mjtFramebuffer.mjFB_OFFSCREEN), self._con)
        self._scene = mujoco.MjvScene(model, maxgeom=max(100, 2 * model.ngeom))
        # Reversed-Z float depth: 0 at the far plane, full float precision near the camera.
        self._con.readDepthMap = int(mujoco.mjtDepthMap.mjDEPTH_ZEROFAR)
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_FOG"):
            self._scene.flags[int(getattr(mujoco.mjtRndFlag, flag))] = 0
        self._uploaded = True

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
        otherwise it is every pixel showing a geom: one pass, plus one more when transparent
        geoms are in view (they write no depth; see :meth:`_transparent_coverage`).
        """
        return self.render_crop(
            data, camera, T_world_cam=T_world_cam, mask_geoms=mask_geoms
        ).to_frame()

    def render_crop(
        self,
        data: mujoco.MjData,
        camera: str | int,
        *,
        T_world_cam: np.ndarray | None = None,
        mask_geoms: np.ndarray | None = None,
    ) -> RGBDCrop:
        """As :meth:`render`, but only the box around everything that is not background."""
        return self.render_crops(data, camera, [T_world_cam], mask_geoms=mask_geoms)[0]

    def render_crops(
        self,
        data: mujoco.MjData,
        camera: str | int,
        poses: list[np.ndarray | None],
        *,
        mask_geoms: np.ndarray | None = None,
    ) -> list[RGBDCrop]:
        """:meth:`render_crop` at each of ``poses`` (``T_world_cam`` (4, 4), or None for the
        camera's pose in ``data``). Every pose is checked before the first render."""
        cam_id, K = self._camera(camera)
        saved = (data.cam_xpos[cam_id].copy(), data.cam_xmat[cam_id].copy())
        # Every given pose checked at once; None is the camera's own pose in data.
        T_all = check_poses([mujoco_to_pose(*saved) if T is None else T for T in poses],
                            "camera pose")  # fmt: skip
        # What mujoco_to_pose would give back, exactly (the axis flip is signs only).
        xpos_all, xmat_all = poses_to_mujoco_xmat(T_all)
        # Each crop's pose a row of T_all: new in this call and kept by nothing else.
        targets = list(zip(T_all, zip(xpos_all, xmat_all, strict=True), strict=True))
        seg_ids = None if mask_geoms is None else np.asarray(mask_geoms, int)
        alpha_below_1 = self._alpha_below_1()
        # data's arrays fetched once: each attribute read makes a new numpy view.
        cam_xpos, cam_xmat = data.cam_xpos, data.cam_xmat
        geom_poses = (data.geom_xpos, data.geom_xmat)
        self._vcam.fixedcamid = cam_id
        crops = []
        try:
            if self._uploaded:
                self._gl.make_current()
            else:
                self._upload()
            for i, (pose, (xpos, xmat)) in enumerate(targets):
                cam_xpos[cam_id], cam_xmat[cam_id] = xpos, xmat
                self._draw(data)
                if i == 0:  # the geoms drawn, their colours and the frustum: not pose-dependent
                    transparent = self._any_transparent(alpha_below_1)
                    ab = self._depth_coefficients()
                crop = None
                if self.box_readback and seg_ids is None and not transparent:
                    crop = self._read_box(geom_poses, pose, K, ab)
                if crop is None:  # the whole frame: unbounded, segmented or see-through
                    self._read(self._rect, self._rgb_gl, self._depth_gl)
                    crop = self._extract(geom_poses, pose, K, seg_ids, transparent, ab)
                crops.append(crop)
        finally:
            data.cam_xpos[cam_id], data.cam_xmat[cam_id] = saved
        shape = (self.camera.height_px, self.camera.width_px)
        return [
            RGBDCrop(*crop, shape, K.copy(), pose)
            for crop, (pose, _) in zip(crops, targets, strict=True)
        ]

    def _draw(self, data: mujoco.MjData) -> None:
        """Render the posed camera (read back with :meth:`_read`)."""
        mujoco.mjv_updateScene(
            self.model, data, self.option, self._pert, self._vcam, _CATMASK, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._con)

    def _read(self, rect: mujoco.MjrRect, rgb: np.ndarray, depth: np.ndarray | None) -> None:
        mujoco.mjr_readPixels(rgb, depth, rect, self._con)

    def _extra_pass(self) -> None:
        """Render the scene as it stands (no update) into the spare buffer ``_seg_gl``:
        ``_rgb_gl`` still holds the colour pass."""
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._seg_gl, None, self._rect, self._con)

    def _read_box(self, geom_poses, pose, K, ab) -> tuple | None:
        """(rgb, depth, mask, roi) read back from the projection of the geoms' boxes only,
        which holds everything drawn; None when nothing bounds the drawing."""
        H = self._depth_gl.shape[0]  # noqa: N806
        bound = _projected_box(self._geom_boxes, geom_poses, pose, K, self._depth_gl.shape)
        if bound is None:
            return None
        (r0, r1), (c0, c1) = (bound[0].start, bound[0].stop), (bound[1].start, bound[1].stop)
        h, w = r1 - r0, c1 - c0
        if h == 0:  # nothing in view (an empty box is _EMPTY_BOX)
            empty = np.zeros((0, 0), np.float32)
            return np.zeros((0, 0, 3), np.uint8), empty, empty.astype(bool), _EMPTY_BOX
        # The box alone: it holds everything drawn, and the rest of the frame is background.
        depth_box = self._depth_box[: h * w].reshape(h, w)  # bottom-up, like the frame
        rgb_box = self._rgb_box[: 3 * h * w].reshape(h, w, 3)
        self._read(mujoco.MjrRect(c0, H - r1, w, h), rgb_box, depth_box)
        z, colour = _image_rows(depth_box), _image_rows(rgb_box)
        tight = bounding_box(z)  # in the box's coordinates
        rgb, depth, mask = _crop_pixels(z[tight], colour[tight], None, *ab)
        rows, cols = tight
        return rgb, depth, mask, _box_slices(r0 + rows.start, r0 + rows.stop,
                                             c0 + cols.start, c0 + cols.stop)  # fmt: skip

    def _extract(self, geom_poses, pose, K, seg_ids, transparent: bool, ab) -> tuple:
        """(rgb, depth, mask, roi) of the view just drawn and read back whole, with the extra
        passes it needs; ``ab``: the depth buffer's coefficients (see :meth:`_depth_coefficients`)."""
        # Everything drawn lies in the projection of the geoms' boxes: only that part of the
        # frame needs scanning for the tight box.
        bound = _projected_box(self._geom_boxes, geom_poses, pose, K, self._depth_gl.shape)
        roi = bounding_box(_image_rows(self._depth_gl), bound)
        # The segmentation first: both passes read back into _seg_gl.
        seg = None if seg_ids is None else self._segment(seg_ids)
        if seg is not None:
            roi = union_box(roi, bounding_box(seg, bound))
        if transparent:
            self._transparent_coverage()
            coverage = bounding_box(_image_rows(self._seg_gl)[..., 0], bound)
            roi = union_box(roi, coverage)
        return (*self._crop(roi, transparent, seg, ab), roi)

    def _camera(self, camera: str | int) -> tuple[int, np.ndarray]:
        """The model camera's id and K (3, 3), checked against ``self.camera`` once."""
        known = self._cameras.get(camera)
        if known is not None:
            return known
        cam_id = camera if isinstance(camera, int) else self.model.camera(camera).id
        K = model_camera_K(self.model, cam_id, self.camera.width_px, self.camera.height_px)
        if not np.allclose(K, self.camera.K, rtol=0.0, atol=1e-3):  # NaN is refused too
            raise ValueError(
                f"model camera {camera!r} renders with K {K.round(3).tolist()}, not the "
                f"configured {self.camera.K.tolist()} (add it with KinectCamera.add_to_spec)"
            )
        self._cameras[camera] = (cam_id, K)
        return cam_id, K

    def _crop(
        self, roi: tuple[slice, slice], transparent: bool, seg: np.ndarray | None, ab
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """RGB on white, linear depth and mask inside ``roi``, from the read-back buffers
        (and the coverage pass in ``_seg_gl`` if ``transparent``)."""
        z, colour = _image_rows(self._depth_gl)[roi], _image_rows(self._rgb_gl)[roi]
        cover = _image_rows(self._seg_gl)[roi][..., 0] if transparent else None  # equal channels
        rgb, depth, mask = _crop_pixels(z, colour, cover, *ab)
        if seg is not None:
            mask = seg[roi].copy()
        return rgb, depth, mask

    def _depth_coefficients(self) -> tuple[np.float32, np.float32]:
        """``a, b`` of the reversed-Z buffer: depth = 1 / (z * a + b) (see :func:`_crop_pixels`)."""
        # The frustum MuJoCo actually used: robust to how it derives near/far from the model.
        glcam = self._scene.camera[0]
        near, far = float(glcam.frustum_near), float(glcam.frustum_far)
        # Reversed Z: z = (1/d - 1/far) / (1/near - 1/far). float32 is enough: the buffer is
        # float32 and the inversion keeps its ~1e-7 relative precision (0.1 um at 1 m).
        return np.float32(1.0 / near - 1.0 / far), np.float32(1.0 / far)

    def _alpha_below_1(self) -> bool:
        """Whether the model has a geom or material colour with alpha below 1, which MuJoCo
        draws transparent (read at every call: a caller may edit the colours)."""
        model = self.model
        return bool(
            model.geom_rgba[:, 3].min(initial=1.0) < 1 or model.mat_rgba[:, 3].min(initial=1.0) < 1
        )

    def _any_transparent(self, alpha_below_1: bool) -> bool:
        """Whether the scene just updated holds a transparent geom."""
        # Only a model with such alphas can draw one: the others skip the loop over geoms.
        if not alpha_below_1:
            return False
        geoms = self._scene.geoms
        return any(geoms[i].transparent for i in range(self._scene.ngeom))

    def _transparent_coverage(self) -> None:
        """Render into ``_seg_gl`` 255 * (1 - T), T the transmittance of the transparent geoms
        (each channel the same).

        MuJoCo draws transparent geoms without writing depth, blending them over a black
        clear colour: the pixel is F + T * 0, with F their summed contribution. A second pass
        with the transparent geoms white and unlit (and the opaque ones invisible) gives
        1 - T, so F + T * 255 (the geoms over white) follows exactly, in any draw order.
        """
        scene = self._scene
        # Edited in place and not restored: mjv_updateScene rebuilds every geom before the
        # next render, and nothing after this pass reads them.
        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if g.transparent:
                g.rgba[:3] = 1.0
                g.emission, g.matid, g.texid = 1.0, -1, -1
            else:
                g.rgba[3], g.transparent = 0.0, 1
        self._extra_pass()

    def _segment(self, geom_ids: np.ndarray) -> np.ndarray:
        seg_flags = (int(mujoco.mjtRndFlag.mjRND_SEGMENT), int(mujoco.mjtRndFlag.mjRND_IDCOLOR))
        for f in seg_flags:
            self._scene.flags[f] = 1
        try:
            self._extra_pass()
        finally:
            for f in seg_flags:
                self._scene.flags[f] = 0
        c = self._seg_gl[::-1].astype(np.int64)
        segid = c[..., 0] + (c[..., 1] << 8) + (c[..., 2] << 16) - 1  # -1 = background
        ngeom = self._scene.ngeom
        wanted = np.zeros(ngeom + 1, dtype=bool)  # last slot: background
        for i in range(ngeom):
            g = self._scene.geoms[i]
            if int(g.objtype) == int(mujoco.mjtObj.mjOBJ_GEOM) and g.objid in geom_ids:
                wanted[g.segid] = True
        segid[(segid < 0) | (segid >= ngeom)] = ngeom
        return wanted[segid]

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
