"""Where along an object a parallel-jaw pinch holds: flat pads need the surface to face them.

Two flat pads closing along an axis hold an object by friction only where its outline, seen
from above, is farthest out *under* each pad: the contact normal is then the closing axis. A
pad that touches a round body off its widest chord (a pan grasped at its centre of mass, which
the handle pulls 4-5 cm off the body's axis) meets the surface at an angle; once that angle
exceeds the friction angle the squeeze pushes the object out from between the pads. This
module finds, from the asset's convex collision pieces, the pinch position nearest the centre
of mass at which both pads meet the outline face on. It reads the asset's own geometry, as the
scripted controller reads its pose and box: a privileged, model-based grasp planner.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from masslift.assets.object_asset import ObjectAsset

PAD_HALF_WIDTH_M = 0.012  # the finger pads' half-width along the object (gripper.xml)
GRID_STEP_M = 0.002  # pinch positions tried along the object
# Steepest surface a pad may meet: tan of half the friction angle at the controller's guessed
# friction 0.4 (11 deg), so the squeeze's sideways push stays well inside the friction cone and
# the pinch stays close to the centre of mass, whose offset loads the grasp with a torque.
MAX_SLOPE = float(np.tan(np.arctan(0.4) / 2))


@functools.lru_cache(maxsize=256)
def _pieces(root: str, files: tuple[str, ...]) -> tuple[trimesh.Trimesh, ...]:
    """Each convex collision piece as a closed hull, object frame; loaded once per asset, not
    on every episode's reset."""
    meshes = (trimesh.load(Path(root) / f, force="mesh", process=False) for f in files)
    # force="mesh" always gives a Trimesh; the isinstance is for the type checker.
    return tuple(
        trimesh.convex.convex_hull(m.vertices)
        for m in meshes
        if isinstance(m, trimesh.Trimesh) and len(m.vertices) >= 4
    )


def _outline(pieces, z_min: float, along: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid u (U,) along axis ``along`` and the outline's extent lo, hi (U,) across it, from
    the pieces' parts above ``z_min`` (the pads' lower edge) projected on the table."""
    across = 1 - along
    polys = []
    for mesh in pieces:
        v = np.asarray(mesh.vertices)
        keep = v[v[:, 2] >= z_min]
        # The piece's section at z_min bounds what lies above it (pieces are convex).
        if v[:, 2].min() < z_min < v[:, 2].max():
            segs = trimesh.intersections.mesh_plane(mesh, (0, 0, 1), (0, 0, z_min))
            keep = np.vstack([keep, segs.reshape(-1, 3)])
        if len(keep) < 3:
            continue
        pts = keep[:, [along, across]]
        try:
            polys.append(pts[ConvexHull(pts).vertices])
        except QhullError:  # a piece seen edge-on: a segment, no area to press on
            continue
    if not polys:
        raise ValueError("no collision piece reaches above the pads' lower edge")
    u_all = np.concatenate([p[:, 0] for p in polys])
    u = np.arange(u_all.min(), u_all.max() + GRID_STEP_M / 2, GRID_STEP_M)
    lo, hi = np.full(len(u), np.inf), np.full(len(u), -np.inf)
    for p in polys:
        q = np.roll(p, -1, axis=0)
        for (u0, w0), (u1, w1) in zip(p, q, strict=True):
            if u0 == u1:
                continue
            inside = (u >= min(u0, u1)) & (u <= max(u0, u1))
            w = w0 + (u[inside] - u0) * (w1 - w0) / (u1 - u0)
            lo[inside] = np.minimum(lo[inside], w)
            hi[inside] = np.maximum(hi[inside], w)
    return u, lo, hi


def _contact_slope(side: np.ndarray, slope: np.ndarray) -> float:
    """|d outline / du| where a pad meets the outline (values along the pad, outward
    positive): 0 when the outline peaks under the pad, its slope there when at an edge."""
    j = int(np.argmax(side))
    return 0.0 if 0 < j < len(side) - 1 else float(abs(slope[j]))


def pinch_u_m(asset: ObjectAsset, along: int, z_min_m: float, com_u_m: float) -> float:
    """Pinch position along object axis ``along`` (0: x, 1: y; the pads close across the other
    horizontal axis), nearest ``com_u_m``, at which both pads meet the outline of the parts above
    ``z_min_m`` (object frame) at a slope of at most MAX_SLOPE. ``com_u_m`` itself when no position qualifies or the asset has
    no collision files on disk."""
    if asset.root is None or not asset.collision_meshes:
        return com_u_m
    pieces = _pieces(str(asset.root), tuple(asset.collision_meshes))
    try:
        u, lo, hi = _outline(pieces, z_min_m, along)
    except ValueError:
        return com_u_m
    half = int(round(PAD_HALF_WIDTH_M / GRID_STEP_M))
    d_hi, d_lo = np.gradient(hi, u), np.gradient(lo, u)
    best = com_u_m
    for i in np.argsort(np.abs(u - com_u_m)):
        if i < half or i + half >= len(u):
            continue
        span = slice(i - half, i + half + 1)
        tilt = max(_contact_slope(hi[span], d_hi[span]), _contact_slope(-lo[span], d_lo[span]))
        if tilt <= MAX_SLOPE:
            best = float(u[i])
            break
    return best


__all__ = ["PAD_HALF_WIDTH_M", "pinch_u_m"]
