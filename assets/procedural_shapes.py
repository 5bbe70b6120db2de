"""Exact convex pieces and textured surfaces for procedural objects.

Round shapes are regular n-gon polyhedra whose circumradius is enlarged by ``sqrt(d / sin d)``
(``d = 2 pi / n``): every ring polygon then has exactly the area of the circle it stands for, so a
polygonal disc, wall or frustum has exactly the volume of its circular counterpart
(``pi/3 h (R0^2 + R0 R1 + R1^2)``, ``pi (R^2 - r^2) h``, ...) whatever n is. All rings of an object
share n and the angular phase, so coaxial parts share faces exactly and never overlap.

A body of revolution is described by *levels* ``(z_m, r_in_m, r_out_m)``: between two levels the
material fills the radial interval [r_in, r_out], both linear in z. A section with r_in = 0 at both
ends is one convex frustum; a hollow section is n convex wedges (each the loft of two trapezoids
with parallel edges, hence convex). A step (a floor, a lid) is two levels at the same z.
Collision hulls may merge neighbouring wedges (one inner chord) and thicken thin walls inward;
the outer surface stays exact.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import trimesh

N_SEGMENTS = 32
# A face, not a vertex, looks along +x: a mug handle can then sit flush on the flat face.
PHASE_RAD = math.pi / N_SEGMENTS

Level = tuple[float, float, float]  # (z_m, r_in_m, r_out_m)


def ring_scale(delta_rad: float) -> float:
    """Circumradius factor that gives a polygon with edges spanning ``delta_rad`` its circle's area."""
    return math.sqrt(delta_rad / math.sin(delta_rad))


def _angles(n: int, phase: float) -> np.ndarray:
    return phase + 2.0 * np.pi * np.arange(n) / n  # (n,)


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = (vertices[faces[:, k]] for k in range(3))  # (F, 3) each
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _loft_faces(k: int) -> np.ndarray:
    """Faces of the closed loft between two k-gons stored as [bottom 0..k-1, top k..2k-1]."""
    i = np.arange(k)
    j = (i + 1) % k
    fan = np.arange(1, k - 1)
    return np.concatenate(
        [
            np.stack([np.zeros_like(fan), fan + 1, fan], axis=1),  # bottom cap
            np.stack([np.full_like(fan, k), k + fan, k + fan + 1], axis=1),  # top cap
            np.stack([i, j, k + j], axis=1),
            np.stack([i, k + j, k + i], axis=1),
        ]
    )


def loft_batch(bottom: np.ndarray, top: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed polyhedra between convex planar polygons bottom[b] and top[b], (B, k, 3) each.

    Returns vertices (B, 2k, 3) and faces (B, F, 3) (indices into each polyhedron's own
    vertices), every polyhedron oriented outward.
    """
    vertices = np.concatenate([bottom, top], axis=1)  # (B, 2k, 3)
    faces = _loft_faces(bottom.shape[1])  # (F, 3)
    tri = vertices[:, faces]  # (B, F, 3, 3)
    volume = np.einsum("bfi,bfi->b", tri[:, :, 0], np.cross(tri[:, :, 1], tri[:, :, 2]))
    faces = np.where((volume < 0)[:, None, None], faces[None, :, ::-1], faces[None])
    return vertices, faces


def loft(bottom: np.ndarray, top: np.ndarray) -> trimesh.Trimesh:
    """Closed polyhedron between two convex planar polygons (k, 3) with matching vertex order."""
    v, f = loft_batch(np.asarray(bottom, float)[None], np.asarray(top, float)[None])
    return trimesh.Trimesh(v[0], f[0], process=False)


def _meshes(vertices: np.ndarray, faces: np.ndarray) -> list[trimesh.Trimesh]:
    return [trimesh.Trimesh(v, f, process=False) for v, f in zip(vertices, faces, strict=True)]


def _joined(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    # Disjoint union of a batch: each polyhedron keeps its own vertices, so all stay closed.
    b, nv = vertices.shape[:2]
    offsets = (np.arange(b) * nv)[:, None, None]
    return trimesh.Trimesh(vertices.reshape(-1, 3), (faces + offsets).reshape(-1, 3), process=False)


def concat(meshes: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Disjoint union without vertex merging: closed pieces stay closed (watertight) together."""
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    vertices = np.vstack([m.vertices for m in meshes])
    faces = np.vstack([m.faces + o for m, o in zip(meshes, offsets, strict=True)])
    return trimesh.Trimesh(vertices, faces, process=False)


def _solid_section(z0, z1, ro0, ro1, n, phase) -> tuple[np.ndarray, np.ndarray]:
    s = ring_scale(2 * np.pi / n)
    a = _angles(n, phase)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1) * s  # (n, 2)
    bottom = np.column_stack([ring * ro0, np.full(n, z0)])
    top = np.column_stack([ring * ro1, np.full(n, z1)])
    return loft_batch(bottom[None], top[None])


