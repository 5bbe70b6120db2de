"""Write one object folder: meshes, textures, MJCF and object.json.

Every importer and generator ends here, so the guarantees live in one place:
- the MJCF (written with ElementTree, full float precision; scenes are composed from it with
  ``mujoco.MjSpec``) compiles standalone, and its compiled body mass equals ``mass_kg`` (checked);
- visual geoms are group 2 without collision or mass, collision hulls group 3 without mass;
  the body's explicit ``<inertial>`` carries mass, centre of mass and full inertia;
- the folder appears atomically (built in a scratch directory and renamed);
- every float the record and the MJCF carry is rounded to ``SIG_DIGITS`` significant digits, so
  the same object gives the same bytes on every machine (see ``round_sig``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import mujoco
import numpy as np
import trimesh
from PIL import Image

from masslift.assets.massprops import SolidPart, check_inertia, mass_properties
from masslift.assets.object_asset import ASSET_MJCF, ObjectAsset, PartRecord
from masslift.assets.object_spec import COLLISION_GROUP, VISUAL_GROUP
from masslift.fileio import atomic_directory

MASS_RTOL = 1e-6
# The last bits of a computed float follow the machine's BLAS kernel and SIMD paths; 1e-10 of a
# value is far below anything the physics can feel, and well above that round-off.
SIG_DIGITS = 10


@dataclass(frozen=True)
class VisualPart:
    """A rendered surface. It need not be watertight; it never collides or carries mass."""

    name: str
    mesh: trimesh.Trimesh
    rgba: tuple[float, float, float, float]
    specular: float = 0.3
    shininess: float = 0.3
    reflectance: float = 0.0
    # (H, W, 3) uint8 image mapped with per-vertex UVs ``uv`` (V, 2); None for plain colour.
    texture_rgb: np.ndarray | None = None
    uv: np.ndarray | None = None


@dataclass(frozen=True)
class ObjectBuild:
    """Everything needed to write an object; mass properties are derived from ``solids``."""

    id: str
    source: str
    category: str
    friction: float
    crush_force_n: float
    solids: tuple[SolidPart, ...]
    visuals: tuple[VisualPart, ...]
    hulls: tuple[trimesh.Trimesh, ...]  # convex collision pieces, object frame
    decomposition: str
    provenance: Mapping[str, Any] = field(default_factory=dict)
    # Parts whose material is contents (a liquid) rather than the object's body.
    contents_parts: tuple[str, ...] = ()


def obj_text(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray | None) -> str:
    # A fixed float format makes the same geometry give the same bytes on every run.
    lines = [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in vertices]
    if uv is not None:
        lines += [f"vt {u:.6f} {v:.6f}" for u, v in uv]
        lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in faces + 1]
    else:
        lines += [f"f {a} {b} {c}" for a, b, c in faces + 1]
    return "\n".join(lines) + "\n"


def _png_bytes(image: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def _dominant_material(build: ObjectBuild, masses: tuple[float, ...]) -> str:
    body = [
        (m, p.material)
        for p, m in zip(build.solids, masses, strict=True)
        if p.name not in build.contents_parts
    ]
    return max(body or [(m, p.material) for p, m in zip(build.solids, masses, strict=True)])[1]


def round_sig(x: float, digits: int = SIG_DIGITS, scale: float | None = None) -> float:
    """``x`` rounded to ``digits`` significant digits of ``scale`` (default: of ``x`` itself).

    With a ``scale`` (an object's size for its centre of mass, its largest moment for its
    inertia), round-off noise around zero becomes 0.0. The rounding is done in exact decimal
    arithmetic, so it depends only on ``x``; it is idempotent, and -0.0 comes back as 0.0.
    """
    x = float(x)
    ref = abs(x if scale is None else float(scale))
    if not (math.isfinite(x) and math.isfinite(ref)) or ref == 0.0:
        return x + 0.0
    exponent = Decimal(ref).adjusted() - digits + 1
    units = round(Decimal(x).scaleb(-exponent))  # an int, half to even
    return float(Decimal(units).scaleb(exponent)) + 0.0


def round_floats(value: Any, digits: int = SIG_DIGITS) -> Any:
    """``value`` (nested dicts, lists and tuples) with every float passed through round_sig."""
    if isinstance(value, float):
        return round_sig(value, digits)
    if isinstance(value, Mapping):
        return {k: round_floats(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(round_floats(v, digits) for v in value)
    return value


def _fmt(values) -> str:
    # repr-precision floats: MjSpec.to_xml prints 6 significant digits, which would break the
    # "compiled mass equals mass_kg to 1e-6" guarantee.
    return " ".join(repr(float(v)) for v in np.atleast_1d(values))


def build_mjcf(build: ObjectBuild, asset: ObjectAsset) -> str:
    """The standalone MJCF text of the object, mesh files named as written by write_object."""
    root = ET.Element("mujoco", model=build.id)
    ET.SubElement(root, "compiler", angle="radian")
    assets = ET.SubElement(root, "asset")
    worldbody = ET.SubElement(root, "worldbody")
    body = ET.SubElement(worldbody, "body", name="object")
    ET.SubElement(body, "freejoint", name="object_joint")
    inertia = np.asarray(asset.inertia_kgm2)
    full = [
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    ]
    ET.SubElement(
        body, "inertial", pos=_fmt(asset.com_m), mass=_fmt(asset.mass_kg), fullinertia=_fmt(full)
    )
    for i, part in enumerate(build.visuals):
        # Visual meshes may be open surfaces; shell inertia keeps MuJoCo from rejecting them.
        ET.SubElement(
            assets, "mesh", name=f"visual_{i}", file=asset.visual_meshes[i], inertia="shell"
        )
        material = {
            "name": f"mat_{i}",
            "rgba": _fmt(part.rgba),
            "specular": _fmt(part.specular),
            "shininess": _fmt(part.shininess),
            "reflectance": _fmt(part.reflectance),
        }
        if part.texture_rgb is not None:
            ET.SubElement(assets, "texture", name=f"tex_{i}", type="2d", file=f"texture_{i}.png")
            material["texture"] = f"tex_{i}"
        ET.SubElement(assets, "material", attrib=material)
        ET.SubElement(
            body,
            "geom",
            name=f"visual_{i}",
            type="mesh",
            mesh=f"visual_{i}",
            material=f"mat_{i}",
            group=str(VISUAL_GROUP),
            contype="0",
            conaffinity="0",
            density="0",
        )
    for i, hull_file in enumerate(asset.collision_meshes):
        ET.SubElement(assets, "mesh", name=f"hull_{i}", file=hull_file)
        ET.SubElement(
            body,
            "geom",
            name=f"collision_{i}",
            type="mesh",
            mesh=f"hull_{i}",
            group=str(COLLISION_GROUP),
            density="0",
            friction=_fmt([asset.friction, 0.005, 0.0001]),
            rgba="0.5 0.5 0.5 1",
        )
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def write_object(build: ObjectBuild, out_dir: str | Path) -> ObjectAsset:
    """Write ``build`` to ``out_dir`` (replaced atomically) and return its loaded record."""
    out_dir = Path(out_dir)
    where = f"object {build.id!r}"
    if not build.hulls:
        raise ValueError(f"{where}: no collision hulls")
    props = mass_properties(list(build.solids))
    check_inertia(props.inertia_kgm2, where)
    bounds = np.array(
        [m.bounds for m in (*[s.mesh for s in build.solids], *[v.mesh for v in build.visuals])]
    )
    dims = [round_sig(x) for x in bounds[:, 1].max(axis=0) - bounds[:, 0].min(axis=0)]
    inertia_scale = float(np.abs(np.diag(props.inertia_kgm2)).max())
    com = [round_sig(x, scale=max(dims)) for x in props.com_m]
    # Products of inertia on the scale of the largest moment: their noise around 0 is 0.
    inertia = [
        [round_sig(x, scale=None if i == j else inertia_scale) for j, x in enumerate(row)]
        for i, row in enumerate(props.inertia_kgm2)
    ]
    parts = tuple(
        PartRecord(
            name=p.name,
            material=p.material,
            density_kg_m3=round_sig(p.density_kg_m3),
            volume_m3=round_sig(v),
            mass_kg=round_sig(m),
        )
        for p, v, m in zip(build.solids, props.part_volumes_m3, props.part_masses_kg, strict=True)
    )
    asset = ObjectAsset(
        id=build.id,
        source=build.source,
        category=build.category,
        material=_dominant_material(build, props.part_masses_kg),
        mass_kg=round_sig(props.mass_kg),
        dims_m=(dims[0], dims[1], dims[2]),
        friction=round_sig(build.friction),
        volume_m3=round_sig(props.volume_m3),
        com_m=(com[0], com[1], com[2]),
        inertia_kgm2=tuple((row[0], row[1], row[2]) for row in inertia),
        crush_force_n=round_sig(build.crush_force_n),
        visual_meshes=tuple(f"visual_{i}.obj" for i in range(len(build.visuals))),
        collision_meshes=tuple(f"hull_{i}.obj" for i in range(len(build.hulls))),
        decomposition=build.decomposition,
        parts=parts,
        provenance=round_floats(dict(build.provenance)),
    )
    with atomic_directory(out_dir) as tmp:
        for i, part in enumerate(build.visuals):
            uv = part.uv if part.texture_rgb is not None else None
            if uv is not None and len(uv) != len(part.mesh.vertices):
                raise ValueError(
                    f"{where}: visual {part.name!r} has {len(uv)} UVs for "
                    f"{len(part.mesh.vertices)} vertices"
                )
            # Plain writes inside the scratch folder: its rename is the commit point.
            (tmp / asset.visual_meshes[i]).write_text(
                obj_text(part.mesh.vertices, part.mesh.faces, uv)
            )
            if part.texture_rgb is not None:
                (tmp / f"texture_{i}.png").write_bytes(_png_bytes(part.texture_rgb))
        for i, hull in enumerate(build.hulls):
            (tmp / asset.collision_meshes[i]).write_text(obj_text(hull.vertices, hull.faces, None))
        (tmp / ASSET_MJCF).write_text(build_mjcf(build, asset))
        try:
            model = mujoco.MjModel.from_xml_path(str(tmp / ASSET_MJCF))
        except ValueError as e:
            raise ValueError(f"{where}: MJCF does not compile: {e}") from None
        verify_compiled_mass(model, asset)
        asset.save(tmp)
    return ObjectAsset.load(out_dir)


def verify_compiled_mass(model: mujoco.MjModel, asset: ObjectAsset) -> None:
    body_mass = float(model.body("object").mass[0])
    if abs(body_mass - asset.mass_kg) > MASS_RTOL * asset.mass_kg:
        raise RuntimeError(
            f"object {asset.id!r}: compiled body mass {body_mass!r} kg differs from "
            f"mass_kg {asset.mass_kg!r}"
        )
