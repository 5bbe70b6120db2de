"""The datasets ``masslift train | eval | fit-density`` read: a datagen root's split, an RGB-only
set, and either of them with the depth a ``depth_source`` gives instead of the sensor's.

Torch loads with the readers, not with this module.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any


def open_dataset(root: str | Path, split: str) -> Any:
    """``split`` ("train", "test" or "all") of a datagen dataset root, as an ``RGBDDataset``.
    RuntimeError naming ``root`` where the datagen reader cannot be imported."""
    try:
        from masslift.datagen.reader import RGBDDataset
    except ModuleNotFoundError as e:
        raise RuntimeError(
            f"cannot read {root}: masslift.datagen.reader is not available ({e})"
        ) from None
    return RGBDDataset(root, split=split)


def open_rgb_only(path: str | Path, layout: str = "csv") -> Any:
    """An RGB-only set: a folder with ``labels.csv`` (``layout="csv"``) or image2mass files."""
    from masslift.estimator.rgb_only import RGBOnlyDataset

    if layout == "image2mass":
        return RGBOnlyDataset.from_image2mass(path)
    return RGBOnlyDataset.from_csv(path)


def absolute_depth_source(value: str | None) -> str | None:
    """``predicted:RUN`` with RUN made absolute, so the checkpoint finds it from any folder;
    ``"true"`` and None as given. ValueError for anything else."""
    from masslift.estimator.depth.source import check_depth_source, depth_run

    if value is None:
        return None
    run = depth_run(check_depth_source(value, "--depth-source"))
    return value if run is None else f"predicted:{run.resolve()}"


def depth_reader(depth_source: str) -> Callable[[Any], Any]:
    """Dataset -> the same with the depth ``depth_source`` gives (itself for true depth); a
    predicted source loads its depth run here, once for every dataset it is applied to."""
    from masslift.estimator.depth.source import PredictedDepthViews, metric_predictor

    predictor = metric_predictor(depth_source)
    if predictor is None:
        return lambda dataset: dataset
    return lambda dataset: PredictedDepthViews(dataset, predictor)
