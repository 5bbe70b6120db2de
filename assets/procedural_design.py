"""The design of a procedural object (pure data) and its realisation as meshes.

A :class:`Design` lists parts, each one material with a geometry given by a few numbers
(revolved levels, box corners, sphere radii, handle arc). Everything an object is follows from it:
mass properties from the parts' exact convex pieces, collision hulls, and textured visual surfaces.
Tests recompute volumes from these numbers in closed form, independently of the meshes.
"""

from __future__ import annotations

import colorsys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from masslift.assets.massprops import SolidPart
from masslift.assets.materials import TEXTURES, get_material
from masslift.assets.procedural_shapes import (
    arc_pieces,
    arc_surface,
    box_piece,
    box_surface,
    concat,
    envelope_levels,
    levels_polygon,
    revolve_surface,
    rotation_to,
    section_pieces,
    section_solid,
    sphere_polygon,
    sphere_solid,
)
from masslift.assets.textures import make_texture
from masslift.assets.writer import ObjectBuild, VisualPart

SHAPES = ("revolved", "box", "sphere", "arc")
COLLISION_MODES = ("parts", "envelope")
# Hollow walls are thickened inward to this radial thickness in the collision hulls only, so a
# finger pad pressed a few mm into a 0.4 mm paper wall still meets the wall from outside.
MIN_COLLISION_WALL_M = 0.002
# Each collision hull of a hollow wall covers this many of the 32 segments (11.25 deg each): half
# as many geoms, the outer surface exact, the inner chord at most r (1 - cos(11.25 deg)) = 1.9 % of
# r inside the true inner surface.
HULL_SPAN = 2


@dataclass(frozen=True)
class Look:
    """Sampled appearance of a part: colour, MuJoCo material values and a texture recipe."""

    rgb: tuple[float, float, float]
    alpha: float
    specular: float
    shininess: float
    reflectance: float
    texture: str
    texture_seed: int

    def __post_init__(self) -> None:
        values = (*self.rgb, self.alpha, self.specular, self.shininess, self.reflectance)
        if len(self.rgb) != 3 or not all(0.0 <= v <= 1.0 for v in values):
            raise ValueError(f"look: colour and material values must lie in [0, 1], got {self}")
        if self.texture not in TEXTURES:
            raise ValueError(f"look: texture {self.texture!r} not in {TEXTURES}")


@dataclass(frozen=True)
class PartDesign:
    """One material part. ``geometry`` keys depend on ``shape``:

    - revolved: levels ((z, r_in, r_out), ...), axis ('x'|'y'|'z'), origin (3,)
    - box: lo (3,), hi (3,)
    - sphere: center (3,), r_out, r_in (0 for a solid ball)
    - arc: center (3,), r_in, r_out, phi0, phi1, half_width (annular sector in x-z, extruded in y)
    """

    name: str
    material: str
    density_kg_m3: float
    shape: str
    geometry: Mapping[str, Any]
    look: Look
    contents: bool = False
    visible: bool = True

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"part {self.name!r}: shape {self.shape!r} not in {SHAPES}")
        if not self.density_kg_m3 > 0:
            raise ValueError(f"part {self.name!r}: density must be positive")
        get_material(self.material)


@dataclass(frozen=True)
class SurfaceDesign:
    """A visual-only surface (e.g. the outside of a carton whose walls are separate parts)."""

    name: str
    shape: str  # "box" | "revolved"
    geometry: Mapping[str, Any]
    look: Look


@dataclass(frozen=True)
class Design:
    """A complete procedural object before any file is written."""

    category: str
    material: str  # the grasped/outer body material (friction and crush force come from it)
    parts: tuple[PartDesign, ...]
    collision: str  # "parts": the parts' own convex pieces; "envelope": the outer silhouette
    friction: float
    crush_force_n: float
    wall_thickness_m: float | None  # None for solid objects
    fill_fraction: float  # contents height / inner height, 0 when empty
    params: Mapping[str, Any] = field(default_factory=dict)  # headline dims, grasp hints
    surfaces: tuple[SurfaceDesign, ...] = ()

    def __post_init__(self) -> None:
        if self.collision not in COLLISION_MODES:
            raise ValueError(f"collision {self.collision!r} not in {COLLISION_MODES}")
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.category}: duplicate part names {names}")
        if not any(not p.contents for p in self.parts):
            raise ValueError(f"{self.category}: no body part")


# ----------------------------------------------------------------------------- sampling helpers


def uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A float drawn uniformly from [lo, hi]."""
    return float(rng.uniform(lo, hi))


def log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A float whose logarithm is uniform: sizes spread evenly over scales."""
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def pick(rng: np.random.Generator, table: Mapping[str, Any]) -> tuple[str, Any]:
    """A (key, row) of ``table`` whose rows start with a weight; keys are tried in order."""
    keys = list(table)
    weights = np.array([float(table[k][0]) for k in keys])
    key = keys[int(rng.choice(len(keys), p=weights / weights.sum()))]
    return key, table[key]


