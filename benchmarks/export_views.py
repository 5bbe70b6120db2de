"""``masslift bench export-views``: the robot's view of every test object, for offline models.

An estimator that runs elsewhere (another framework, a GPU machine) cannot be a ``python:``
prior; it reads these views instead and returns a CSV of ``object_id,mass_kg`` that the
``csv:`` prior scores. Each test object of ``bench grasp``'s split (the same ``--data``,
``--seed`` and ``--test-fraction``) is shown as in its first ``bench grasp`` episode: the 640 x
480 Kinect view at reset, isolated like the estimator prior's (white background, no depth).
Written per object: ``rgb.png``, ``depth_mm.png`` (uint16 millimetres, 0 = no return),
``mask.png``; and ``views.csv``: ``object_id,episode_seed,rgb,depth_mm,mask,fx_px,fy_px,cx_px,
cy_px`` (paths relative to ``views.csv``).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from masslift.fileio import atomic_write_bytes, atomic_write_text

VIEW_COLUMNS = ("object_id", "episode_seed", "rgb", "depth_mm", "mask", "fx_px", "fy_px",
                "cx_px", "cy_px")  # fmt: skip


def _png(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


def export_views(
    objects: Path, out: Path, data: Path | None = None, seed: int = 0, test_fraction: float = 0.5
) -> dict[str, Any]:
    """Write the views and ``views.csv`` under ``out``; returns ``{"objects": n, "csv": path}``."""
    from masslift.datagen.split import select_objects
    from masslift.envs.episodes import episode_plan
    from masslift.envs.lift import MassLiftEnv
    from masslift.envs.view_priors import isolated

    split = select_objects(Path(objects), data, seed, test_fraction)
    plan = episode_plan([a.id for a in split.test], len(split.test), seed)
    env = MassLiftEnv(split.test, prior="none")
    rows = []
    try:
        for _, episode_seed, object_id in plan:
            env.reset(seed=episode_seed, options={"object_id": object_id})
            frame = env._observe_for_prior()
            rgb, depth_m = isolated(frame)
            depth_mm = np.clip(np.round(depth_m * 1000.0), 0, 65535).astype(np.uint16)
            folder = Path(out) / object_id
            files = {
                "rgb": (folder / "rgb.png", _png(rgb)),
                "depth_mm": (folder / "depth_mm.png", _png(depth_mm)),
                "mask": (folder / "mask.png", _png(frame.mask.astype(np.uint8) * 255)),
            }
            for path, payload in files.values():
                atomic_write_bytes(path, payload)
            K = frame.K
            rows.append(
                [object_id, episode_seed]
                + [f"{object_id}/{path.name}" for path, _ in files.values()]
                + [
                    repr(float(K[0, 0])),
                    repr(float(K[1, 1])),
                    repr(float(K[0, 2])),
                    repr(float(K[1, 2])),
                ]
            )
    finally:
        env.close()
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(VIEW_COLUMNS)
    writer.writerows(rows)
    table = atomic_write_text(Path(out) / "views.csv", text.getvalue())
    return {"objects": len(rows), "csv": table, "source": split.source}
