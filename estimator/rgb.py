"""RGB encoder: torchvision DenseNet-121, then Linear(1000 -> E) -> BatchNorm -> ReLU (the seed code's)."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn as nn
import torchvision

PRECISIONS = ("fp32", "bf16")


@dataclass(frozen=True)
class RGBEncoderConfig:
    """DenseNet-121 image encoder (its output width is set by the model: E, or 2E alone)."""

    # None: random init (tests, CI, no network). "imagenet": torchvision's ImageNet file, only if
    # it is already in the torch hub cache (never downloaded). Anything else: a state-dict path.
    weights: str | None = None

    # NHWC layout: oneDNN's CPU convolutions are faster on it (training and inference).
    channels_last: bool = True
    # "bf16": DenseNet runs under torch.autocast in bfloat16 (weights, gradients and the heads
    # stay float32), in training and at inference alike so both see the same numerics. On a
    # CPU with AVX-512 BF16 DenseNet-121's step is faster (figures in benchmarks/RESULTS.md).
    precision: str = "fp32"

    def __post_init__(self) -> None:
        if self.weights is not None and not self.weights:
            raise ValueError("weights must be None, 'imagenet' or a file path, got ''")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision={self.precision!r}: expected one of {PRECISIONS}")


# torchvision's published DenseNet files use pre-1.0 key names ("norm.1"); this maps them.
_OLD_KEY = re.compile(
    r"^(.*denselayer\d+\.(?:norm|relu|conv))\.((?:[12])\.(?:weight|bias|running_mean|running_var))$"
)


def imagenet_weights_path() -> Path:
    """Where torchvision keeps DenseNet-121's ImageNet weights once downloaded."""
    url = torchvision.models.DenseNet121_Weights.IMAGENET1K_V1.url
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(url)


def load_densenet_weights(net: nn.Module, weights: str) -> None:
    """Load ``weights`` ("imagenet" or a file) into a DenseNet-121, never touching the network."""
    path = imagenet_weights_path() if weights == "imagenet" else Path(weights)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: DenseNet-121 weights not found (they are never downloaded; put the file "
            "there or train with weights=None)"
        )
    state = torch.load(path, map_location="cpu", weights_only=True)
    state = {(_OLD_KEY.sub(r"\1\2", k)): v for k, v in state.items()}
    net.load_state_dict(state)


class RGBEncoder(nn.Module):
    """``(B, 3, S, S)`` normalised images to ``(B, out_dim)`` embeddings."""

    def __init__(self, config: RGBEncoderConfig, out_dim: int, load_weights: bool = True) -> None:
        super().__init__()
        self.backbone = torchvision.models.densenet121(weights=None)
        if load_weights and config.weights is not None:
            load_densenet_weights(self.backbone, config.weights)
        self.memory_format = (
            torch.channels_last if config.channels_last else torch.contiguous_format
        )
        self.bf16 = config.precision == "bf16"
        self.backbone.to(memory_format=self.memory_format)
        # The seed code keeps DenseNet's 1000-way classifier and projects its output.
        self.project = nn.Sequential(nn.Linear(1000, out_dim), nn.BatchNorm1d(out_dim), nn.ReLU())

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = images.contiguous(memory_format=self.memory_format)
        with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            features = self.backbone(x)  # (B, 1000)
        return self.project(features.float())  # (B, out_dim)
