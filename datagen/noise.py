"""An optional Kinect v1 depth noise model (``noise="kinect_v1"``); ``"none"`` is clean depth.

Applied to a clean planar depth image, in this order (facts in docs/paper_notes.md, "Kinect v1
sensor facts"):
1. lateral noise: every pixel reads the depth of a neighbour displaced by N(0, 0.8 px) in u and
   v (rounded to whole pixels), which frays silhouettes the way the structured-light pattern
   matching does;
2. axial noise (Nguyen, Izadi & Lovell 2012): Gaussian with
   sigma_z = 0.0012 + 0.0019 (z - 0.4)^2 + 0.0001 / sqrt(z) * theta^2 / (pi/2 - theta)^2  [m],
   theta being the angle between the surface normal and the viewing ray;
3. quantization: the Kinect measures disparity in 1/8 pixel steps with a 7.5 cm baseline and
   a 580 px IR focal length, so depth snaps to z = b f / (k / 8): a step of ~3 mm at 1 m, growing
   with z^2;
4. dropout (depth 0): at depth discontinuities (object edges) with a fixed probability, at
   grazing incidence with a probability rising from 0 at 70 deg to 1 at 85 deg, and, with
   ``enforce_range``, outside the working range.
Every random draw comes from the generator passed in, so a view's noise is reproducible from
its seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from masslift.sensor.camera import RGBDFrame, bounding_box

NOISE_MODELS = ("none", "kinect_v1")
_NO_SURFACE_M = 1e6  # stands for "no surface" next to an edge: farther than anything real


@dataclass(frozen=True)
class KinectNoiseConfig:
    """Parameters of the Kinect v1 noise model (see the module docstring for their roles)."""

    lateral_px: float = 0.8
    axial_base_m: float = 0.0012
    axial_quad_m: float = 0.0019  # per (m - 0.4 m)^2
    axial_offset_m: float = 0.4
    axial_grazing_m: float = 0.0001
    baseline_m: float = 0.075
    ir_focal_px: float = 580.0
    disparity_step_px: float = 1.0 / 8.0
    # The working range (near mode, 0.4 to 3.0 m) is enforced only on request: the paper's
    # views (2.1 x the diagonal) put most household objects nearer than 0.4 m, where a real
    # Kinect sees nothing, which would leave those views without depth.
    enforce_range: bool = False
    min_range_m: float = 0.4
    max_range_m: float = 3.0
    edge_jump_m: float = 0.02  # a neighbour this much farther away marks an edge
    edge_dropout_prob: float = 0.5
    grazing_start_deg: float = 70.0
    grazing_full_deg: float = 85.0

    def __post_init__(self) -> None:
        for name in ("baseline_m", "ir_focal_px", "disparity_step_px", "max_range_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"KinectNoiseConfig.{name} must be positive")
        if not 0 <= self.edge_dropout_prob <= 1:
            raise ValueError("KinectNoiseConfig.edge_dropout_prob must lie in [0, 1]")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise ValueError("KinectNoiseConfig needs 0 <= min_range_m < max_range_m")
        if not 0 < self.grazing_start_deg < self.grazing_full_deg <= 90:
            raise ValueError(
                "KinectNoiseConfig needs 0 < grazing_start_deg < grazing_full_deg <= 90"
            )


def incidence_angle_rad(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) angle between the surface normal (from depth differences) and the viewing ray;
    0 where a pixel lacks valid neighbours on both axes (such pixels are handled as edges)."""
    h, w = depth_m.shape
    v, u = np.mgrid[0:h, 0:w]
    d = depth_m.astype(np.float64)
    points = np.stack([(u - K[0, 2]) * d / K[0, 0], (v - K[1, 2]) * d / K[1, 1], d], axis=-1)
    valid = d > 0
    du, dv = np.zeros_like(points), np.zeros_like(points)  # (H, W, 3) central differences
    du[:, 1:-1] = points[:, 2:] - points[:, :-2]
    dv[1:-1, :] = points[2:, :] - points[:-2, :]
    ok = np.zeros_like(valid)  # the pixel and its four neighbours have depth
    ok[1:-1, 1:-1] = valid[1:-1, 2:] & valid[1:-1, :-2] & valid[2:, 1:-1] & valid[:-2, 1:-1]
    normal = np.cross(du, dv)
    norm_n = np.linalg.norm(normal, axis=-1)
    norm_p = np.linalg.norm(points, axis=-1)
    ok &= valid & (norm_n > 0) & (norm_p > 0)
    cos = np.zeros((h, w))
    cos[ok] = np.abs(np.einsum("ij,ij->i", normal[ok], points[ok])) / (norm_n[ok] * norm_p[ok])
    return np.where(ok, np.arccos(np.clip(cos, 0.0, 1.0)), 0.0)


