"""Turn one imported mesh file (OBJ/STL/PLY/GLB) with a mass label into an object folder.

Shared by the ShapeNetSem and the folder+CSV importers. The steps:

1. load the file's surfaces with their colours and textures (OBJ materials are read from the
   ``.mtl`` here, not by trimesh, so that missing textures are an error and ShapeNetSem's
   inverted dissolve values can be fixed);
2. rotate into the canonical frame (+Z up, -Y front), scale to metres, centre on the box;
3. collision pieces: the mesh itself when it is convex, else CoACD (cached, with fallback);
4. mass properties from one uniform density that makes the mass equal the label exactly:
   over the mesh when it is watertight, else over the convex pieces (only when the source's
   ``open_meshes`` policy is "hulls"; "reject" skips open meshes).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from masslift.assets.decompose import DecomposeConfig, decompose
from masslift.assets.massprops import SolidPart
from masslift.assets.mesh_files import load_surfaces, mtllibs, parse_mtl
from masslift.assets.object_asset import ObjectAsset
from masslift.assets.writer import ObjectBuild, VisualPart, write_object

OPEN_MESH_POLICIES = ("hulls", "reject")
# ShapeNetSem meshes are CAD surfaces that are almost never closed, and its weight label comes
# from ShapeNet's own voxelisation, so open meshes get their mass spread over the convex pieces.
# A user's scan or YCB mesh should be closed; an open one usually means a broken export.
DEFAULT_OPEN_MESHES = {"shapenetsem": "hulls", "folder": "reject"}


@dataclass(frozen=True)
class ImportSettings:
    """How imported meshes become objects (the same for every object of a batch)."""

    decompose: DecomposeConfig = field(default_factory=DecomposeConfig)
    open_meshes: str | None = None  # OPEN_MESH_POLICIES; None: DEFAULT_OPEN_MESHES[source]
    max_texture_px: int = 1024  # longer texture sides are downscaled (PNG size, render memory)
    # A density outside this range means a wrong unit or label, not a real object.
    density_range_kg_m3: tuple[float, float] = (1.0, 25000.0)
    # Allowed |extent - expected_extent| per axis, as a fraction of the largest expected side;
    # a larger gap means a wrong up/front/unit, i.e. the object would be rotated or mis-scaled.
    extent_rtol: float = 0.05

    def __post_init__(self) -> None:
        if self.open_meshes is not None and self.open_meshes not in OPEN_MESH_POLICIES:
            raise ValueError(f"open_meshes {self.open_meshes!r} not in {OPEN_MESH_POLICIES}")
        if self.max_texture_px < 1:
            raise ValueError(f"max_texture_px must be >= 1, got {self.max_texture_px}")
        lo, hi = self.density_range_kg_m3
        if not (0 < lo < hi):
            raise ValueError(f"density_range_kg_m3 must be 0 < lo < hi, got {(lo, hi)}")
        if not (self.extent_rtol > 0):
            raise ValueError(f"extent_rtol must be positive, got {self.extent_rtol!r}")

    def open_mesh_policy(self, source: str) -> str:
        return self.open_meshes or DEFAULT_OPEN_MESHES[source]


@dataclass(frozen=True)
class ImportItem:
    """One mesh file to import and its labels; picklable, so it can be a batch job."""

    id: str
    source: str  # "shapenetsem" or "folder"
    mesh_path: Path
    mass_kg: float
    category: str
    material: str
    rotation: tuple[tuple[float, float, float], ...]  # (3, 3) source frame -> canonical frame
    scale_m: float  # metres per source unit
    invert_dissolve: bool = False  # ShapeNetSem .mtl files store 1 - opacity in `d`
    texture_dirs: tuple[Path, ...] = ()  # extra folders searched for map_Kd files
    # Box extents the source says the aligned, scaled mesh has (ShapeNetSem aligned.dims).
    expected_extent_m: tuple[float, float, float] | None = None
    # Measured values that override the material's model when the source has them.
    crush_force_n: float | None = None
    friction: float | None = None
    provenance: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"object {self.id!r}"
        if not self.id or "/" in self.id:
            raise ValueError(f"{where}: id must be a non-empty name without '/'")
        if self.source not in DEFAULT_OPEN_MESHES:
            raise ValueError(f"{where}: source {self.source!r} not in {tuple(DEFAULT_OPEN_MESHES)}")
        for name in ("mass_kg", "scale_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{where}: {name} must be a positive finite number, got {value!r}")
        for name in ("crush_force_n", "friction"):
            value = getattr(self, name)
            if value is not None and not (
                isinstance(value, int | float) and math.isfinite(value) and value > 0
            ):
                raise ValueError(f"{where}: {name} must be a positive finite number, got {value!r}")
        rotation = np.asarray(self.rotation, dtype=float)
        if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
            raise ValueError(f"{where}: rotation must be a 3x3 rotation matrix")


def canonical_rotation(up: Sequence[float], front: Sequence[float]) -> np.ndarray:
    """(3, 3) rotation taking ``up`` to +Z and ``front`` to -Y (X right, Y back, Z up).

    ``front`` is made orthogonal to ``up`` first (annotations are often slightly off).
    """
    u = np.asarray(up, dtype=float)
    f = np.asarray(front, dtype=float)
    if (
        u.shape != (3,)
        or f.shape != (3,)
        or not (np.all(np.isfinite(u)) and np.all(np.isfinite(f)))
    ):
        raise ValueError(f"up {tuple(up)} and front {tuple(front)} must be 3 finite numbers each")
    if np.linalg.norm(u) < 1e-9 or np.linalg.norm(f) < 1e-9:
        raise ValueError(f"up {tuple(up)} and front {tuple(front)} must be non-zero vectors")
    u = u / np.linalg.norm(u)
    f = f - np.dot(f, u) * u
    if np.linalg.norm(f) < 1e-6:
        raise ValueError(f"front {tuple(front)} is parallel to up {tuple(up)}")
    f = f / np.linalg.norm(f)
    back = -f
    right = np.cross(back, u)  # X = Y x Z in a right-handed frame
    return np.stack([right, back, u]) + 0.0  # + 0.0 turns -0.0 into 0.0 (cleaner JSON)


def input_files(item: ImportItem) -> list[Path]:
    """The mesh file and the .mtl/texture files it references (for job keys); no errors."""
    files = [item.mesh_path]
    if item.mesh_path.suffix.lower() != ".obj" or not item.mesh_path.is_file():
        return files
    try:
        for mtl in mtllibs(item.mesh_path, item.id):
            files.append(mtl)
            if mtl.is_file():
                for m in parse_mtl(
                    mtl, invert_dissolve=False, texture_dirs=item.texture_dirs, what=item.id
                )[0].values():
                    if m.texture_path is not None:
                        files.append(m.texture_path)
    except ValueError:
        pass  # the import itself reports it
    return files


def _transformed(part: VisualPart, matrix: np.ndarray, offset: np.ndarray) -> VisualPart:
    # einsum, not @: a BLAS product's last bits depend on the machine's kernel.
    vertices = np.einsum("ij,kj->ik", part.mesh.vertices, matrix) - offset
    mesh = trimesh.Trimesh(vertices, part.mesh.faces.copy(), process=False)
    return VisualPart(
        part.name,
        mesh,
        part.rgba,
        part.specular,
        part.shininess,
        part.reflectance,
        part.texture_rgb,
        part.uv,
    )


def _clip_to_box(
    hulls: Sequence[trimesh.Trimesh], bounds: np.ndarray
) -> tuple[trimesh.Trimesh, ...]:
    """Each convex piece intersected with the surface's box (still convex).

    CoACD remeshes open or non-manifold input before cutting, which inflates the pieces by up to
    a voxel; clipping keeps the object's box (dims_m, the frame's centring, ShapeNetSem's
    aligned.dims) that of the visible surface.
    """
    box = trimesh.creation.box(bounds=bounds)
    clipped = []
    for hull in hulls:
        if np.all(hull.bounds[0] >= bounds[0]) and np.all(hull.bounds[1] <= bounds[1]):
            clipped.append(hull)
            continue
        piece = trimesh.boolean.intersection([hull, box], engine="manifold")
        if len(piece.faces) >= 4 and piece.is_watertight and piece.volume > 0:
            clipped.append(piece.convex_hull)  # exact already; re-hull drops sliver triangles
    return tuple(clipped) or tuple(hulls)


def _closed_pieces(hulls: Sequence[trimesh.Trimesh], what: str) -> list[trimesh.Trimesh]:
    """Each collision piece as a closed solid, so that its volume is defined.

    CoACD's pieces of an open or thin scan are not always closed (duplicate or dropped
    triangles); the convex hull of each is the solid MuJoCo collides with anyway. Pieces with
    no volume (flat slivers) carry no mass and are left out.
    """
    closed = []
    for hull in hulls:
        try:
            piece = hull if hull.is_watertight and hull.volume > 0 else hull.convex_hull
        except (RuntimeError, ValueError):  # qhull: flat or fewer than 4 points
            continue
        if piece.is_watertight and piece.volume > 1e-12:
            closed.append(piece)
    if not closed:
        raise ValueError(f"{what}: no collision piece of the open mesh encloses a volume")
    return closed


def _union_bounds(meshes: Sequence[trimesh.Trimesh]) -> np.ndarray:
    b = np.array([m.bounds for m in meshes])  # (M, 2, 3)
    return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def build_import(item: ImportItem, settings: ImportSettings) -> ObjectBuild:
    """The ObjectBuild of ``item`` (see the module docstring); ValueError says why not."""
    from masslift.assets.materials import MATERIALS, crush_force_n

    what = f"object {item.id!r}"
    if item.material not in MATERIALS:
        raise ValueError(f"{what}: unknown material {item.material!r}")
    visuals, notes = load_surfaces(
        item.mesh_path,
        what=what,
        invert_dissolve=item.invert_dissolve,
        texture_dirs=item.texture_dirs,
        max_texture_px=settings.max_texture_px,
    )
    matrix = float(item.scale_m) * np.asarray(item.rotation, dtype=float)
    raw = [_transformed(v, matrix, np.zeros(3)) for v in visuals]
    lo, hi = _union_bounds([v.mesh for v in raw])
    extent_m = hi - lo
    if np.any(extent_m <= 1e-6):
        raise ValueError(f"{what}: mesh is flat or degenerate (extent {extent_m.tolist()} m)")
    if item.expected_extent_m is not None:
        expected = np.asarray(item.expected_extent_m, dtype=float)
        if np.any(np.abs(extent_m - expected) > settings.extent_rtol * expected.max()):
            raise ValueError(
                f"{what}: aligned mesh extent {np.round(extent_m, 4).tolist()} m differs from "
                f"the expected {np.round(expected, 4).tolist()} m (wrong up/front or unit?)"
            )
    visuals = [_transformed(v, np.eye(3), (lo + hi) / 2) for v in raw]
    # Geometry only: merging coincident vertices reveals whether the surfaces close up.
    geometry = trimesh.util.concatenate([v.mesh for v in visuals])
    geometry = trimesh.Trimesh(geometry.vertices, geometry.faces, process=True)
    geometry.merge_vertices()
    watertight = bool(geometry.is_watertight and geometry.is_winding_consistent)
    if watertight and geometry.volume <= 0:
        raise ValueError(
            f"{what}: mesh volume is {geometry.volume:g} m^3 (inverted faces or degenerate)"
        )
    policy = settings.open_mesh_policy(item.source)
    if not watertight and policy == "reject":
        raise ValueError(
            f"{what}: mesh is not watertight, its volume is undefined "
            f"(open meshes are rejected for source {item.source!r}; --open-meshes hulls "
            "spreads the mass over the convex collision pieces instead)"
        )
    hulls: tuple[trimesh.Trimesh, ...]
    if watertight and geometry.is_convex:
        hulls, decomposition = (geometry,), None
        method = "exact-convex-parts"
    else:
        decomposition = decompose(geometry, settings.decompose, what)
        hulls = _clip_to_box(decomposition.hulls, geometry.bounds)
        method = decomposition.method
    if watertight:
        solid_meshes, mass_model = [geometry], "uniform density over the watertight mesh"
    else:
        solid_meshes = _closed_pieces(hulls, what)
        mass_model = "uniform density over the convex collision pieces (mesh is not watertight)"
    volume_m3 = float(sum(m.volume for m in solid_meshes))
    density = item.mass_kg / volume_m3
    d_lo, d_hi = settings.density_range_kg_m3
    if not (d_lo <= density <= d_hi):
        raise ValueError(
            f"{what}: mass {item.mass_kg:g} kg over volume {volume_m3:.3g} m^3 gives density "
            f"{density:.3g} kg/m^3, outside [{d_lo:g}, {d_hi:g}] (wrong unit or mass label?)"
        )
    solids = tuple(
        SolidPart(f"solid_{i}", m, item.material, density) for i, m in enumerate(solid_meshes)
    )
    provenance = {
        **dict(item.provenance),
        **notes,
        "importer": "masslift.assets.mesh_import",
        "mesh_file": item.mesh_path.name,
        "label_mass_kg": item.mass_kg,
        "scale_m_per_unit": float(item.scale_m),
        "rotation_to_canonical": np.asarray(item.rotation, dtype=float).tolist(),
        "source_extent_m": extent_m.tolist(),
        "watertight": watertight,
        "mass_model": mass_model,
        "open_mesh_policy": policy,
        "density_kg_m3": density,
        "decomposition": decomposition.provenance() if decomposition else {"method": method},
        "coacd_params": asdict(settings.decompose.coacd),
    }
    return ObjectBuild(
        id=item.id,
        source=item.source,
        category=item.category,
        friction=float(
            MATERIALS[item.material].friction if item.friction is None else item.friction
        ),
        crush_force_n=float(
            crush_force_n(item.material, item.category)
            if item.crush_force_n is None
            else item.crush_force_n
        ),
        solids=solids,
        visuals=tuple(visuals),
        hulls=hulls,
        decomposition=method,
        provenance=provenance,
    )


def import_object(item: ImportItem, out_dir: str | Path, settings: ImportSettings) -> ObjectAsset:
    """Build ``item`` and write its folder (atomically) to ``out_dir``."""
    return write_object(build_import(item, settings), out_dir)
