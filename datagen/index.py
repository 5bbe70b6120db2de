"""The dataset index: a manifest with one row per view and an object-level train/test split.

Both are rebuilt from the complete object folders at the end of every run, so they depend
only on which objects are finished, their contents and the seed - never on the order in which
workers finished them.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from masslift.datagen.generate import (
    CAMERAS_JSON,
    META_JSON,
    OBJECT_JSON,
    VIEW_KINDS,
    DatagenConfig,
    view_png,
)
from masslift.fileio import atomic_write_bytes, atomic_write_json, derive_seed

OBJECTS_DIR = "objects"
MANIFEST = "manifest.parquet"
SPLIT_JSON = "split.json"
SPLITS = ("train", "test")


def split_objects(object_ids: list[str], seed: int, test_fraction: float) -> dict[str, list[str]]:
    """Object-level split: the ``round(test_fraction * n)`` ids ranked first by a seeded hash.

    Ranking by a per-object hash keeps an object's side stable as objects are added; at least
    one test object is kept whenever there are two objects and ``test_fraction`` > 0.
    """
    ids = sorted(set(object_ids))
    n_test = int(round(test_fraction * len(ids)))
    if test_fraction > 0 and len(ids) >= 2:
        n_test = min(max(n_test, 1), len(ids) - 1)
    ranked = sorted(ids, key=lambda i: (derive_seed(seed, "split", i), i))
    test = set(ranked[:n_test])
    return {"train": [i for i in ids if i not in test], "test": [i for i in ids if i in test]}


def complete_objects(out_dir: Path, config: DatagenConfig) -> list[Path]:
    """Folders under ``out_dir/objects`` whose meta.json matches ``config`` (sorted by id)."""
    fingerprint = config.fingerprint()
    folders = []
    for meta_path in sorted((out_dir / OBJECTS_DIR).glob(f"*/{META_JSON}")):
        if meta_path.parent.name.startswith("."):
            continue
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            continue
        if meta.get("config_fingerprint") == fingerprint:
            folders.append(meta_path.parent)
    return folders


def build_index(out_dir: Path, config: DatagenConfig) -> dict:
    """Write manifest.parquet and split.json for the complete objects; returns counts."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folders = complete_objects(out_dir, config)
    split = split_objects([f.name for f in folders], config.seed, config.test_fraction)
    side = {i: s for s in SPLITS for i in split[s]}
    rows: dict[str, list] = {k: [] for k in _COLUMNS}
    for folder in folders:
        obj = json.loads((folder / OBJECT_JSON).read_text())
        cams = json.loads((folder / CAMERAS_JSON).read_text())
        meta = json.loads((folder / META_JSON).read_text())
        dims = [float(x) for x in obj["dims_m"]]
        for view in meta["views"]:
            cam = cams["views"][view]
            values = {
                "object_id": folder.name,
                "view": view,
                "split": side[folder.name],
                "category": obj["category"],
                "material": obj["material"],
                "source": obj["source"],
                "mass_kg": float(obj["mass_kg"]),
                "dim_x_m": dims[0],
                "dim_y_m": dims[1],
                "dim_z_m": dims[2],
                "bbox_diag_m": float(np.linalg.norm(dims)),
                "volume_m3": float(obj["volume_m3"]),
                "azimuth_deg": float(cam["azimuth_deg"]),
                "elevation_deg": float(cam["elevation_deg"]),
                "distance_m": float(cam["distance_m"]),
                **{
                    f"{kind}_path": f"{OBJECTS_DIR}/{folder.name}/{view_png(kind, view)}"
                    for kind in VIEW_KINDS
                },
            }
            for k, v in values.items():
                rows[k].append(v)
    table = pa.table({k: pa.array(v, type=_COLUMNS[k]) for k, v in rows.items()})
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    atomic_write_bytes(out_dir / MANIFEST, buf.getvalue())
    atomic_write_json(
        out_dir / SPLIT_JSON,
        {"seed": config.seed, "test_fraction": config.test_fraction, **split},
    )
    return {
        "objects": len(folders),
        "views": len(rows["view"]),
        "train": len(split["train"]),
        "test": len(split["test"]),
    }


def _column_types() -> dict:
    import pyarrow as pa

    s, f = pa.string(), pa.float64()
    names = ("object_id", "view", "split", "category", "material", "source")
    floats = (
        "mass_kg",
        "dim_x_m",
        "dim_y_m",
        "dim_z_m",
        "bbox_diag_m",
        "volume_m3",
        "azimuth_deg",
        "elevation_deg",
        "distance_m",
    )
    paths = ("rgb_path", "depth_path", "mask_path")
    return {**dict.fromkeys(names, s), **dict.fromkeys(floats, f), **dict.fromkeys(paths, s)}


_COLUMNS = _column_types()