def _wedges(z0, z1, ri0, ro0, ri1, ro1, n, phase, span) -> tuple[np.ndarray, np.ndarray]:
    """n / span wedges; a wedge spanning several segments has one inner chord (still convex)."""
    s = ring_scale(2 * np.pi / n)
    a = phase + 2 * np.pi * np.arange(n + 1) / n  # (n + 1,), the last closes the ring
    unit = np.stack([np.cos(a), np.sin(a)], axis=1) * s  # (n + 1, 2)
    starts = np.arange(0, n, span)
    outer_idx = starts[:, None] + np.arange(span + 1)[None, :]  # (B, span + 1)
    inner_idx = np.stack([starts + span, starts], axis=1)  # (B, 2)

    def polygons(ri, ro, z):
        pts = np.concatenate([unit[outer_idx] * ro, unit[inner_idx] * ri], axis=1)  # (B, k, 2)
        return np.concatenate([pts, np.full((*pts.shape[:2], 1), z)], axis=2)

    return loft_batch(polygons(ri0, ro0, z0), polygons(ri1, ro1, z1))


def check_levels(levels: Sequence[Level], what: str) -> None:
    """ValueError unless z never decreases and 0 <= r_in < r_out at every level."""
    if len(levels) < 2:
        raise ValueError(f"{what}: a revolved part needs at least 2 levels")
    for k, (z, ri, ro) in enumerate(levels):
        if not (0.0 <= ri < ro) or not all(math.isfinite(v) for v in (z, ri, ro)):
            raise ValueError(f"{what}: level {k} {(z, ri, ro)} needs 0 <= r_in < r_out")
        if k and z < levels[k - 1][0]:
            raise ValueError(f"{what}: level {k} z={z} is below the previous level")


def _section_arrays(levels, n, phase, min_wall_m, span, what):
    check_levels(levels, what)
    if n % span:
        raise ValueError(f"{what}: span {span} must divide the {n} segments")
    blocks = []
    for (z0, ri0, ro0), (z1, ri1, ro1) in zip(levels[:-1], levels[1:], strict=True):
        if z1 - z0 <= 1e-12:
            continue
        if min_wall_m > 0 and ri0 > 0 and ri1 > 0:
            ri0, ri1 = min(ri0, ro0 - min_wall_m), min(ri1, ro1 - min_wall_m)
            if ri0 <= 1e-4 or ri1 <= 1e-4:
                ri0 = ri1 = 0.0
        if ri0 == 0.0 and ri1 == 0.0:
            blocks.append(_solid_section(z0, z1, ro0, ro1, n, phase))
        elif ri0 > 0.0 and ri1 > 0.0:
            blocks.append(_wedges(z0, z1, ri0, ro0, ri1, ro1, n, phase, span))
        else:
            raise ValueError(
                f"{what}: section z={z0}..{z1} changes from solid to hollow; add a level at the step"
            )
    if not blocks:
        raise ValueError(f"{what}: all sections have zero height")
    return blocks


def section_pieces(
    levels: Sequence[Level],
    n: int = N_SEGMENTS,
    phase: float = PHASE_RAD,
    min_wall_m: float = 0.0,
    span: int = 1,
    what: str = "part",
) -> list[trimesh.Trimesh]:
    """Convex pieces exactly tiling the revolved levels (see module docstring).

    For collision hulls: ``min_wall_m`` > 0 thickens hollow walls inward to at least that radial
    thickness (fingers could tunnel through thinner ones), and ``span`` > 1 makes each wall
    piece cover that many segments with one inner chord (the outer surface stays exact).
    """
    blocks = _section_arrays(levels, n, phase, min_wall_m, span, what)
    return [m for v, f in blocks for m in _meshes(v, f)]