def sample_look(
    rng: np.random.Generator, material: str, texture: str | None = None, **hsv: tuple
) -> Look:
    """Appearance drawn from the material's ranges; ``texture``/``hsv_lo``/``hsv_hi`` override."""
    app = get_material(material).appearance
    lo = np.asarray(hsv.get("hsv_lo", app.hsv_lo))
    hi = np.asarray(hsv.get("hsv_hi", app.hsv_hi))
    h, s, v = lo + (hi - lo) * rng.random(3)
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, s, v)
    return Look(
        rgb=(float(r), float(g), float(b)),
        alpha=uniform(rng, *app.alpha),
        specular=uniform(rng, *app.specular),
        shininess=uniform(rng, *app.shininess),
        reflectance=uniform(rng, *app.reflectance),
        texture=texture or app.texture,
        texture_seed=int(rng.integers(0, 2**62)),
    )


def density(rng: np.random.Generator, material: str) -> float:
    """A per-object density drawn from the material's range (real pine varies, so do we)."""
    return uniform(rng, *get_material(material).density_range_kg_m3)


def part(
    rng: np.random.Generator,
    name: str,
    material: str,
    shape: str,
    geometry: Mapping[str, Any],
    look: Look | None = None,
    *,
    contents: bool = False,
    visible: bool = True,
) -> PartDesign:
    """A part with density and (unless given) appearance drawn for its material."""
    return PartDesign(
        name=name,
        material=material,
        density_kg_m3=density(rng, material),
        shape=shape,
        geometry=dict(geometry),
        look=look if look is not None else sample_look(rng, material),
        contents=contents,
        visible=visible,
    )


def revolved(levels: Sequence[Sequence[float]], axis: str = "z", origin=(0.0, 0.0, 0.0)) -> dict:
    """Geometry of a revolved part (levels as plain float tuples, JSON-friendly)."""
    return {
        "levels": tuple(tuple(float(x) for x in lv) for lv in levels),
        "axis": axis,
        "origin": tuple(float(x) for x in origin),
    }


def box(lo: Sequence[float], hi: Sequence[float]) -> dict:
    """Geometry of an axis-aligned box part."""
    return {"lo": tuple(float(x) for x in lo), "hi": tuple(float(x) for x in hi)}


# ----------------------------------------------------------------------------- realisation


def _place(vertices: np.ndarray, geometry: Mapping[str, Any]) -> np.ndarray:
    rot = rotation_to(geometry.get("axis", "z"))
    # einsum, not @: a BLAS product's last bits depend on the machine's kernel.
    return np.einsum("ij,kj->ik", vertices, rot) + np.asarray(
        geometry.get("origin", (0.0, 0.0, 0.0))
    )


def _placed(mesh: trimesh.Trimesh, geometry: Mapping[str, Any]) -> trimesh.Trimesh:
    return trimesh.Trimesh(_place(mesh.vertices, geometry), mesh.faces.copy(), process=False)


def part_pieces(p: PartDesign, min_wall_m: float = 0.0, span: int = 1) -> list[trimesh.Trimesh]:
    """The convex pieces that exactly tile the part (with the defaults; hollow spheres have none).

    ``min_wall_m`` and ``span`` coarsen hollow revolved walls for collision (see section_pieces).
    """
    g = p.geometry
    if p.shape == "revolved":
        what = f"part {p.name!r}"
        pieces = section_pieces(g["levels"], min_wall_m=min_wall_m, span=span, what=what)
        return [_placed(m, g) for m in pieces]
    if p.shape == "box":
        return [box_piece(g["lo"], g["hi"])]
    if p.shape == "sphere":
        if g["r_in"] > 0:
            raise ValueError(f"part {p.name!r}: a hollow sphere is not a union of convex pieces")
        return [_sphere(g["r_out"], g["center"])]
    if p.shape == "arc":
        return arc_pieces(g["center"], g["r_in"], g["r_out"], g["phi0"], g["phi1"], g["half_width"])
    raise ValueError(f"part {p.name!r}: unknown shape {p.shape!r}")


def _sphere(radius: float, center) -> trimesh.Trimesh:
    mesh = sphere_solid(radius)
    return trimesh.Trimesh(mesh.vertices + np.asarray(center), mesh.faces, process=False)


def solid_mesh(p: PartDesign) -> trimesh.Trimesh:
    """The part as one watertight mesh (disjoint closed pieces), for mass properties."""
    g = p.geometry
    if p.shape == "sphere" and g["r_in"] > 0:
        outer, inner = _sphere(g["r_out"], g["center"]), _sphere(g["r_in"], g["center"])
        inner = trimesh.Trimesh(inner.vertices, inner.faces[:, ::-1], process=False)
        return concat([outer, inner])  # outer surface plus the inside-out cavity: a shell
    if p.shape == "revolved":
        return _placed(section_solid(g["levels"], what=f"part {p.name!r}"), g)
    return concat(part_pieces(p))


