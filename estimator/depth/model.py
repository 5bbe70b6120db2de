"""GLPDepth: ``transformers.GLPNForDepthEstimation`` with our input normalisation, output scale
and SILog loss (``forward -> (depth, loss)``).

GLPN's head is ``sigmoid * GLPNConfig.max_depth``, and transformers types that field as an int;
the wrapped model keeps it at 1 and multiplies by ``DepthConfig.max_depth`` (2.63 for the
normalized target), which is also how a pretrained checkpoint is re-scaled for fine-tuning.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from torch import nn
from transformers import GLPNConfig, GLPNForDepthEstimation

from masslift.estimator.depth.config import SIZE_MULTIPLE_PX, DepthConfig
from masslift.estimator.model import seeded_torch

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# Depth floor inside the logarithms: the sigmoid can underflow to exactly 0.
LOG_EPS = 1e-6
ARCH_FIELDS = (
    "hidden_sizes",
    "depths",
    "num_attention_heads",
    "sr_ratios",
    "mlp_ratios",
    "decoder_hidden_size",
    "drop_path_rate",
)
# GLPNConfig fields DepthConfig does not carry: a checkpoint to start from must use these.
_FIXED = {"num_channels": 3, "patch_sizes": [7, 3, 3, 3], "strides": [4, 2, 2, 2]}
_HUB_ID = re.compile(r"^[A-Za-z0-9_][\w.-]*(/[\w.-]+)?$")


def glpn_config(config: DepthConfig) -> GLPNConfig:
    arch: dict[str, Any] = {
        k: list(v) if isinstance(v, tuple) else v for k, v in _arch(config).items()
    }
    return GLPNConfig(num_encoder_blocks=len(config.hidden_sizes), **arch, max_depth=1)


def _arch(config: DepthConfig) -> dict[str, Any]:
    return {k: getattr(config, k) for k in ARCH_FIELDS}


def silog_loss(
    pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor | None = None, lambd: float = 0.5
) -> torch.Tensor:
    """Mean over views of ``sqrt(mean d^2 - lambd (mean d)^2)``, ``d = ln pred - ln target`` on
    each view's valid pixels (``valid`` and target > 0). All (B, H, W); ValueError names any
    view without a valid pixel."""
    ok = target > 0 if valid is None else valid & (target > 0)
    counts = ok.flatten(1).sum(1)  # (B,)
    empty = torch.nonzero(counts == 0).flatten().tolist()
    if empty:
        raise ValueError(f"silog_loss: view(s) {empty} of the batch have no valid depth pixels")
    d = torch.log(pred.clamp_min(LOG_EPS)) - torch.log(target.clamp_min(LOG_EPS))
    d = torch.where(ok, d, torch.zeros_like(d))  # (B, H, W)
    mean_d = d.flatten(1).sum(1) / counts
    mean_d2 = (d * d).flatten(1).sum(1) / counts
    # The floor keeps the gradient finite when a view is predicted exactly.
    return (mean_d2 - lambd * mean_d**2).clamp_min(1e-12).sqrt().mean()


class DepthModel(nn.Module):
    """GLPN for one DepthConfig. ``rgb (B, H, W, 3)`` uint8 in, depth (B, H, W) in the
    config's target unit out; H and W multiples of 32."""

    mean: torch.Tensor  # (1, 3, 1, 1) buffers of the input normalisation
    std: torch.Tensor

    def __init__(self, config: DepthConfig, glpn: GLPNForDepthEstimation | None = None) -> None:
        super().__init__()
        self.config = config
        self.glpn = glpn if glpn is not None else GLPNForDepthEstimation(glpn_config(config))
        self.glpn.config.max_depth = 1  # the scale is config.max_depth (module docstring)
        if config.input_norm == "imagenet":
            mean, std = IMAGENET_MEAN, IMAGENET_STD
        else:
            mean, std = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)

    def pixel_values(self, rgb: torch.Tensor) -> torch.Tensor:
        """``(B, H, W, 3)`` uint8 to GLPN's ``(B, 3, H, W)`` float input."""
        if rgb.dim() != 4 or rgb.shape[-1] != 3 or rgb.dtype != torch.uint8:
            raise ValueError(f"rgb must be uint8 (B, H, W, 3), got {rgb.dtype} {tuple(rgb.shape)}")
        h, w = rgb.shape[1:3]
        if h % SIZE_MULTIPLE_PX or w % SIZE_MULTIPLE_PX:
            raise ValueError(f"rgb is {h} x {w} px: GLPN needs multiples of {SIZE_MULTIPLE_PX}")
        x = rgb.permute(0, 3, 1, 2).float() / 255.0
        return (x - self.mean) / self.std

    def forward(
        self,
        rgb: torch.Tensor,
        target: torch.Tensor | None = None,
        valid: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        unit = self.glpn(pixel_values=self.pixel_values(rgb)).predicted_depth  # (B, H, W)
        depth = unit * self.config.max_depth
        loss = None if target is None else silog_loss(depth, target, valid)
        return depth, loss


def build_model(
    config: DepthConfig, seed: int, glpn: GLPNForDepthEstimation | None = None
) -> DepthModel:
    """A DepthModel with weights from ``glpn`` (see :func:`load_pretrained`) or a seeded init."""
    with seeded_torch(seed):
        return DepthModel(config, glpn)


def load_pretrained(path_or_id: str) -> GLPNForDepthEstimation:
    """``GLPNForDepthEstimation.from_pretrained`` of a local folder or a hub id, with errors
    that say which (a missing folder, or a hub id that cannot be fetched offline)."""
    path = Path(path_or_id).expanduser()
    if path.exists():
        if not (path / "config.json").is_file():
            raise FileNotFoundError(f"--init {path}: no config.json (not a save_pretrained folder)")
        try:
            return GLPNForDepthEstimation.from_pretrained(path)
        except (OSError, ValueError, TypeError) as e:
            raise ValueError(f"--init {path}: not a loadable GLPN model ({e})") from None
    if not _HUB_ID.match(path_or_id):
        raise FileNotFoundError(f"--init {path_or_id}: folder not found")
    try:  # the local hub cache first: no network needed when it was fetched before
        return GLPNForDepthEstimation.from_pretrained(path_or_id, local_files_only=True)
    except OSError:
        pass
    reason = _hub_unreachable()
    if reason is None:
        try:
            return GLPNForDepthEstimation.from_pretrained(path_or_id)
        except Exception as e:  # the hub client raises many kinds when it cannot connect
            reason = f"{type(e).__name__}: {e}"
    raise RuntimeError(
        f"--init {path_or_id!r}: no such local folder, and the hub model could not be loaded "
        f"({reason}). Without network, save it where there is one "
        "(GLPNForDepthEstimation.from_pretrained(ID).save_pretrained(FOLDER)) and pass "
        "--init FOLDER"
    )


def _hub_unreachable() -> str | None:
    """Why the hub cannot be reached, found quickly (the hub client itself retries for long)."""
    import socket
    from urllib.parse import urlparse

    from huggingface_hub import constants

    if constants.HF_HUB_OFFLINE:
        return "HF_HUB_OFFLINE is set"
    host = urlparse(constants.ENDPOINT).hostname or "huggingface.co"
    try:
        socket.getaddrinfo(host, 443)
    except OSError as e:
        return f"no network: cannot resolve {host} ({e})"
    return None


def config_with_init(config: DepthConfig, glpn: GLPNForDepthEstimation, where: str) -> DepthConfig:
    """``config`` with its architecture fields taken from a pretrained model, so checkpoints
    describe the network they hold; ValueError if the model differs where DepthConfig cannot."""
    hf = glpn.config
    for key, value in _FIXED.items():
        got = getattr(hf, key)
        if (list(got) if isinstance(got, list | tuple) else got) != value:
            raise ValueError(f"{where}: {key}={got!r} is not supported (expected {value!r})")
    arch: dict[str, Any] = {}
    for key in ARCH_FIELDS:
        value = getattr(hf, key)
        arch[key] = tuple(value) if isinstance(value, list | tuple) else value
    return replace(config, **arch)
