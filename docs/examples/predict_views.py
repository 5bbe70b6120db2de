"""Run the tutorial's estimator over exported views: ``python predict_views.py VIEWS OUT.csv``.

``VIEWS`` is what ``masslift bench export-views`` wrote; ``OUT.csv`` (``object_id,mass_kg``) is
what ``masslift bench grasp --priors csv:OUT.csv`` scores. Replace ``BoxDensityEstimator`` with
your model; nothing here needs masslift.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
from box_density import BoxDensityEstimator
from PIL import Image


def main(views_csv: Path, out_csv: Path) -> None:
    model = BoxDensityEstimator()
    with open(views_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    with open(out_csv, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["object_id", "mass_kg"])
        for row in rows:
            folder = views_csv.parent
            rgb = np.asarray(Image.open(folder / row["rgb"]))
            depth_m = np.asarray(Image.open(folder / row["depth_mm"])).astype(np.float32) / 1000
            mask = np.asarray(Image.open(folder / row["mask"])) > 0
            K = np.array([[float(row["fx_px"]), 0, float(row["cx_px"])],
                          [0, float(row["fy_px"]), float(row["cy_px"])], [0, 0, 1]])  # fmt: skip
            writer.writerow([row["object_id"], model.predict(rgb, depth_m, K, mask)])


if __name__ == "__main__":
    main(Path(sys.argv[1]) / "views.csv", Path(sys.argv[2]))
