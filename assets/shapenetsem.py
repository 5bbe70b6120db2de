"""ShapeNetSem importer: metadata.csv rows with a weight and a unit become import jobs.

Layout (as distributed): ``<root>/metadata.csv``, ``<root>/models-OBJ/models/<hash>.obj`` with
``<hash>.mtl``, textures under ``<root>/models-textures/textures/`` (or next to the .mtl).

Conventions. The ShapeNetSem README defines ``up``/``front`` as "normalized vector in original
model space coordinates", ``unit`` as the "scale unit converting model virtual units to meters"
and ``aligned.dims`` as the dimensions "after rescaling to meters and upright-front realignment
(X-right, Y-back, Z-up)". The ShapeNet toolkit (smartscenes/sstk, ``client/js/lib/Constants.js``)
uses ``defaultModelUp = (0, 0, 1)`` and ``defaultModelFront = (0, -1, 0)`` for models without
an annotation. The metadata file itself shows two deviations from the README, which
``tests/assets/test_shapenetsem.py`` checks on the real file:

- ``aligned.dims`` are centimetres (docs/paper_notes.md, "ShapeNetSem metadata"), and their
  order is (right, up, depth): the middle value is the height (bottles and vases are longest
  there, plates and bowls shortest, annotated or not) and TVs are wide in the first value and
  thin in the last, whatever their ``front``. So in our frame the expected box is
  (dims[0], dims[2], dims[1]) / 100 m.
- Vectors are written ``0\\,0\\,1``; an empty ``up``/``front`` means the default above.

Our canonical frame is +Z up, -Y front (X right, Y back): the mesh is rotated by its up/front,
scaled by ``unit`` and centred on its bounding box, and its box must then match ``aligned.dims``
(a mismatch means a wrong orientation or unit; the object is skipped with both boxes in the
message). ``.mtl`` dissolve values are inverted in ShapeNetSem (``d 0`` means opaque; see
docs/paper_notes.md, "ShapeNetSem metadata") and are read as ``1 - d``.
"""

from __future__ import annotations

import csv
import math
import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from masslift.assets.mesh_import import ImportItem, canonical_rotation

DEFAULT_UP = (0.0, 0.0, 1.0)
DEFAULT_FRONT = (0.0, -1.0, 0.0)
# Graspable by a parallel gripper: 5 g to 5 kg (most rows are furniture).
DEFAULT_MASS_RANGE_KG = (0.005, 5.0)
REQUIRED_COLUMNS = ("fullId", "category", "up", "front", "unit", "aligned.dims", "weight")
_HASH = re.compile(r"^wss\.([0-9a-zA-Z]+)$")
MAX_EXAMPLES = 5


@dataclass(frozen=True)
class ShapeNetSemFilter:
    """Which valid rows to import."""

    categories: tuple[str, ...] = ()  # any of these category tokens (case-insensitive); () = all
    mass_range_kg: tuple[float, float] = DEFAULT_MASS_RANGE_KG
    limit: int | None = None  # first N kept rows, in fullId order

    def __post_init__(self) -> None:
        lo, hi = self.mass_range_kg
        if not (0 <= lo < hi):
            raise ValueError(f"mass range must satisfy 0 <= min < max, got {(lo, hi)} kg")
        if self.limit is not None and self.limit < 1:
            raise ValueError(f"limit must be >= 1, got {self.limit}")


