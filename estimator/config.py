"""Training configuration, the ``paper``, ``cpu`` and ``standard`` presets, and dict round-trips.

The ``cpu`` preset is sized from the training throughput ``masslift bench train`` measures on
the project's 2-core machine (figures in benchmarks/RESULTS.md): DenseNet-121's step cost grows
with the image area, so images shrink to 64 px; PointNet's cost is linear in points, DGCNN's and
PointTransformer's in points x neighbours, so they read fewer points; FoldingNet folds a
16 x 16 grid; and each variant gets a step budget that keeps training on a large dataset short.
``standard`` is ``cpu`` with ``STANDARD_STEP_FACTOR`` times the steps, the longer CPU budget:
the scaling study (benchmarks/RESULTS.md) found steps, more objects and the robot's own views to
be what pays on this machine, while larger images cost more per step for no gain at equal steps.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field, replace
from typing import Any

from masslift.estimator.augment import AugmentConfig
from masslift.estimator.dgcnn import DGCNNConfig
from masslift.estimator.foldingnet import FoldingNetConfig
from masslift.estimator.heads import HeadConfig
from masslift.estimator.model import ModelConfig
from masslift.estimator.point_transformer import PointTransformerConfig
from masslift.estimator.preprocess import PreprocessConfig

PRESETS = ("paper", "cpu", "standard")
# Minutes of training on the project's 2-core machine each CPU preset must fit (`masslift bench
# frontier` names the lowest-ALDE run within each).
PRESET_TRAIN_MINUTES = {"cpu": 10.0, "standard": 60.0}
DENSITY_SOURCES = ("config", "data")


@dataclass(frozen=True)
class OptimConfig:
    """Adam with the seed code's schedule: the learning rate rises from ``lr_min`` to ``lr_max``
    over the first half of the steps (polynomial, ``power``) and falls back over the second."""

    lr_min: float = 8e-6
    lr_max: float = 3.5e-5
    power: float = 0.9
    # Gradient-norm clip of the seed code.
    grad_clip: float = 1.0
    weight_decay: float = 0.0

    def __post_init__(self) -> None:
        if not 0 < self.lr_min <= self.lr_max or self.power <= 0:
            raise ValueError(f"need 0 < lr_min <= lr_max and power > 0: {self}")
        if self.grad_clip <= 0 or self.weight_decay < 0:
            raise ValueError(f"grad_clip={self.grad_clip} > 0, weight_decay >= 0 required")


def learning_rate(step: int, total_steps: int, optim: OptimConfig) -> float:
    """The schedule's learning rate at ``step`` (0-based) of ``total_steps``."""
    half = max(total_steps / 2.0, 1.0)
    t = step / half if step < half else max(0.0, (total_steps - step) / half)
    return optim.lr_min + (optim.lr_max - optim.lr_min) * min(t, 1.0) ** optim.power