def section_solid(
    levels: Sequence[Level], n: int = N_SEGMENTS, phase: float = PHASE_RAD, what: str = "part"
) -> trimesh.Trimesh:
    """The exact pieces of ``levels`` as one watertight mesh (disjoint closed components)."""
    return concat([_joined(v, f) for v, f in _section_arrays(levels, n, phase, 0.0, 1, what)])


def levels_polygon(levels: Sequence[Level]) -> np.ndarray:
    """The (r, z) boundary polygon (P, 2) of a revolved part: outer side up, inner side down."""
    outer = [(ro, z) for z, _, ro in levels]
    inner = [(ri, z) for z, ri, _ in reversed(levels)]
    return np.array(outer + inner, dtype=float)


def envelope_levels(parts: Sequence[Sequence[Level]], what: str = "object") -> list[Level]:
    """Solid levels of the outer silhouette of coaxial revolved parts (for collision hulls)."""
    zs = sorted({lv[0] for levels in parts for lv in levels})
    out: list[Level] = []
    for za, zb in zip(zs[:-1], zs[1:], strict=True):
        if zb - za <= 1e-12:
            continue
        best = None
        for levels in parts:
            for (z0, _, ro0), (z1, _, ro1) in zip(levels[:-1], levels[1:], strict=True):
                if z0 <= za and zb <= z1 and z1 > z0:
                    ra = ro0 + (ro1 - ro0) * (za - z0) / (z1 - z0)
                    rb = ro0 + (ro1 - ro0) * (zb - z0) / (z1 - z0)
                    if best is None or ra + rb > best[0] + best[1]:
                        best = (ra, rb)
        if best is None:
            raise ValueError(f"{what}: nothing spans z={za}..{zb}; the parts are not stacked")
        out += [(za, 0.0, best[0]), (zb, 0.0, best[1])]
    return _drop_collinear(out)


def _drop_collinear(levels: list[Level]) -> list[Level]:
    # Fewer, larger frusta mean fewer collision geoms; only exactly collinear joins are merged.
    kept = [levels[0]]
    for k in range(1, len(levels) - 1):
        (za, _, ra), (zb, _, rb), (zc, _, rc) = kept[-1], levels[k], levels[k + 1]
        if abs(zb - za) < 1e-12 and abs(rb - ra) < 1e-12:
            continue
        if zc - za > 1e-12 and abs(ra + (rc - ra) * (zb - za) / (zc - za) - rb) < 1e-12:
            continue
        kept.append(levels[k])
    kept.append(levels[-1])
    return kept


# Profile corners sharper than this get separate vertex rows, so MuJoCo's vertex normals keep the
# rim of a can crisp instead of rounding it; gentler bends (a ball, a bowl) stay smooth.
SHARP_CORNER_RAD = math.radians(30.0)


def _dedup_closed(poly: np.ndarray) -> np.ndarray:
    keep = np.linalg.norm(poly - np.roll(poly, 1, axis=0), axis=1) > 1e-12
    return poly[keep] if keep.any() else poly[:1]


