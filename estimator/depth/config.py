"""The depth estimator's configuration and its ``cpu`` / ``paper`` presets.

One frozen dataclass holds everything that determines a run: the GLPN architecture (the
fields of ``transformers.GLPNConfig`` we vary), the target, the view crop, and optimisation. It
is stored in every checkpoint and in ``RUN/config.json``; the CLI only fills it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

TARGETS = ("metric", "normalized")
CROPS = ("mask", "full")
INPUT_NORMS = ("imagenet", "unit")
SCHEDULES = ("cosine", "constant")
PRESETS = ("cpu", "paper")
# The model's output is sigmoid * max_depth: these cover the data with room to spare.
# metres (the Kinect's far clip) / bbox diagonals (docs/paper_notes.md, "Depth estimator")
MAX_DEPTH = {"metric": 10.0, "normalized": 2.63}
# GLPN's encoder downsamples by 32 and its decoder upsamples back: input sides must divide.
SIZE_MULTIPLE_PX = 32


@dataclass(frozen=True)
class DepthConfig:
    """A GLPDepth run. Defaults are the paper's model (MiT-b4, GLPDepth's decoder)."""

    # MiT-b4 encoder (the GLPDepth NYU checkpoint the paper fine-tuned): stage widths, depths,
    # heads and attention sequence reductions.
    hidden_sizes: tuple[int, ...] = (64, 128, 320, 512)
    depths: tuple[int, ...] = (3, 8, 27, 3)
    num_attention_heads: tuple[int, ...] = (1, 2, 5, 8)
    sr_ratios: tuple[int, ...] = (8, 4, 2, 1)
    mlp_ratios: tuple[int, ...] = (4, 4, 4, 4)
    # GLPDepth's decoder: 1x1 convs to 64 channels, then Selective Feature Fusion.
    decoder_hidden_size: int = 64
    # Stochastic depth of the MiT encoder (GLPNConfig's default).
    drop_path_rate: float = 0.1
    # "metric": depth in metres, usable on a robot. "normalized": depth / bbox_diag_m, the
    # paper's better variant, which needs the object's true diagonal at inference.
    target: str = "metric"
    # Output scale (sigmoid * max_depth), in the target's unit; see MAX_DEPTH.
    max_depth: float = MAX_DEPTH["metric"]
    # Model input: the longer side in pixels (a multiple of 32).
    image_size_px: int = 640
    # "full": the whole frame resized (keeps the scene's scale cues, the paper's input).
    # "mask": a square around the object mask, framed as the mass estimator frames it, so an
    # object seen small or off-centre by a robot looks like the training views.
    crop: str = "full"
    # Mask crop: the mask's larger bounding-box side fills this share of the square (as in
    # the estimator's PreprocessConfig).
    mask_fill: float = 0.7
    # White out RGB outside the object mask, so a tabletop view looks like an object render
    # and like a predict() input whose white background was removed.
    isolate: bool = True
    # "imagenet": (x - mean) / std. "unit": x / 255 only, as GLPDepth and the transformers
    # GLPN checkpoints were trained, so fine-tuning them keeps their input statistics.
    input_norm: str = "imagenet"
    # AdamW; "constant" is the published fine-tuning code's effective schedule.
    lr: float = 3e-5
    schedule: str = "constant"
    # Linear warm-up steps before the schedule (cosine decays to lr_min after them).
    warmup_steps: int = 0
    lr_min: float = 0.0
    weight_decay: float = 0.0
    # Gradient-norm clip of the published fine-tuning code (0: off).
    grad_clip: float = 1.0
    batch_size: int = 12
    # Optimiser steps of the whole run (the schedule's length).
    steps: int = 10_000
    seed: int = 0
    # Probability of the joint horizontal flip of RGB, depth and mask per training view.
    flip_p: float = 0.5
    # Checkpoint and log a metrics.csv row every this many steps.
    checkpoint_every: int = 200
    log_every: int = 20
    eval_batch_size: int = 4
    # Weights to start from: a folder written by save_pretrained, or a hub id ("" = random).
    init: str = ""
    preset: str = "paper"

    def __post_init__(self) -> None:
        stages = (self.hidden_sizes, self.depths, self.num_attention_heads, self.sr_ratios)
        if len({len(s) for s in (*stages, self.mlp_ratios)}) != 1 or not self.hidden_sizes:
            raise ValueError(
                "hidden_sizes, depths, num_attention_heads, sr_ratios and mlp_ratios need one "
                f"entry per encoder stage, got {stages + (self.mlp_ratios,)}"
            )
        for width, heads in zip(self.hidden_sizes, self.num_attention_heads, strict=True):
            if heads < 1 or width % heads:
                raise ValueError(f"hidden size {width} is not divisible by {heads} heads")
        if self.target not in TARGETS:
            raise ValueError(f"target={self.target!r}: expected one of {TARGETS}")
        if self.crop not in CROPS:
            raise ValueError(f"crop={self.crop!r}: expected one of {CROPS}")
        if self.input_norm not in INPUT_NORMS:
            raise ValueError(f"input_norm={self.input_norm!r}: expected one of {INPUT_NORMS}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule={self.schedule!r}: expected one of {SCHEDULES}")
        if self.image_size_px < SIZE_MULTIPLE_PX or self.image_size_px % SIZE_MULTIPLE_PX:
            raise ValueError(
                f"image_size_px={self.image_size_px}: must be a positive multiple of "
                f"{SIZE_MULTIPLE_PX} (GLPN downsamples by 32)"
            )
        if not self.max_depth > 0 or not 0 < self.mask_fill <= 1 or not 0 <= self.flip_p <= 1:
            raise ValueError(
                f"need max_depth > 0, mask_fill in (0, 1], flip_p in [0, 1]: {self.max_depth}, "
                f"{self.mask_fill}, {self.flip_p}"
            )
        if not 0 <= self.lr_min <= self.lr or self.lr <= 0 or self.weight_decay < 0:
            raise ValueError(
                f"need 0 <= lr_min <= lr, lr > 0, weight_decay >= 0: lr_min={self.lr_min}, "
                f"lr={self.lr}, weight_decay={self.weight_decay}"
            )
        for name in ("batch_size", "steps", "checkpoint_every", "log_every", "eval_batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)} must be >= 1")
        if self.warmup_steps < 0 or self.grad_clip < 0 or self.decoder_hidden_size < 2:
            raise ValueError(
                f"warmup_steps={self.warmup_steps}, grad_clip={self.grad_clip} must be >= 0 and "
                f"decoder_hidden_size={self.decoder_hidden_size} >= 2"
            )


def preset(name: str, target: str = "metric") -> DepthConfig:
    """The ``paper`` or ``cpu`` configuration for a ``metric`` or ``normalized`` target."""
    if target not in TARGETS:
        raise ValueError(f"target={target!r}: expected one of {TARGETS}")
    common: dict[str, Any] = {"target": target, "max_depth": MAX_DEPTH[target], "preset": name}
    if name == "paper":
        return DepthConfig(
            # The published fine-tuning's sizes: MiT-b4, full 640 x 480 frames, Adam at a
            # constant 3e-5, batch 12, 5 epochs of 3 views per object (~2,000 steps an epoch on
            # 8,053 training objects). Its random 448 x 576 training crops are not reproduced:
            # whole frames train. It started from GLPDepth's NYU-v2 checkpoint; nothing is
            # downloaded here, so that is `--init vinvino02/glpn-nyu` (or a local copy) and the
            # default is random weights. Unit inputs (x / 255), as that checkpoint was trained.
            input_norm="unit",
            **common,
        )
    if name != "cpu":
        raise ValueError(f"preset={name!r}: expected one of {PRESETS}")
    return DepthConfig(
        # MiT-b0, the smallest MiT: a b4 step costs many times more.
        hidden_sizes=(32, 64, 160, 256),
        depths=(2, 2, 2, 2),
        # GLPDepth's 64-channel decoder dominates the step at small inputs (its head runs at
        # full resolution); 32 channels cut the step's largest cost.
        decoder_hidden_size=32,
        # 128 px squares around the object: a whole 640 x 480 frame resized to 128 px leaves
        # the object too few pixels for its shape; in the mask crop it spans ``mask_fill`` of
        # the square.
        image_size_px=128,
        crop="mask",
        # From random init: a higher rate than fine-tuning, warmed up, then decayed.
        lr=3e-4,
        schedule="cosine",
        warmup_steps=50,
        lr_min=3e-6,
        weight_decay=0.01,
        batch_size=8,
        # The preset's CPU budget on two cores, reading 8 views a step included (run times
        # in benchmarks/RESULTS.md, Depth).
        steps=1000,
        checkpoint_every=50,
        log_every=10,
        eval_batch_size=8,
        **common,
    )
