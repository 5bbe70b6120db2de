"""The dataset index: a manifest with one row per view and an object-level train/test split.

Both are rebuilt from the complete object folders at the end of every run, so they depend
only on the finished objects and the seed, never on the order in which workers finished them.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from masslift.core.split import split_objects
from masslift.datagen.generate import (
    CAMERAS_JSON,
    META_JSON,
    OBJECT_JSON,
    VIEW_KINDS,
    DatagenConfig,
    view_png,
)
from masslift.fileio import atomic_write_bytes, atomic_write_json

OBJECTS_DIR = "objects"
MANIFEST = "manifest.parquet"
SPLIT_JSON = "split.json"
SPLITS = ("train", "test")


def build_index(out_dir: Path, config: DatagenConfig) -> dict:
    """Write manifest.parquet and split.json for the objects whose meta.json matches ``config``;
    returns counts."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    metas = {}  # object id -> its meta.json, sorted by id
    for meta_path in sorted((out_dir / OBJECTS_DIR).glob(f"[!.]*/{META_JSON}")):
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            continue
        if meta.get("config_fingerprint") == config.fingerprint():
            metas[meta_path.parent.name] = meta
    split = split_objects(list(metas), config.seed, config.test_fraction)
    side = {i: s for s in SPLITS for i in split[s]}
    rows = []
    for object_id, meta in metas.items():
        folder = out_dir / OBJECTS_DIR / object_id
        obj = json.loads((folder / OBJECT_JSON).read_text())
        cams = json.loads((folder / CAMERAS_JSON).read_text())
        dims = [float(x) for x in obj["dims_m"]]
        for view in meta["views"]:
            cam = cams["views"][view]
            row = {"object_id": object_id, "view": view, "split": side[object_id]}
            row |= {k: obj[k] for k in ("category", "material", "source")}
            row |= {k: float(obj[k]) for k in ("mass_kg", "volume_m3")}
            row |= dict(zip(("dim_x_m", "dim_y_m", "dim_z_m"), dims, strict=True))
            row["bbox_diag_m"] = float(np.linalg.norm(dims))
            row |= {k: float(cam[k]) for k in ("azimuth_deg", "elevation_deg", "distance_m")}
            for kind in VIEW_KINDS:
                row[f"{kind}_path"] = f"{OBJECTS_DIR}/{object_id}/{view_png(kind, view)}"
            rows.append(row)
    table = pa.Table.from_pylist(rows, schema=pa.schema(list(MANIFEST_COLUMNS.items())))
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    atomic_write_bytes(out_dir / MANIFEST, buf.getvalue())
    split_record = {"seed": config.seed, "test_fraction": config.test_fraction, **split}
    atomic_write_json(out_dir / SPLIT_JSON, split_record)
    return {"objects": len(metas), "views": len(rows), **{s: len(split[s]) for s in SPLITS}}


# The manifest's schema, one row per view: column -> Arrow type. build_index writes it and the
# reader refuses a manifest without any of these columns.
_PATH_COLUMNS = tuple(f"{kind}_path" for kind in VIEW_KINDS)  # relative to the dataset root
MANIFEST_COLUMNS = {
    **dict.fromkeys(("object_id", "view", "split", "category", "material", "source"), "string"),
    **dict.fromkeys(("mass_kg", "dim_x_m", "dim_y_m", "dim_z_m", "bbox_diag_m"), "float64"),
    **dict.fromkeys(("volume_m3", "azimuth_deg", "elevation_deg", "distance_m"), "float64"),
    **dict.fromkeys(_PATH_COLUMNS, "string"),
}
# The columns that differ between the views of one object; the others describe the object.
VIEW_COLUMNS = ("view", "azimuth_deg", "elevation_deg", "distance_m", *_PATH_COLUMNS)