class RowError(ValueError):
    """A metadata row that cannot be imported; ``reason`` is the short key counted in reports."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


def parse_vector(text: str, field: str, n: int = 3) -> tuple[float, ...]:
    """``0\\,0\\,1`` (or ``0,0,1``) -> (0.0, 0.0, 1.0); RowError when malformed or non-finite."""
    parts = [p for p in text.replace("\\,", ",").split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise RowError(f"non-numeric {field}", f"{field} {text!r} is not {n} numbers") from None
    if len(values) != n:
        raise RowError(f"malformed {field}", f"{field} {text!r} has {len(values)} values, not {n}")
    if not all(math.isfinite(v) for v in values):
        raise RowError(f"NaN {field}", f"{field} {text!r} is not finite")
    return values


def positive_number(text: str, field: str) -> float:
    if text.strip() == "":
        raise RowError(f"no {field}", f"{field} is empty")
    try:
        value = float(text)
    except ValueError:
        raise RowError(f"non-numeric {field}", f"{field} {text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise RowError(f"{field} not positive", f"{field} {text!r} is not a positive number")
    return value


def category_of(row: dict[str, str]) -> str:
    """The first real category token (ShapeNetSem adds ``_StanfordSceneDBModels``-like tags)."""
    tokens = [t for t in row.get("category", "").split(",") if t and not t.startswith("_")]
    if tokens:
        return tokens[0]
    lemma = row.get("wnlemmas", "").split(",")[0].strip()
    return lemma.replace(" ", "_") if lemma else "uncategorized"


@lru_cache(maxsize=1024)
def _rotation(
    up: tuple[float, ...], front: tuple[float, ...]
) -> tuple[tuple[float, float, float], ...]:
    # The metadata repeats few distinct (up, front) pairs over many rows: computing each once
    # keeps a scan of the file cheap.
    return tuple((float(r[0]), float(r[1]), float(r[2])) for r in canonical_rotation(up, front))


@lru_cache(maxsize=16)
def _layout(root: Path) -> tuple[Path, tuple[Path, ...]]:
    models = root / "models-OBJ" / "models"
    return models, (root / "models-textures" / "textures", root / "textures", models)


def row_to_item(row: dict[str, str], root: Path) -> ImportItem:
    """One validated row -> ImportItem (mesh existence not checked); RowError says why not."""
    full_id = row.get("fullId", "")
    match = _HASH.match(full_id)
    if not match:
        raise RowError("bad fullId", f"fullId {full_id!r} is not wss.<hash>")
    model_hash = match.group(1)
    weight_kg = positive_number(row.get("weight", ""), "weight")
    unit = positive_number(row.get("unit", ""), "unit")
    up = parse_vector(row["up"], "up") if row.get("up", "").strip() else DEFAULT_UP
    front = parse_vector(row["front"], "front") if row.get("front", "").strip() else DEFAULT_FRONT
    try:
        rotation = _rotation(up, front)
    except ValueError as e:
        raise RowError("bad up/front", str(e)) from None
    if not row.get("aligned.dims", "").strip():
        raise RowError("no dims", "aligned.dims is empty")
    dims_cm = parse_vector(row["aligned.dims"], "dims")
    if min(dims_cm) <= 0:
        raise RowError("dims not positive", f"aligned.dims {row['aligned.dims']!r} has a side <= 0")
    models, texture_dirs = _layout(root)
    return ImportItem(
        id=f"shapenetsem_{model_hash}",
        source="shapenetsem",
        mesh_path=models / f"{model_hash}.obj",
        mass_kg=weight_kg,
        category=category_of(row),
        material="unknown",
        rotation=rotation,
        scale_m=unit,
        invert_dissolve=True,
        texture_dirs=texture_dirs,
        # aligned.dims are (right, up, depth) in cm; our frame is (right, back, up) in m.
        expected_extent_m=(dims_cm[0] / 100.0, dims_cm[2] / 100.0, dims_cm[1] / 100.0),
        provenance={
            "shapenetsem": {
                "fullId": full_id,
                "category": row.get("category", ""),
                "wnlemmas": row.get("wnlemmas", ""),
                "name": row.get("name", ""),
                "up": list(up),
                "front": list(front),
                "up_front_defaulted": not (row.get("up", "").strip() and row["front"].strip()),
                "unit": unit,
                "aligned_dims_cm": list(dims_cm),
                "weight_kg": weight_kg,
            }
        },
    )


def read_metadata(path: Path) -> list[dict[str, str]]:
    """Rows of metadata.csv as dicts; ValueError naming the file when it is not that file."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [c for c in REQUIRED_COLUMNS if c not in (reader.fieldnames or ())]
            if missing:
                raise ValueError(f"{path}: not a ShapeNetSem metadata file (missing {missing})")
            return list(reader)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: ShapeNetSem metadata file not found") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text ({e})") from None


def _matches(row: dict[str, str], wanted: Iterable[str]) -> bool:
    tokens = {t.strip().lower() for t in row.get("category", "").split(",") if t.strip()}
    return any(w.lower() in tokens for w in wanted)


def scan_shapenetsem(
    root: str | Path, metadata: str | Path | None = None, filt: ShapeNetSemFilter | None = None
) -> tuple[list[ImportItem], dict]:
    """Import jobs for the usable rows, and a report of how many rows were dropped and why.

    Rows are checked in this order, each dropped row counted under its first failing reason:
    bad values (weight, unit, up/front, dims), then the filters (category, mass range), then
    whether the mesh file exists.
    """
    root = Path(root)
    filt = filt or ShapeNetSemFilter()
    metadata = Path(metadata) if metadata else root / "metadata.csv"
    rows = read_metadata(metadata)
    dropped: Counter[str] = Counter()
    examples: dict[str, list[str]] = {}
    items: list[ImportItem] = []

    def drop(row: dict[str, str], reason: str, detail: str) -> None:
        dropped[reason] += 1
        ex = examples.setdefault(reason, [])
        if len(ex) < MAX_EXAMPLES:
            ex.append(f"{row.get('fullId', '?')}: {detail}")

    for row in sorted(rows, key=lambda r: r.get("fullId", "")):
        try:
            item = row_to_item(row, root)
        except RowError as e:
            drop(row, e.reason, str(e))
            continue
        if filt.categories and not _matches(row, filt.categories):
            drop(row, "category filtered", f"category {row.get('category', '')!r}")
            continue
        lo, hi = filt.mass_range_kg
        if not (lo <= item.mass_kg <= hi):
            drop(row, "mass outside range", f"weight {item.mass_kg:g} kg not in [{lo:g}, {hi:g}]")
            continue
        if not item.mesh_path.is_file():
            drop(row, "mesh missing", f"{item.mesh_path} not found")
            continue
        items.append(item)
    limited = 0
    if filt.limit is not None and len(items) > filt.limit:
        limited, items = len(items) - filt.limit, items[: filt.limit]
        dropped["over limit"] += limited
    report = {
        "source": "shapenetsem",
        "metadata": str(metadata),
        "root": str(root),
        "rows_total": len(rows),
        "kept": len(items),
        "dropped": dict(sorted(dropped.items())),
        "examples": examples,
        "filter": {
            "categories": list(filt.categories),
            "mass_range_kg": list(filt.mass_range_kg),
            "limit": filt.limit,
        },
    }
    return items, report