def revolve_surface(
    polygon: np.ndarray, n: int = N_SEGMENTS, phase: float = PHASE_RAD
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Textured surface of a closed (r, z) polygon revolved about z.

    Returns vertices (V, 3), faces (F, 3) and uv (V, 2): u runs once around, v along the profile.
    The seam column is duplicated so u can go from 0 to 1; edges on the axis make no faces.
    """
    poly = _dedup_closed(np.asarray(polygon, dtype=float))  # (m, 2)
    m = len(poly)
    edges = np.roll(poly, -1, axis=0) - poly  # (m, 2): edge i goes from vertex i to i + 1
    seg = np.linalg.norm(edges, axis=1)
    v_coord = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / max(seg.sum(), 1e-12)  # (m,)
    incoming = np.roll(edges, 1, axis=0)
    cos_turn = np.einsum("ij,ij->i", incoming, edges) / np.maximum(
        np.linalg.norm(incoming, axis=1) * seg, 1e-300
    )
    sharp = cos_turn < math.cos(SHARP_CORNER_RAD)  # (m,)
    # Rows of ring vertices: one per smooth vertex, two (in, out) per sharp one.
    row_in = np.cumsum(np.where(sharp, 2, 1)) - np.where(sharp, 2, 1)
    row_out = row_in + sharp
    rows = np.repeat(np.arange(m), np.where(sharp, 2, 1))  # profile vertex of each row
    s = ring_scale(2 * np.pi / n)
    a = phase + 2 * np.pi * np.arange(n + 1) / n  # (n + 1,)
    r, z = poly[rows, 0:1], poly[rows, 1:2]  # (R, 1)
    vertices = np.stack(
        [s * r * np.cos(a), s * r * np.sin(a), np.broadcast_to(z, (len(rows), n + 1))], axis=-1
    ).reshape(-1, 3)
    uv = np.stack(np.meshgrid(np.arange(n + 1) / n, v_coord[rows]), axis=-1).reshape(-1, 2)
    strips: list[np.ndarray] = []
    j = np.arange(n)
    for i in range(m):
        k = (i + 1) % m
        if poly[i, 0] == 0.0 and poly[k, 0] == 0.0:
            continue
        p, q = row_out[i] * (n + 1) + j, row_in[k] * (n + 1) + j
        strips.append(np.stack([p, q, q + 1], axis=1))
        strips.append(np.stack([p, q + 1, p + 1], axis=1))
    faces = np.concatenate(strips)
    tri = vertices[faces]  # (F, 3, 3)
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    faces = faces[area2 > 1e-14]
    if _signed_volume(vertices, faces) < 0:
        faces = faces[:, ::-1]
    return vertices, faces, uv


def sphere_polygon(radius_m: float, n_lat: int = 16, n: int = N_SEGMENTS) -> np.ndarray:
    """Semicircle profile (r, z) whose revolved polyhedron has exactly the sphere's volume."""
    theta = np.pi * np.arange(n_lat + 1) / n_lat
    r, z = np.sin(theta), -np.cos(theta)
    r[0] = r[-1] = 0.0
    unit_volume = sum(
        np.pi / 3 * (z[k + 1] - z[k]) * (r[k] ** 2 + r[k] * r[k + 1] + r[k + 1] ** 2)
        for k in range(n_lat)
    )
    c = radius_m * (4.0 / 3.0 * np.pi / unit_volume) ** (1.0 / 3.0)
    return np.stack([c * r, c * z], axis=1)


def sphere_solid(radius_m: float, n_lat: int = 16, n: int = N_SEGMENTS) -> trimesh.Trimesh:
    """Convex polyhedral ball of exactly 4/3 pi R^3 (the hull of its own revolved surface)."""
    vertices, _, _ = revolve_surface(sphere_polygon(radius_m, n_lat, n), n)
    return trimesh.convex.convex_hull(np.unique(np.round(vertices, 12), axis=0))


def box_piece(lo: Sequence[float], hi: Sequence[float]) -> trimesh.Trimesh:
    """Axis-aligned box between corners ``lo`` and ``hi``."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    rect = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return loft(np.column_stack([rect, [z0] * 4]), np.column_stack([rect, [z1] * 4]))


def box_surface(lo, hi) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box surface with 4 vertices per face, each face mapping the whole texture (uv 0..1)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    quads: list[np.ndarray] = []
    triangles: list[list[int]] = []
    uv: list[np.ndarray] = []
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    for axis in range(3):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        for side in (0, 1):
            corners = np.empty((4, 3))
            corners[:, axis] = (lo, hi)[side][axis]
            corners[:, u_ax] = lo[u_ax] + square[:, 0] * (hi - lo)[u_ax]
            corners[:, v_ax] = lo[v_ax] + square[:, 1] * (hi - lo)[v_ax]
            base = len(quads) * 4
            quads.append(corners)
            uv.append(square)
            triangles += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    vertices = np.vstack(quads)
    faces = np.array(triangles)
    # Orient each face outward individually: the face's normal must point away from the centre.
    centre = (lo + hi) / 2
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.einsum("ij,ij->i", normal, tri.mean(axis=1) - centre) < 0
    faces[inward] = faces[inward][:, ::-1]
    return vertices, faces, np.vstack(uv)


def arc_pieces(
    center: Sequence[float],
    r_in_m: float,
    r_out_m: float,
    phi0_rad: float,
    phi1_rad: float,
    half_width_m: float,
    n: int = 12,
) -> list[trimesh.Trimesh]:
    """Annular sector in the x-z plane around ``center``, extruded over y in +-half_width.

    Angles are measured from +x towards +z. The radii are enlarged like ring polygons, so the
    sector has exactly the area (phi1 - phi0) / 2 (r_out^2 - r_in^2); the end faces stay on the
    rays at phi0 and phi1 (a handle's ends lie flat on the plane through its centre).
    """
    if not 0 < r_in_m < r_out_m:
        raise ValueError(f"arc needs 0 < r_in < r_out, got {r_in_m}, {r_out_m}")
    delta = (phi1_rad - phi0_rad) / n
    s = ring_scale(delta)
    phi = phi0_rad + delta * np.arange(n + 1)
    cx, cy, cz = center
    pieces = []
    for k in range(n):

        def quad(y, k=k):
            pts = []
            for r, p in ((r_in_m, phi[k]), (r_out_m, phi[k]), (r_out_m, phi[k + 1]),
                         (r_in_m, phi[k + 1])):  # fmt: skip
                pts.append([cx + s * r * np.cos(p), cy + y, cz + s * r * np.sin(p)])
            return np.array(pts)

        pieces.append(loft(quad(-half_width_m), quad(half_width_m)))
    return pieces


def arc_surface(
    center: Sequence[float],
    r_in_m: float,
    r_out_m: float,
    phi0_rad: float,
    phi1_rad: float,
    half_width_m: float,
    n: int = 12,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Visual surface of :func:`arc_pieces`: four strips around the rectangular cross-section,
    smooth along the arc, sharp at its corners; the end faces (against the body) are left out.

    Returns vertices (V, 3), faces (F, 3), uv (V, 2) (u along the arc, v across each strip).
    """
    delta = (phi1_rad - phi0_rad) / n
    s = ring_scale(delta)
    phi = phi0_rad + delta * np.arange(n + 1)  # (n + 1,)
    corners = [(r_in_m, -half_width_m), (r_out_m, -half_width_m), (r_out_m, half_width_m),
               (r_in_m, half_width_m)]  # fmt: skip
    cx, cy, cz = center
    strip_vertices: list[np.ndarray] = []
    strip_faces: list[np.ndarray] = []
    uv: list[np.ndarray] = []
    for c in range(4):
        strip = []
        for rho, y in (corners[c], corners[(c + 1) % 4]):
            strip.append(np.stack([cx + s * rho * np.cos(phi), np.full(n + 1, cy + y),
                                   cz + s * rho * np.sin(phi)], axis=1))  # fmt: skip
        base = sum(len(v) for v in strip_vertices)
        strip_vertices.append(np.vstack(strip))  # (2 (n + 1), 3): edge a then edge b
        uv.append(np.column_stack([np.tile(np.arange(n + 1) / n, 2), np.repeat([0.0, 1.0], n + 1)]))
        k = np.arange(n)
        a, b = base + k, base + n + 1 + k
        strip_faces += [np.stack([a, a + 1, b + 1], axis=1), np.stack([a, b + 1, b], axis=1)]
    vertices, faces = np.vstack(strip_vertices), np.vstack(strip_faces)
    # Outward: away from the cross-section's centre line at the face's own angle.
    tri = vertices[faces]  # (F, 3, 3)
    centroid = tri.mean(axis=1)
    ang = np.arctan2(centroid[:, 2] - cz, centroid[:, 0] - cx)
    mid = s * (r_in_m + r_out_m) / 2
    axis_pt = np.stack([cx + mid * np.cos(ang), np.full(len(ang), cy), cz + mid * np.sin(ang)], 1)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.einsum("ij,ij->i", normal, centroid - axis_pt) < 0
    faces[inward] = faces[inward][:, ::-1]
    return vertices, faces, np.vstack(uv)


def rotation_to(axis: str) -> np.ndarray:
    """3x3 rotation taking the part's own z axis to the world ``axis`` ('x', 'y' or 'z')."""
    if axis == "z":
        return np.eye(3)
    if axis == "x":  # about y by +90 deg: z -> x, x -> -z
        return np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    if axis == "y":  # about x by -90 deg: z -> y, y -> -z
        return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    raise ValueError(f"axis must be 'x', 'y' or 'z', got {axis!r}")