def surface(p: PartDesign | SurfaceDesign) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Visual surface of a part: vertices (V, 3), faces (F, 3), uv (V, 2)."""
    g = p.geometry
    if p.shape == "revolved":
        v, f, uv = revolve_surface(levels_polygon(g["levels"]))
        return _place(v, g), f, uv
    if p.shape == "box":
        return box_surface(g["lo"], g["hi"])
    if p.shape == "sphere":
        v, f, uv = revolve_surface(sphere_polygon(g["r_out"]))
        return v + np.asarray(g["center"]), f, uv
    return arc_surface(g["center"], g["r_in"], g["r_out"], g["phi0"], g["phi1"], g["half_width"])


def collision_hulls(design: Design) -> list[trimesh.Trimesh]:
    """Convex collision pieces: the body parts' own pieces, or the outer envelope."""
    body = [p for p in design.parts if not p.contents]
    if design.collision == "parts":
        hulls = []
        for p in body:
            if p.shape == "sphere":
                hulls.append(_sphere(p.geometry["r_out"], p.geometry["center"]))
            else:
                hulls.extend(part_pieces(p, MIN_COLLISION_WALL_M, HULL_SPAN))
        return hulls
    shapes = {p.shape for p in body}
    if shapes == {"revolved"}:
        frames = {(p.geometry["axis"], tuple(p.geometry["origin"])) for p in body}
        if len(frames) != 1:
            raise ValueError(f"{design.category}: envelope needs coaxial revolved parts")
        levels = envelope_levels([p.geometry["levels"] for p in body], design.category)
        return [_placed(m, body[0].geometry) for m in section_pieces(levels)]
    if shapes == {"box"}:
        lo = np.min([p.geometry["lo"] for p in body], axis=0)
        hi = np.max([p.geometry["hi"] for p in body], axis=0)
        return [box_piece(lo, hi)]
    if shapes == {"sphere"} and len(body) == 1:
        return [_sphere(body[0].geometry["r_out"], body[0].geometry["center"])]
    raise ValueError(f"{design.category}: no envelope for part shapes {sorted(shapes)}")


def _visual(name: str, p: PartDesign | SurfaceDesign, offset: np.ndarray) -> VisualPart:
    vertices, faces, uv = surface(p)
    look = p.look
    texture = make_texture(look.texture, look.texture_seed, look.rgb)
    # A textured material multiplies the texture by rgba: keep rgba white but for alpha.
    rgba = (1.0, 1.0, 1.0, look.alpha) if texture is not None else (*look.rgb, look.alpha)
    return VisualPart(
        name=name,
        mesh=trimesh.Trimesh(vertices + offset, faces, process=False),
        rgba=rgba,
        specular=look.specular,
        shininess=look.shininess,
        reflectance=look.reflectance,
        texture_rgb=texture,
        uv=uv if texture is not None else None,
    )


def _moved(mesh: trimesh.Trimesh, offset: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(mesh.vertices + offset, mesh.faces.copy(), process=False)


def design_solids(design: Design) -> list[SolidPart]:
    """Mass-carrying solids in the design frame (before centring)."""
    return [SolidPart(p.name, solid_mesh(p), p.material, p.density_kg_m3) for p in design.parts]


def design_bounds(solids: Sequence[SolidPart]) -> np.ndarray:
    """(2, 3) axis-aligned bounds of the solids."""
    b = np.array([s.mesh.bounds for s in solids])  # (P, 2, 3)
    return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def design_to_build(
    design: Design, object_id: str, provenance: Mapping[str, Any] | None = None
) -> ObjectBuild:
    """The writer's ObjectBuild, centred on its bounding box (object frame: +Z up)."""
    solids = design_solids(design)
    bounds = design_bounds(solids)
    offset = -(bounds[0] + bounds[1]) / 2
    visuals = [_visual(p.name, p, offset) for p in design.parts if p.visible]
    visuals += [_visual(s.name, s, offset) for s in design.surfaces]
    return ObjectBuild(
        id=object_id,
        source="procedural",
        category=design.category,
        friction=design.friction,
        crush_force_n=design.crush_force_n,
        solids=tuple(
            SolidPart(s.name, _moved(s.mesh, offset), s.material, s.density_kg_m3) for s in solids
        ),
        visuals=tuple(visuals),
        hulls=tuple(_moved(h, offset) for h in collision_hulls(design)),
        decomposition="exact-convex-parts",
        provenance={
            **(provenance or {}),
            **design_record(design),
            "frame_offset_m": [float(x) for x in offset],
        },
        contents_parts=tuple(p.name for p in design.parts if p.contents),
    )


def design_record(design: Design) -> dict[str, Any]:
    """JSON-friendly summary of the design (kept in object.json provenance)."""
    return {
        "category": design.category,
        "body_material": design.material,
        "collision": design.collision,
        "collision_min_wall_m": MIN_COLLISION_WALL_M if design.collision == "parts" else None,
        "collision_wall_span": HULL_SPAN if design.collision == "parts" else None,
        "wall_thickness_m": design.wall_thickness_m,
        "fill_fraction": design.fill_fraction,
        "params": dict(design.params),
        "parts": [
            {
                "name": p.name,
                "material": p.material,
                "density_kg_m3": p.density_kg_m3,
                "shape": p.shape,
                "geometry": dict(p.geometry),
                "contents": p.contents,
            }
            for p in design.parts
        ],
    }
