"""A run's ``TrainConfig`` from a preset, ``masslift train``'s options and field overrides.

The options are what the command line offers (``--epochs``, ``--density``, ...); every other
field is reached through ``overrides``, written as nested paths (``model.heads.uncertainty``).
An option left None keeps the preset's value.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, TypedDict

from masslift.estimator.config import TrainConfig, with_overrides
from masslift.estimator.config import preset as preset_config
from masslift.estimator.datasets import absolute_depth_source
from masslift.estimator.density_fit import read_density_fit
from masslift.estimator.heads import DensityActivationConfig

if TYPE_CHECKING:
    from typing_extensions import Unpack


class TrainOptions(TypedDict, total=False):
    """The options of a run that are not data: each None (or absent) keeps the preset's.

    ``density``: ``"paper"`` (image2mass constants), ``"data"`` (refit on the training split)
    or a JSON file of ``masslift fit-density``. ``depth_source``: ``"true"`` or
    ``"predicted:RUN"``. ``overrides``: any ``TrainConfig`` field by nested path, applied
    before the named options (which win where both set a field).
    """

    epochs: int | None
    max_steps: int | None
    batch_size: int | None
    image_size: int | None
    n_points: int | None
    lr_max: float | None
    seed: int | None
    density: str | None
    rgb_weights: str | None
    depth_source: str | None
    eval_every: int | None
    checkpoint_every_steps: int | None
    exclude_categories: Sequence[str] | None
    overrides: Mapping[str, Any] | None


def train_config(model: str, preset: str = "cpu", **options: Unpack[TrainOptions]) -> TrainConfig:
    """The ``preset`` ("paper", "cpu" or "standard") of variant ``model`` with ``options``."""
    config = preset_config(preset, model)
    excluded = options.get("exclude_categories")
    config = with_overrides(
        config,
        exclude_categories=None if excluded is None else tuple(excluded),
        **dict(options.get("overrides") or {}),
    )
    return with_overrides(
        config,
        epochs=options.get("epochs"),
        max_steps=options.get("max_steps"),
        batch_size=options.get("batch_size"),
        seed=options.get("seed"),
        eval_every=options.get("eval_every"),
        checkpoint_every_steps=options.get("checkpoint_every_steps"),
        **{
            "preprocess.image_size": options.get("image_size"),
            "preprocess.n_points": options.get("n_points"),
            "optim.lr_max": options.get("lr_max"),
            "model.rgb.weights": options.get("rgb_weights"),
            "depth_source": absolute_depth_source(options.get("depth_source")),
        },
        **density_overrides(options.get("density")),
    )


def density_overrides(density: str | None) -> dict[str, Any]:
    """The ``TrainConfig`` overrides of a ``density`` option (see :class:`TrainOptions`)."""
    if density is None:
        return {}
    if density == "data":
        return {"density_source": "data"}
    if density == "paper":
        return {"density_source": "config", "model.heads.density": DensityActivationConfig()}
    return {"density_source": "config", "model.heads.density": read_density_fit(density)}
