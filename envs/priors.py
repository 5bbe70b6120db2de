"""Mass priors: what the robot believes the object weighs before it touches it.

A prior is asked once per episode, at reset, after the object has settled on the table. It may
use the object's record (the oracles), nothing (constant, none), or the robot's Kinect view
(``EstimatorPrior``, which renders the scene exactly as a robot camera would see it and runs the
trained estimator). The answer goes into the observation (``mass_prior`` in log-kg with a
``mass_prior_valid`` flag) and into ``info``.

``make_prior`` turns the strings used by the CLI and ``gymnasium.make(prior=...)`` into priors:
``none``, ``oracle``, ``noisy:SIGMA_LOG``, ``constant:MASS_KG``, ``estimator:CHECKPOINT`` (a
checkpoint file or a ``masslift train`` run folder).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from masslift.assets.object_asset import ObjectAsset
from masslift.datagen.camera import RGBDFrame


@dataclass(frozen=True)
class PriorContext:
    """What a prior may look at: the object record, the env's generator and its camera."""

    asset: ObjectAsset
    np_random: np.random.Generator
    # Renders the robot's Kinect view now (640 x 480); mask = the object's pixels.
    observe: Callable[[], RGBDFrame]


class MassPrior(ABC):
    """Interface: ``estimate_kg(ctx)`` returns a mass in kg, or None for "no prior"."""

    name: str = "prior"

    @abstractmethod
    def estimate_kg(self, ctx: PriorContext) -> float | None:
        """The prior mass for the object in ``ctx`` (positive, finite) or None."""

    def spec(self) -> str:
        """The ``make_prior`` string that rebuilds this prior."""
        return self.name


class NoPrior(MassPrior):
    """No information: controllers fall back to their default (e.g. maximum grip force)."""

    name = "none"

    def estimate_kg(self, ctx: PriorContext) -> None:
        return None


class OraclePrior(MassPrior):
    """The true mass."""

    name = "oracle"

    def estimate_kg(self, ctx: PriorContext) -> float:
        return float(ctx.asset.mass_kg)


class NoisyOraclePrior(MassPrior):
    """The true mass times ``exp(sigma_log * N(0, 1))``: an estimator with log-normal error.

    ``sigma_log`` is the standard deviation of ln(estimate / truth); for a Gaussian it relates to
    the ALDE metric by ALDE = sigma_log * sqrt(2 / pi).
    """

    name = "noisy"

    def __init__(self, sigma_log: float) -> None:
        if not (math.isfinite(sigma_log) and sigma_log >= 0):
            raise ValueError(f"NoisyOraclePrior: sigma_log must be >= 0, got {sigma_log!r}")
        self.sigma_log = float(sigma_log)

    def estimate_kg(self, ctx: PriorContext) -> float:
        return float(ctx.asset.mass_kg * math.exp(self.sigma_log * ctx.np_random.standard_normal()))

    def spec(self) -> str:
        return f"noisy:{self.sigma_log!r}"


class ConstantPrior(MassPrior):
    """The same mass for every object (e.g. the median of the object set)."""

    name = "constant"

    def __init__(self, mass_kg: float) -> None:
        if not (math.isfinite(mass_kg) and mass_kg > 0):
            raise ValueError(f"ConstantPrior: mass_kg must be positive, got {mass_kg!r}")
        self.mass_kg = float(mass_kg)

    def estimate_kg(self, ctx: PriorContext) -> float:
        return self.mass_kg

    def spec(self) -> str:
        return f"constant:{self.mass_kg!r}"


class EstimatorPrior(MassPrior):
    """The trained visual estimator, run on the robot's Kinect view of the scene at reset.

    The view is rendered by the env (640 x 480, the sensor the estimator was trained with), the
    object's mask comes from MuJoCo's segmentation render, and ``MassEstimator.predict(rgb,
    depth_m, K, mask)`` gives the mass. With ``isolate`` (default) pixels outside the mask are
    set to the dataset's background (white RGB, zero depth), as a robot's segmentation would
    before calling a model trained on isolated objects. The checkpoint is loaded lazily, once
    per process, so the prior pickles (for async vector envs) as its path.
    """

    name = "estimator"

    def __init__(
        self, checkpoint: str | Path, *, device: str = "cpu", isolate: bool = True, estimator=None
    ) -> None:
        self.checkpoint = Path(checkpoint)
        self.device = device
        self.isolate = isolate
        # Tests and callers may inject any object with the MassEstimator.predict signature.
        self._estimator = estimator
        if estimator is None:
            self.checkpoint = resolve_checkpoint(self.checkpoint)

    @property
    def estimator(self):
        if self._estimator is None:
            from masslift.estimator.inference import MassEstimator

            self._estimator = MassEstimator.from_checkpoint(self.checkpoint, device=self.device)
        return self._estimator

    def estimate_kg(self, ctx: PriorContext) -> float:
        estimator = self.estimator  # loaded on first use (torch is imported only then)
        frame = ctx.observe()
        if not frame.mask.any():
            raise RuntimeError(
                f"EstimatorPrior: object {ctx.asset.id!r} is not visible from the Kinect"
            )
        rgb, depth_m = frame.rgb, frame.depth_m
        if self.isolate:
            rgb = np.where(frame.mask[..., None], rgb, np.uint8(255))  # (H, W, 3), a new array
            depth_m = np.where(frame.mask, depth_m, np.float32(0.0))  # (H, W)
        mass_kg = float(np.asarray(estimator.predict(rgb, depth_m, frame.K, frame.mask)))
        if not (math.isfinite(mass_kg) and mass_kg > 0):
            raise RuntimeError(
                f"EstimatorPrior: estimator returned {mass_kg!r} kg for {ctx.asset.id!r}"
            )
        return mass_kg

    def spec(self) -> str:
        return f"estimator:{self.checkpoint}"

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        if state["checkpoint"].is_file():
            state["_estimator"] = None  # reloaded from the file in the receiving process
        return state


CHECKPOINT_NAMES = ("final.pt", "checkpoint.pt")  # what ``masslift train`` leaves in a run folder


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or a ``masslift train`` run folder's final (else latest) checkpoint."""
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        for name in CHECKPOINT_NAMES:
            if (path / name).is_file():
                return path / name
        raise FileNotFoundError(f"{path}: run folder has no {' or '.join(CHECKPOINT_NAMES)}")
    raise FileNotFoundError(f"{path}: estimator checkpoint or run folder not found")


PRIOR_SPECS = ("none", "oracle", "noisy:SIGMA_LOG", "constant:MASS_KG", "estimator:CHECKPOINT")


def make_prior(spec: str | MassPrior | None) -> MassPrior:
    """A prior from a spec string (see module docstring), an instance, or None (= no prior)."""
    if spec is None:
        return NoPrior()
    if isinstance(spec, MassPrior):
        return spec
    if not isinstance(spec, str):
        raise ValueError(f"prior must be a MassPrior or one of {PRIOR_SPECS}, got {spec!r}")
    kind, _, arg = spec.partition(":")
    kind = kind.strip().lower()
    if kind in ("none", "no") and not arg:
        return NoPrior()
    if kind == "oracle" and not arg:
        return OraclePrior()
    try:
        if kind in ("noisy", "noisy_oracle") and arg:
            return NoisyOraclePrior(float(arg))
        if kind == "constant" and arg:
            return ConstantPrior(float(arg))
    except ValueError as e:
        raise ValueError(f"prior {spec!r}: {e}") from None
    if kind == "estimator" and arg:
        return EstimatorPrior(arg)
    raise ValueError(f"prior {spec!r} not understood; expected one of {PRIOR_SPECS}")