def apply_kinect_v1_noise(
    depth_m: np.ndarray,
    K: np.ndarray,
    rng: np.random.Generator,
    config: KinectNoiseConfig | None = None,
) -> np.ndarray:
    """A noisy copy (H, W) float32 of clean planar depth ``depth_m`` (0 = no measurement)."""
    cfg = config or KinectNoiseConfig()
    full = np.asarray(depth_m, dtype=np.float32)
    out = np.zeros(full.shape, dtype=np.float32)
    rows, cols = np.nonzero((full > 0).any(axis=1))[0], np.nonzero((full > 0).any(axis=0))[0]
    if len(rows) == 0:
        return out
    # Work on the bounding box of the measured pixels plus a margin wider than any lateral
    # shift (the draws are per pixel of that box, so the result depends only on the image).
    m = int(math.ceil(6 * cfg.lateral_px)) + 2
    r0, r1 = max(rows[0] - m, 0), min(rows[-1] + m + 1, full.shape[0])
    c0, c1 = max(cols[0] - m, 0), min(cols[-1] + m + 1, full.shape[1])
    K = np.array(K, dtype=np.float64)  # of the box
    K[0, 2] -= c0
    K[1, 2] -= r0
    clean = full[r0:r1, c0:c1]
    h, w = clean.shape
    angle = incidence_angle_rad(clean, K)
    # 1. Lateral: read a jittered neighbour.
    v, u = np.mgrid[0:h, 0:w]
    dv = np.rint(rng.normal(0.0, cfg.lateral_px, size=(h, w))).astype(np.int64)
    du = np.rint(rng.normal(0.0, cfg.lateral_px, size=(h, w))).astype(np.int64)
    src_v, src_u = np.clip(v + dv, 0, h - 1), np.clip(u + du, 0, w - 1)
    z = clean[src_v, src_u].astype(np.float64)
    theta = angle[src_v, src_u]
    valid = z > 0
    # 2. Axial.
    theta_c = np.minimum(theta, math.radians(89.0))
    grazing = cfg.axial_grazing_m / np.sqrt(np.maximum(z, 1e-6)) * theta_c**2
    sigma = cfg.axial_base_m + cfg.axial_quad_m * (z - cfg.axial_offset_m) ** 2
    sigma += grazing / (np.pi / 2 - theta_c) ** 2
    z = z + sigma * rng.standard_normal(size=(h, w))
    # 3. Disparity quantization.
    bf = cfg.baseline_m * cfg.ir_focal_px
    disparity = np.where(valid & (z > 0), bf / np.maximum(z, 1e-6), 0.0)
    steps = np.rint(disparity / cfg.disparity_step_px)
    z = np.where(steps > 0, bf / np.maximum(steps * cfg.disparity_step_px, 1e-12), 0.0)
    # 4. Dropout.
    edge = _edges(clean, cfg.edge_jump_m)[src_v, src_u]
    drop = ~valid
    if cfg.enforce_range:
        drop |= (z < cfg.min_range_m) | (z > cfg.max_range_m)
    drop |= edge & (rng.random(size=(h, w)) < cfg.edge_dropout_prob)
    start, end = math.radians(cfg.grazing_start_deg), math.radians(cfg.grazing_full_deg)
    p_grazing = np.clip((theta - start) / (end - start), 0.0, 1.0)
    drop |= rng.random(size=(h, w)) < p_grazing
    out[r0:r1, c0:c1] = np.where(drop, 0.0, z)
    return out


def noisy_frame(
    frame: RGBDFrame,
    rng: np.random.Generator,
    config: KinectNoiseConfig | None = None,
    *,
    object_only: bool = False,
) -> RGBDFrame:
    """``frame`` with the Kinect v1 noise on its depth (RGB and mask as they were); its crop
    grows to hold any depth the noise moved. ``object_only``: depth off the mask is 0 (the
    isolated-object contract of datagen's object scene)."""
    depth = apply_kinect_v1_noise(frame.depth_m, frame.K, rng, config)
    if object_only:
        depth = np.where(frame.mask, depth, np.float32(0))
    seen = depth > 0
    seen[frame.roi] = True
    roi = bounding_box(seen)
    crop = (frame.rgb[roi], depth[roi], frame.mask[roi])
    return RGBDFrame(*crop, roi, frame.shape_hw, frame.K, frame.T_world_cam)


def _edges(depth_m: np.ndarray, jump_m: float) -> np.ndarray:
    """(H, W) bool: valid pixels with a 4-neighbour missing or more than ``jump_m`` farther."""
    d = depth_m.astype(np.float64)
    far = np.where(d > 0, d, _NO_SURFACE_M)
    pad = np.pad(far, 1, constant_values=_NO_SURFACE_M)
    edge = np.zeros(d.shape, dtype=bool)
    for nb in (pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]):
        edge |= nb - far > jump_m
    return edge & (d > 0)