@dataclass(frozen=True)
class TrainConfig:
    """Everything that determines a training run (stored in its checkpoints and config.json)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    # Global batch size (split across DDP processes), the seed code's 32.
    batch_size: int = 32
    epochs: int = 25
    # Stop after this many optimiser steps even if the epochs are not done (0: no cap). A step
    # budget instead of a time budget keeps runs reproducible; the cpu preset sizes it from the
    # measured samples/s so that a large dataset still trains within the CPU budget.
    max_steps: int = 0
    seed: int = 0
    # "config": keep model.heads.density (the image2mass fit). "data": refit it to the training
    # split's densities before training (the paper fitted its activation to its own data).
    density_source: str = "config"
    # Start the heads at the training medians (see MassHeads.init_outputs); the paper does not.
    init_heads_from_data: bool = False
    # After training, recompute BatchNorm statistics over this many training views (no
    # augmentation, no Dropout); 0 keeps the running averages, as the paper does.
    bn_recalibration_views: int = 0
    # Evaluate on the test split every this many epochs for the logs (0: only at the end). The
    # final model is the last one; nothing is selected on test metrics.
    eval_every: int = 1
    # Also checkpoint every this many steps inside an epoch (0: at epoch ends only).
    checkpoint_every_steps: int = 0
    # Views per forward pass at evaluation.
    eval_batch_size: int = 64
    # Categories left out of training entirely, so that evaluation can report ALDE on object
    # kinds the model has never seen (the transfer check).
    exclude_categories: tuple[str, ...] = ()
    # Share of the training objects held out (object level, seeded) to calibrate the predicted
    # sigma after training; views the model trained on would make it overconfident.
    calibration_fraction: float = 0.0
    # Train on at most this many training objects (0: all), the first in a seeded order, so
    # smaller budgets are subsets of larger ones (the scaling study's data axis).
    max_train_objects: int = 0
    # "true": the views' own depth. "predicted:RUN": clouds back-projected from a metric depth
    # run's prediction on the RGB, in training and at inference (estimator/depth/source.py).
    depth_source: str = "true"
    preset: str = "paper"

    def __post_init__(self) -> None:
        if self.batch_size < 2:
            raise ValueError(f"batch_size={self.batch_size}: BatchNorm needs at least 2")
        if (
            self.epochs < 1
            or self.max_steps < 0
            or self.eval_every < 0
            or self.checkpoint_every_steps < 0
        ):
            raise ValueError(f"epochs >= 1, eval_every >= 0, checkpoint_every_steps >= 0: {self}")
        if self.density_source not in DENSITY_SOURCES:
            raise ValueError(f"density_source={self.density_source!r}: expected {DENSITY_SOURCES}")
        if self.bn_recalibration_views < 0:
            raise ValueError(f"bn_recalibration_views={self.bn_recalibration_views} must be >= 0")
        if self.eval_batch_size < 1:
            raise ValueError(f"eval_batch_size={self.eval_batch_size} must be >= 1")
        if self.max_train_objects < 0:
            raise ValueError(f"max_train_objects={self.max_train_objects} must be >= 0")
        if not 0 <= self.calibration_fraction < 1:
            raise ValueError(f"calibration_fraction={self.calibration_fraction} must be in [0, 1)")
        from masslift.estimator.depth.source import check_depth_source

        check_depth_source(self.depth_source)


# Per point encoder, for the cpu preset: points read, and a step budget set from each
# variant's samples/s under ``masslift bench train --preset cpu --threads 2`` (batch 32;
# benchmarks/RESULTS.md), so that every variant trains for about the same time on two cores
# and leaves time to read the views and evaluate.
CPU_POINT_BUDGET = {
    None: (512, 1150),  # densenet: no cloud
    "pointnet": (512, 720),  # half the paper's 1024 points halves its cost
    "dgcnn": (256, 360),  # edge tensors scale with points x k
    "pointtransformer": (256, 490),  # attention scales with points x k
}
CPU_FOLDINGNET_STEPS = 460  # the two folds' 512 x 512 layers per output point set its cost
# standard = cpu x 6 steps: the longer budget of the scaling study, which still trains
# densenet+pointnet on two cores in one sitting, reading the views included (step times in
# benchmarks/RESULTS.md).
STANDARD_STEP_FACTOR = 6


@dataclass(frozen=True)
class FrontierRecipe:
    """What ``masslift bench frontier`` chose for a variant at a preset's budget."""

    arch: str  # the RGB encoder (RGBEncoderConfig.arch)
    image_px: int
    n_points: int
    max_steps: int
    epochs: int  # enough to hold the steps on the 1,840-object robot-view set (209 an epoch)


# The cpu preset's densenet+pointnet from the frontier (benchmarks/RESULTS.md, "Accuracy per
# CPU minute"): MobileNetV3-Small steps 2.6x as fast as DenseNet-121 at 96 px, and PointNet on
# 256 points 2x as fast as on 512, so 2,000 steps fit 8.6 min where DenseNet took 7.2 for 720.
# The frontier's lowest ALDE within 10 min (the same encoder, 512 points, 1,500 steps) took
# 9.95 min for an error within this one's interval: this leaves the budget a margin.
CPU_FRONTIER = {
    "densenet+pointnet": FrontierRecipe("mobilenet_v3_small", 96, 256, 2000, 10),
}


def preset(name: str, variant: str) -> TrainConfig:
    """The ``paper``, ``cpu`` or ``standard`` configuration for one variant.

    ``paper``: DenseNet-121 at 224 px, 1024 points, Adam with the seed schedule, 25 epochs.
    ``cpu``: sized for two CPU cores (see the comments below and the module docstring), with
    the encoder, size and steps of ``CPU_FRONTIER`` where the frontier has measured them.
    ``standard``: the DenseNet ``cpu`` recipe with ``STANDARD_STEP_FACTOR`` times its steps
    (and the epochs to hold them), the best this project has measured within its longer CPU
    budget (the frontier has no runs of that length yet).
    """
    if name == "paper":
        return TrainConfig(model=ModelConfig(variant=variant), preset="paper")
    if name == "standard":
        cpu = _cpu_densenet(variant)
        steps = cpu.max_steps * STANDARD_STEP_FACTOR
        return replace(cpu, max_steps=steps, epochs=cpu.epochs * STANDARD_STEP_FACTOR, preset=name)
    if name != "cpu":
        raise ValueError(f"preset={name!r}: expected one of {PRESETS}")
    config = _cpu_densenet(variant)
    recipe = CPU_FRONTIER.get(variant)
    if recipe is None:
        return config
    return with_overrides(
        config,
        max_steps=recipe.max_steps,
        epochs=recipe.epochs,
        **{
            "model.rgb.arch": recipe.arch,
            "preprocess.image_size": recipe.image_px,
            "preprocess.n_points": recipe.n_points,
        },
    )


