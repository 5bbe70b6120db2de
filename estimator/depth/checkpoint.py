"""Depth checkpoints: one file with the DepthConfig, the weights, and (in ``checkpoint.pt``) the
optimizer, step and RNG state for resuming. Written atomically (tmp file + rename); run folders
use the estimator's names (final.pt, checkpoint.pt) and ``resolve_checkpoint``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import transformers

import masslift
from masslift.estimator.checkpoint import read_state, write_state
from masslift.estimator.config import from_dict, to_dict
from masslift.estimator.depth.config import DepthConfig
from masslift.estimator.depth.model import DepthModel

FORMAT = "masslift.estimator.depth.checkpoint/1"
# Every key save_checkpoint writes: a checkpoint without one was written by other code.
_REQUIRED = (
    "format", "config", "model", "optimizer", "step", "rng_state", "history", "metrics",
    "versions",
)  # fmt: skip


def save_checkpoint(
    path: str | Path,
    model: DepthModel,
    config: DepthConfig,
    step: int,
    optimizer: torch.optim.Optimizer | None = None,
    rng_state: torch.Tensor | None = None,
    history: list[dict[str, Any]] | None = None,
    metrics: dict[str, Any] | None = None,
) -> Path:
    state = {
        "format": FORMAT,
        "config": to_dict(config),
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optimizer": None if optimizer is None else optimizer.state_dict(),
        "step": int(step),
        "rng_state": rng_state,
        "history": history or [],
        "metrics": metrics,
        "versions": {
            "masslift": masslift.__version__,
            "torch": str(torch.__version__),
            "transformers": transformers.__version__,
        },
    }
    return write_state(path, state)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a depth checkpoint (tensors on the CPU); ``config`` as a DepthConfig."""
    state = read_state(path, FORMAT, _REQUIRED, "masslift depth")
    state["config"] = from_dict(DepthConfig, state["config"], where=f"{path}: config")
    return state


def model_from_checkpoint(state: dict[str, Any], device: str | torch.device = "cpu") -> DepthModel:
    model = DepthModel(state["config"])
    model.load_state_dict(state["model"])
    return model.to(device).eval()
