"""Generic importer: a folder of meshes plus a CSV of labels (how users bring YCB or scans).

CSV columns (header row required, extra columns ignored)::

    name      object id: letters, digits, '.', '_', '-' (becomes the folder name)
    mesh      mesh file (.obj with .mtl/textures, .stl, .ply, .glb), relative to the CSV's folder
    mass_kg   measured mass in kilograms
    unit      optional: metres per mesh unit (a number) or m | cm | mm | in | ft; default m
    up        optional: the mesh axis that points up: +z (default), -z, +y, -y, +x, -x
    category  optional: free text, default "uncategorized"
    material  optional: a body material of masslift.assets.materials.MATERIALS, default "unknown"
    crush_force_n  optional: measured squeeze (N) that breaks it; default from material + category
    friction  optional: measured sliding friction against rubber pads; default the material's

A bad row is reported (row number, name, reason) and skipped; the other rows still import.
"""

from __future__ import annotations

import csv
import math
import re
from collections import Counter
from pathlib import Path

import numpy as np

from masslift.assets.mesh_files import MESH_SUFFIXES
from masslift.assets.mesh_import import ImportItem, canonical_rotation

REQUIRED_COLUMNS = ("name", "mesh", "mass_kg")
UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
# Each up axis with the front that makes the rotation the smallest one bringing it to +Z
# (so a Y-up glTF/scan keeps facing the viewer, whose canonical front is -Y).
UP_AXES = {
    "+z": ((0, 0, 1), (0, -1, 0)),
    "-z": ((0, 0, -1), (0, 1, 0)),
    "+y": ((0, 1, 0), (0, 0, 1)),
    "-y": ((0, -1, 0), (0, 0, -1)),
    "+x": ((1, 0, 0), (0, -1, 0)),
    "-x": ((-1, 0, 0), (0, -1, 0)),
}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


def parse_unit(text: str) -> float:
    """Metres per mesh unit from a number or a unit name; ValueError when neither."""
    text = text.strip().lower()
    if not text:
        return 1.0
    if text in UNITS_M:
        return UNITS_M[text]
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"unit {text!r} is neither a number nor one of {list(UNITS_M)}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"unit {text!r} must be a positive number of metres per mesh unit")
    return value


def parse_up(text: str) -> np.ndarray:
    """(3, 3) rotation that brings the named mesh axis (``+y``, ``-x``, ...) to +Z."""
    text = text.strip().lower() or "+z"
    key = text if text[0] in "+-" else f"+{text}"
    if key not in UP_AXES:
        raise ValueError(f"up {text!r} is not one of {list(UP_AXES)}")
    return canonical_rotation(*UP_AXES[key])


def _materials() -> frozenset[str]:
    """Materials a CSV may name: body materials (contents such as water cannot be a body)."""
    from masslift.assets.materials import MATERIALS

    return frozenset(name for name, m in MATERIALS.items() if not m.contents)


def row_to_item(row: dict[str, str], csv_dir: Path, materials: frozenset[str]) -> ImportItem:
    """One CSV row -> ImportItem; ValueError with the reason when the row is unusable."""
    name = (row.get("name") or "").strip()
    if not name:
        raise ValueError("name is empty")
    if not _NAME.match(name):
        raise ValueError(f"name {name!r} may only use letters, digits, '.', '_' and '-'")
    mesh = (row.get("mesh") or "").strip()
    if not mesh:
        raise ValueError("mesh is empty")
    mesh_path = (csv_dir / mesh).resolve()
    if mesh_path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"mesh {mesh!r}: unsupported format (use {', '.join(MESH_SUFFIXES)})")
    if not mesh_path.is_file():
        raise ValueError(f"mesh file {mesh_path} not found")
    mass_text = (row.get("mass_kg") or "").strip()
    if not mass_text:
        raise ValueError("mass_kg is empty")
    try:
        mass_kg = float(mass_text)
    except ValueError:
        raise ValueError(f"mass_kg {mass_text!r} is not a number") from None
    if not (math.isfinite(mass_kg) and mass_kg > 0):
        raise ValueError(f"mass_kg {mass_text!r} must be a positive number")
    crush = _optional_positive(row, "crush_force_n", upper=1e5)
    friction = _optional_positive(row, "friction", upper=2.0)
    scale_m = parse_unit(row.get("unit") or "")
    rotation = parse_up(row.get("up") or "")
    material = (row.get("material") or "").strip() or "unknown"
    if material not in materials:
        raise ValueError(f"material {material!r} is not one of {sorted(materials)}")
    return ImportItem(
        id=name,
        source="folder",
        mesh_path=mesh_path,
        mass_kg=mass_kg,
        category=(row.get("category") or "").strip() or "uncategorized",
        material=material,
        rotation=tuple((float(r[0]), float(r[1]), float(r[2])) for r in rotation),
        scale_m=scale_m,
        crush_force_n=crush,
        friction=friction,
        provenance={
            "folder_csv": {
                "mesh": mesh,
                "unit": (row.get("unit") or "").strip() or "m",
                "up": (row.get("up") or "").strip() or "+z",
            }
        },
    )


def _optional_positive(row: dict[str, str], column: str, upper: float) -> float | None:
    """An optional number in (0, upper] from ``column``; None when the cell is empty."""
    text = (row.get(column) or "").strip()
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{column} {text!r} is not a number") from None
    if not (math.isfinite(value) and 0 < value <= upper):
        raise ValueError(f"{column} {text!r} must be a number in (0, {upper:g}]")
    return value


def scan_folder(csv_path: str | Path) -> tuple[list[ImportItem], dict]:
    """Import jobs for the usable rows of ``csv_path``, and a report of the skipped ones."""
    csv_path = Path(csv_path)
    try:
        with open(csv_path, newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            columns = [c.strip() for c in (reader.fieldnames or ())]
            missing = [c for c in REQUIRED_COLUMNS if c not in columns]
            if missing:
                raise ValueError(f"{csv_path}: missing column(s) {', '.join(missing)}")
            rows = [{(k or "").strip(): (v or "") for k, v in r.items()} for r in reader]
    except FileNotFoundError:
        raise FileNotFoundError(f"{csv_path}: CSV file not found") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{csv_path}: not UTF-8 text ({e})") from None
    materials = _materials()
    items: list[ImportItem] = []
    skipped: list[dict] = []
    reasons: Counter[str] = Counter()
    seen: dict[str, int] = {}
    for lineno, row in enumerate(rows, start=2):  # line 1 is the header
        name = (row.get("name") or "").strip()
        try:
            item = row_to_item(row, csv_path.parent, materials)
            if item.id in seen:
                raise ValueError(f"name {item.id!r} already used on line {seen[item.id]}")
        except ValueError as e:
            skipped.append({"line": lineno, "name": name, "reason": str(e)})
            reasons[_reason_key(str(e))] += 1
            continue
        seen[item.id] = lineno
        items.append(item)
    report = {
        "source": "folder",
        "csv": str(csv_path),
        "rows_total": len(rows),
        "kept": len(items),
        "dropped": dict(sorted(reasons.items())),
        "skipped_rows": skipped,
    }
    return items, report


def _reason_key(message: str) -> str:
    """A short key for counting: the field the message is about."""
    field = message.split(" ", 1)[0]
    return (
        f"bad {field}"
        if field
        in ("name", "mesh", "mass_kg", "unit", "up", "material", "crush_force_n", "friction")
        else ("bad row")
    )
