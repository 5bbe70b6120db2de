"""Reading mesh files (OBJ with .mtl and textures, STL, PLY, GLB/glTF) into visual surfaces.

OBJ materials are parsed here rather than by trimesh, for two reasons: a ``map_Kd`` texture that
is missing must be an error that names the file (trimesh only logs it), and ShapeNetSem stores
``1 - opacity`` in the dissolve value ``d``, which the caller can ask to invert. trimesh still
reads the geometry and the per-vertex UVs; the material each surface uses is looked up by name.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from PIL import Image

from masslift.assets.writer import VisualPart

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf")
DEFAULT_RGBA = (0.6, 0.6, 0.6, 1.0)


@dataclass(frozen=True)
class MtlMaterial:
    """One .mtl material, as MuJoCo material values."""

    name: str
    rgba: tuple[float, float, float, float]
    specular: float
    shininess: float
    texture_path: Path | None


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise ValueError(f"{what}: file {path} not found") from None
    except OSError as e:
        raise ValueError(f"{what}: cannot read {path} ({e.strerror})") from None


def mtllibs(obj_path: Path, what: str) -> list[Path]:
    """The material libraries an OBJ file names (``mtllib`` lines), resolved next to it."""
    names = []
    for line in _read_text(obj_path, what).splitlines():
        if line.startswith("mtllib"):
            names.extend(line.split(maxsplit=1)[1:])
    return [obj_path.parent / n.strip() for n in names]


def _resolve_texture(name: str, mtl_path: Path, texture_dirs: Sequence[Path]) -> Path | None:
    rel = Path(name.replace("\\", "/"))
    for candidate in (mtl_path.parent / rel, *(Path(d) / rel.name for d in texture_dirs)):
        if candidate.is_file():
            return candidate
    return None


def parse_mtl(
    mtl_path: Path, *, invert_dissolve: bool, texture_dirs: Sequence[Path], what: str
) -> tuple[dict[str, MtlMaterial], int]:
    """Materials of an .mtl file and how many dissolve values were inverted.

    A ``map_Kd`` file that exists neither next to the .mtl nor in ``texture_dirs`` is an error.
    """
    raw: dict[str, dict[str, Any]] = {}
    current: dict[str, Any] | None = None
    inverted = 0
    for lineno, line in enumerate(_read_text(mtl_path, what).splitlines(), 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        key = parts[0].lower()
        if key == "newmtl":
            current = raw.setdefault(" ".join(parts[1:]), {})
            continue
        if current is None or len(parts) < 2:
            continue
        try:
            if key in ("kd", "ks"):
                current[key] = [float(x) for x in parts[1:4]]
            elif key in ("ns", "d", "tr"):
                current[key] = float(parts[1])
        except ValueError:
            raise ValueError(
                f"{what}: {mtl_path}:{lineno}: non-numeric value in {line!r}"
            ) from None
        if key == "map_kd":
            # Options such as `-s 1 1 1` precede the file name, which is the last token.
            current["map_kd"] = parts[-1]
    materials = {}
    for name, d in raw.items():
        kd = (d.get("kd", list(DEFAULT_RGBA[:3])) + [1.0, 1.0, 1.0])[:3]
        if "d" in d:
            alpha = 1.0 - d["d"] if invert_dissolve else d["d"]
            inverted += int(invert_dissolve)
        else:
            alpha = 1.0 - d["tr"] if "tr" in d else 1.0
        texture = None
        if "map_kd" in d:
            texture = _resolve_texture(d["map_kd"], mtl_path, texture_dirs)
            if texture is None:
                raise ValueError(
                    f"{what}: texture file {d['map_kd']!r} of material {name!r} in {mtl_path} "
                    f"not found (looked next to the .mtl and in {[str(p) for p in texture_dirs]})"
                )
        r, g, b, a = (float(np.clip(c, 0.0, 1.0)) for c in (*kd, alpha))
        rgba = (r, g, b, a)
        ks = d.get("ks", [0.3, 0.3, 0.3])
        materials[name] = MtlMaterial(
            name=name,
            rgba=rgba,
            specular=float(np.clip(np.mean(ks), 0.0, 1.0)),
            # OBJ's Ns spans 0..1000; MuJoCo's shininess 0..1.
            shininess=float(np.clip(d.get("ns", 300.0) / 1000.0, 0.0, 1.0)),
            texture_path=texture,
        )
    return materials, inverted


def _rgb_array(im: Image.Image, max_px: int) -> np.ndarray:
    """(H, W, 3) uint8, the longer side at most ``max_px`` (LANCZOS, deterministic)."""
    im = im.convert("RGB")
    if max(im.size) > max_px:
        ratio = max_px / max(im.size)
        size = (max(1, round(im.width * ratio)), max(1, round(im.height * ratio)))
        im = im.resize(size, Image.Resampling.LANCZOS)
    return np.asarray(im, dtype=np.uint8).copy()


def _texture_array(path: Path, max_px: int, what: str) -> np.ndarray:
    try:
        with Image.open(path) as im:
            return _rgb_array(im, max_px)
    except OSError as e:
        raise ValueError(f"{what}: texture {path} is unreadable ({e})") from None


def _visual_appearance(
    geom: trimesh.Trimesh, mtl: Mapping[str, MtlMaterial], max_px: int, what: str
) -> dict[str, Any]:
    """VisualPart keyword arguments (colour, texture, uv) for one loaded surface."""
    visual = geom.visual
    uv = getattr(visual, "uv", None)
    material = getattr(visual, "material", None)
    if isinstance(material, trimesh.visual.material.SimpleMaterial) and material.name in mtl:
        m = mtl[material.name]
        out = {"rgba": m.rgba, "specular": m.specular, "shininess": m.shininess}
        if m.texture_path is not None and uv is not None:
            out["texture_rgb"] = _texture_array(m.texture_path, max_px, what)
            out["uv"] = np.asarray(uv, dtype=float).copy()
        return out
    if isinstance(material, trimesh.visual.material.PBRMaterial):
        factor = material.baseColorFactor
        rgba = tuple(float(c) / 255.0 for c in factor) if factor is not None else (1.0,) * 4
        out = {"rgba": rgba}
        if material.roughnessFactor is not None:
            out["shininess"] = float(np.clip(1.0 - material.roughnessFactor, 0.0, 1.0))
        if material.baseColorTexture is not None and uv is not None:
            out["texture_rgb"] = _rgb_array(material.baseColorTexture, max_px)
            out["uv"] = np.asarray(uv, dtype=float).copy()
        return out
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind is not None:
        return {"rgba": tuple(float(c) / 255.0 for c in visual.main_color)}
    return {"rgba": DEFAULT_RGBA}


def _wants_texture(geom: trimesh.Trimesh, mtl: Mapping[str, MtlMaterial]) -> bool:
    material = getattr(geom.visual, "material", None)
    name = getattr(material, "name", None)
    return isinstance(name, str) and name in mtl and mtl[name].texture_path is not None


def load_surfaces(
    path: Path,
    *,
    what: str,
    invert_dissolve: bool = False,
    texture_dirs: Sequence[Path] = (),
    max_texture_px: int = 1024,
) -> tuple[list[VisualPart], dict[str, Any]]:
    """The file's surfaces (source frame, colours, textures) and notes for provenance.

    ``what`` names the object in error messages; every problem is a ValueError.
    """
    if not path.is_file():
        raise ValueError(f"{what}: mesh file {path} not found")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"{what}: {path.name}: unsupported mesh format (use {MESH_SUFFIXES})")
    mtl: dict[str, MtlMaterial] = {}
    notes: dict[str, Any] = {}
    if path.suffix.lower() == ".obj":
        inverted = 0
        for lib in mtllibs(path, what):
            if not lib.is_file():
                raise ValueError(
                    f"{what}: material library {lib} (mtllib of {path.name}) not found"
                )
            found, n = parse_mtl(
                lib,
                invert_dissolve=invert_dissolve,
                texture_dirs=texture_dirs,
                what=what,
            )
            mtl.update(found)
            inverted += n
        if invert_dissolve:
            notes["dissolve_values_inverted"] = inverted
    try:
        scene = trimesh.load(str(path), force="scene")
    except Exception as e:  # trimesh raises many types on malformed files
        raise ValueError(f"{what}: cannot read mesh {path} ({type(e).__name__}: {e})") from None
    if not isinstance(scene, trimesh.Scene):  # force="scene" always gives one
        raise TypeError(f"{what}: trimesh read {path} as a {type(scene).__name__}, not a Scene")
    geoms = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces) > 0]
    if not geoms:
        raise ValueError(f"{what}: mesh {path} has no triangles (empty or unreadable file)")
    visuals = []
    for i, g in enumerate(geoms):
        v = np.asarray(g.vertices, dtype=float)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{what}: mesh {path} has non-finite vertex coordinates")
        mesh = trimesh.Trimesh(v.copy(), np.asarray(g.faces).copy(), process=False)
        appearance = _visual_appearance(g, mtl, max_texture_px, what)
        if "texture_rgb" not in appearance and _wants_texture(g, mtl):
            notes.setdefault("textures_dropped_no_uv", []).append(f"surface_{i}")
        visuals.append(VisualPart(f"surface_{i}", mesh, **appearance))
    notes["surfaces"] = len(visuals)
    notes["textured_surfaces"] = sum(v.texture_rgb is not None for v in visuals)
    return visuals, notes
