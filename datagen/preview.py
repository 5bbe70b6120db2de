"""A contact sheet of one object's views (RGB and colour-mapped depth side by side) as a PNG.

It is drawn from the files on disk, so it shows exactly what the dataset holds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from masslift.datagen.encode import encode_png
from masslift.datagen.generate import CAMERAS_JSON, META_JSON, OBJECT_JSON
from masslift.datagen.index import OBJECTS_DIR
from masslift.datagen.reader import read_float_depth, read_view_png
from masslift.fileio import atomic_write_bytes, read_json

COLUMNS = 2  # view pairs per row
SCALE = 0.5  # each image at half resolution
LABEL_PX = 18


def depth_colormap(depth_m: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: turbo colours from the nearest to the farthest valid pixel, white = 0."""
    import matplotlib

    valid = depth_m > 0
    rgb = np.full((*depth_m.shape, 3), 255, dtype=np.uint8)
    if valid.any():
        lo, hi = float(depth_m[valid].min()), float(depth_m[valid].max())
        t = (depth_m[valid] - lo) / max(hi - lo, 1e-9)
        colours = matplotlib.colormaps["turbo"](t)[:, :3]
        rgb[valid] = np.rint(colours * 255).astype(np.uint8)
    return rgb


def contact_sheet(dataset_root: str | Path, object_id: str | None = None) -> np.ndarray:
    """(H, W, 3) uint8 sheet of every view of ``object_id`` (default: the first object)."""
    objects = Path(dataset_root) / OBJECTS_DIR
    if object_id is None:
        metas = sorted(objects.glob(f"[!.]*/{META_JSON}"))  # not the scratch folders
        if not metas:
            raise FileNotFoundError(f"{objects}: no finished objects to preview")
        object_id = metas[0].parent.name
    folder = objects / object_id
    if not (folder / META_JSON).exists():
        raise FileNotFoundError(f"{folder}: no finished object {object_id!r} to preview")
    views = read_json(folder / META_JSON)["views"]
    info = read_json(folder / OBJECT_JSON)
    cameras = read_json(folder / CAMERAS_JSON)
    tiles = []
    for view in views:
        rgb = read_view_png(folder, "rgb", view, cameras)
        depth = depth_colormap(read_float_depth(folder, view, cameras))
        pair = Image.fromarray(np.concatenate([rgb, depth], axis=1))
        w, h = int(pair.width * SCALE), int(pair.height * SCALE)
        tile = Image.new("RGB", (w, h + LABEL_PX), "white")
        tile.paste(pair.resize((w, h), Image.Resampling.BILINEAR), (0, LABEL_PX))
        ImageDraw.Draw(tile).text((4, 3), view, fill="black")
        tiles.append(tile)
    rows = (len(tiles) + COLUMNS - 1) // COLUMNS
    tw, th = tiles[0].size
    title_px = 2 * LABEL_PX
    sheet = Image.new("RGB", (COLUMNS * tw, rows * th + title_px), "white")
    title = (
        f"{object_id}  {info['category']} / {info['material']}  mass {info['mass_kg']:.3f} kg  "
        f"dims {' x '.join(f'{d:.3f}' for d in info['dims_m'])} m   (RGB | depth, near = blue)"
    )
    ImageDraw.Draw(sheet).text((6, 10), title, fill="black")
    for i, tile in enumerate(tiles):
        sheet.paste(tile, ((i % COLUMNS) * tw, (i // COLUMNS) * th + title_px))
    return np.asarray(sheet)


def write_contact_sheet(
    dataset_root: str | Path, out_png: str | Path, object_id: str | None = None
) -> Path:
    return atomic_write_bytes(out_png, encode_png(contact_sheet(dataset_root, object_id)))
