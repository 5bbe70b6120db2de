"""``masslift assets export``: a library as mesh files and a mass table, the folder importer's input.

Each object becomes ``<id>.obj``, the union of its visual meshes in the object frame (metres,
+z up), one closed surface without materials or textures, the way a scan arrives, and a row of ``masses.csv`` with the
columns of ``masslift.assets.folder_import`` (name, mesh, mass_kg, unit, up, category,
material, crush_force_n, friction): its id, true mass, labels and physical constants.
``masslift assets build --source folder --csv OUT/masses.csv --out LIB2`` imports them again
(CoACD hulls, one uniform density), keeping the ids, so that an object and its re-import run on
the same episodes of ``bench grasp``. What the round trip drops is what a scan lacks: the
per-part materials (so the centre of mass moves to the shape's centroid), the exact convex
parts (CoACD approximates them) and the generator's grasp hints.

An object that cannot be exported (no visual mesh, an unreadable file) is reported in
``export_report.json`` with the reason and skipped; the rest are written.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from masslift.assets.object_asset import ObjectAsset, load_library
from masslift.assets.writer import obj_text
from masslift.fileio import atomic_write_bytes, atomic_write_json, atomic_write_text

TABLE = "masses.csv"
REPORT = "export_report.json"
COLUMNS = ("name", "mesh", "mass_kg", "unit", "up", "category", "material", "crush_force_n",
           "friction")  # fmt: skip


def merged_mesh_obj(asset: ObjectAsset) -> bytes:
    """The union of the asset's visual meshes as one closed OBJ surface (object frame, metres):
    what a scanner sees, inner parts (contents) swallowed. ValueError naming the object and
    file when one is missing, holds no triangles or is no closed volume."""
    import trimesh

    if not asset.visual_meshes:
        raise ValueError(f"object {asset.id!r}: no visual meshes to export")
    parts = []
    for name in asset.visual_meshes:
        path = asset.folder / name
        try:
            mesh = trimesh.load(path, force="mesh", process=False)
        except (OSError, ValueError) as e:
            raise ValueError(f"object {asset.id!r}: cannot read {path} ({e})") from None
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"object {asset.id!r}: {path} holds no triangle mesh")
        # Positions only: merging the texture seams' duplicate vertices closes each part.
        part = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
        if len(part.faces) == 0 or not part.is_volume:
            raise ValueError(f"object {asset.id!r}: {path} is not a closed volume")
        parts.append(part)
    merged = parts[0] if len(parts) == 1 else trimesh.boolean.union(parts, engine="manifold")
    return obj_text(merged.vertices, merged.faces, None).encode()


def export_library(
    objects: Path, out: Path, categories: Sequence[str] | None = None
) -> dict[str, Any]:
    """Write ``<id>.obj`` per object (of ``categories``, or all) and ``masses.csv`` under
    ``out``; returns (and writes as ``export_report.json``) what was exported and skipped."""
    assets = load_library(objects)
    if categories:
        unknown = sorted(set(categories) - {a.category for a in assets})
        if unknown:
            raise ValueError(f"{objects}: no objects of categories {unknown}")
        assets = [a for a in assets if a.category in set(categories)]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows, skipped = [], []
    for asset in assets:
        try:
            data = merged_mesh_obj(asset)
        except ValueError as e:
            skipped.append({"id": asset.id, "reason": str(e)})
            continue
        atomic_write_bytes(out / f"{asset.id}.obj", data)
        rows.append(
            {
                "name": asset.id,
                "mesh": f"{asset.id}.obj",
                "mass_kg": repr(float(asset.mass_kg)),
                "unit": "m",
                "up": "+z",
                "category": asset.category,
                "material": asset.material,
                "crush_force_n": repr(float(asset.crush_force_n)),
                "friction": repr(float(asset.friction)),
            }
        )
    if not rows:
        raise ValueError(f"{objects}: no object could be exported ({skipped[0]['reason']})")
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / TABLE, text.getvalue())
    report = {"objects": str(objects), "exported": len(rows), "skipped": skipped}
    atomic_write_json(out / REPORT, report)
    return report
