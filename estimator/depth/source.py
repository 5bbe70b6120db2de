"""Where a mass estimator's depth comes from: the sensor, or a depth model run on the RGB.

``TrainConfig.depth_source`` is ``"true"`` (the view's own depth) or ``"predicted:RUN"`` (a
``masslift depth train`` run of the *metric* target). With a predicted source, the mass model
trains and infers on point clouds back-projected from predicted depth, so it needs only RGB, a
mask and K: an RGB-only robot, or RGB-only datasets such as image2mass.

No scale leak: a normalized depth run needs each object's bounding-box diagonal, which a robot
does not know (the asset's ``dims_m`` is privileged), so it is refused here; its "dims given"
figures belong to ``masslift depth eval`` alone.
"""

from __future__ import annotations

from pathlib import Path

from torch.utils.data import Dataset

TRUE_DEPTH = "true"
_PREFIX = "predicted:"


def check_depth_source(value: str, where: str = "depth_source") -> str:
    """``value`` if it is ``"true"`` or ``"predicted:RUN"``; ValueError naming it otherwise."""
    if value == TRUE_DEPTH or (value.startswith(_PREFIX) and value[len(_PREFIX) :]):
        return value
    raise ValueError(f"{where}={value!r}: expected 'true' or 'predicted:RUN' (a depth run)")


def depth_run(value: str) -> Path | None:
    """The depth run folder of a ``predicted:RUN`` source; None for true depth."""
    check_depth_source(value)
    return None if value == TRUE_DEPTH else Path(value[len(_PREFIX) :])


def metric_predictor(value: str, device: str = "cpu"):
    """The ``DepthPredictor`` of a ``predicted:RUN`` source (None for true depth), refusing a
    normalized run (see the module docstring)."""
    run = depth_run(value)
    if run is None:
        return None
    from masslift.estimator.depth.predict import DepthPredictor

    predictor = DepthPredictor.from_run(run, device=device)
    if predictor.config.target != "metric":
        raise ValueError(
            f"depth source {value!r}: the run predicts depth / bbox_diag_m, which needs the "
            f"object's true dimensions; a mass estimator takes a metric depth run"
        )
    return predictor


class PredictedDepthViews(Dataset):
    """``dataset``'s items with ``depth_m`` (H, W) replaced by ``predictor``'s metric depth of
    the item's RGB on its mask (0 off the mask): the sensor's depth is never read."""

    def __init__(self, dataset: Dataset, predictor) -> None:
        self.dataset, self.predictor = dataset, predictor

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]  # torch's Dataset declares no __len__

    def __getitem__(self, i: int) -> dict:
        item = dict(self.dataset[i])
        name = f"{item.get('object_id', i)}/{item.get('view', '')}"
        item["depth_m"] = self.predictor.predict(item["rgb"], item["mask"], name=name)
        item.pop("points_cam_m", None)  # back-projected from the true depth
        return item

    def __getattr__(self, name: str):
        # The wrapped dataset's tables (views, objects, root) stay visible to its readers.
        if name == "dataset":
            raise AttributeError(name)
        return getattr(self.dataset, name)