def _cpu_densenet(variant: str) -> TrainConfig:
    """The cpu preset as it was sized for DenseNet-121 (every variant's before the frontier)."""
    encoder = ModelConfig(variant=variant).point_encoder
    n_points, max_steps = CPU_POINT_BUDGET[encoder]
    if variant.endswith("+foldingnet"):
        max_steps = CPU_FOLDINGNET_STEPS
    model = ModelConfig(
        variant=variant,
        # k = 10 on 256 points covers a larger share of the object than the paper's k = 20 on
        # 1024, at half the cost of k = 20.
        dgcnn=DGCNNConfig(k=10),
        point_transformer=PointTransformerConfig(),
        # 256 folded points instead of 1024: the folds' 512 x 512 layers dominate its cost.
        foldingnet=FoldingNetConfig(grid_size=16),
        # Litres and softplus: the volume head starts at the right scale and has no dead zone
        # (a ReLU head that lands below zero predicts its floor, orders of magnitude off).
        # Laplace sigma: its NLL is ALDE / b + ln 2b, the error the mass is trained on.
        heads=HeadConfig(volume_unit_m3=1e-3, volume_activation="softplus", uncertainty="laplace"),
        # Size from the cloud's measured extents, and category / material supervision: a
        # network from scratch learns neither in a few hundred steps (benchmarks/RESULTS.md).
        geometry=encoder is not None,
        label_weight=0.5,
    )
    return TrainConfig(
        model=model,
        # 64 px: DenseNet-121's step cost grows with the image area, and 224 px does not fit
        # the CPU budget. The mask crop frames the object the same way whatever the camera;
        # 0.25 m puts household objects near unit size.
        preprocess=PreprocessConfig(
            image_size=64, crop="mask", n_points=n_points, point_scale_m=0.25, cache_points=2048
        ),
        # From random init (no ImageNet weights) the paper's 3.5e-5 peak learns far too slowly
        # for a few epochs; 1e-3 is Adam's usual rate for BatchNorm networks.
        optim=OptimConfig(lr_min=1e-5, lr_max=1e-3),
        batch_size=32,
        # The robot rig gives 5 views an object: a small dataset trains for 8 epochs, a larger
        # one stops at the step budget first.
        epochs=8,
        max_steps=max_steps,
        density_source="data",
        init_heads_from_data=True,
        # A short run at a high learning rate leaves the running statistics behind the weights.
        bn_recalibration_views=1024,
        eval_every=0,
        # 15% of the training objects calibrate sigma: enough views (~600 of 4,000) for the
        # 90% quantile of the errors to be stable.
        calibration_fraction=0.15,
        preset="cpu",
    )


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass."""
    return dataclasses.asdict(config)


def from_dict(cls: type, data: dict[str, Any], where: str = "config") -> Any:
    """Rebuild ``cls`` (a config dataclass) from :func:`to_dict` output, validating as it goes.

    Unknown keys are an error (they would be silently ignored otherwise), and so are missing
    ones: a stored config records every field, and one without a field was written by other
    code, whose run this code would not reproduce.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown} for {cls.__name__}")
    missing = sorted(names - set(data))
    if missing:
        raise ValueError(f"{where}: missing field(s) {missing} for {cls.__name__}")
    kwargs = {}
    for key, value in data.items():
        hint = hints[key]
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            kwargs[key] = from_dict(hint, value, f"{where}.{key}")
        elif typing.get_origin(hint) is tuple and isinstance(value, list | tuple):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {e}") from None


def with_overrides(config: Any, **overrides: Any) -> Any:
    """``config`` with fields replaced; nested ones are written ``"preprocess.image_size"``.

    ``None`` values are skipped, so unset command-line options leave the preset alone. All
    changes to one dataclass are applied together (validation sees the final combination).
    """
    tree: dict[str, Any] = {}
    for key, value in overrides.items():
        if value is None:
            continue
        *parents, leaf = key.split(".")
        node = tree
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"override {key!r} conflicts with another override")
        node[leaf] = value
    return _apply(config, tree, "")


def _apply(obj: Any, tree: dict[str, Any], where: str) -> Any:
    names = {f.name for f in dataclasses.fields(obj)} if dataclasses.is_dataclass(obj) else set()
    changes = {}
    for name, value in tree.items():
        if name not in names:
            raise ValueError(f"no config field {where + name!r} in {type(obj).__name__}")
        nested = isinstance(value, dict) and dataclasses.is_dataclass(getattr(obj, name))
        changes[name] = _apply(getattr(obj, name), value, f"{where}{name}.") if nested else value
    return replace(obj, **changes) if changes else obj
