"""Mass priors: what the robot believes the object weighs before it touches it.

A prior is asked once per episode, at reset, after the object has settled on the table. It may
use the object's record (the oracles), nothing (constant, none), or the robot's Kinect views
(``EstimatorPrior``, which renders the scene exactly as a robot camera would see it and runs the
trained estimator). Its answer is a ``MassEstimate``: the mass and ``sigma_log``, the standard
deviation of ln(mass) the prior believes it has (NaN: the prior does not say). It goes into the
observation (``mass_prior`` in log-kg with a ``mass_prior_valid`` flag, and in the v1 envs
``mass_prior_sigma``) and into ``info``.

Per prior, ``sigma_log`` is: ``oracle`` 0; ``noisy:S`` S; ``constant:KG:S`` S (``constant``
alone, in the CLIs: the spread of the training masses, ``mass_spread_log``; ``constant:KG``:
unknown); ``estimator`` / ``python`` the estimator's (fused over ``prior_views`` views; unknown
for an estimator that returns a plain mass); ``csv`` the optional ``sigma_log`` column; ``none``
gives no estimate at all.

``make_prior`` turns the strings used by the CLI and ``gymnasium.make(prior=...)`` into priors:
``none``, ``oracle``, ``noisy:SIGMA_LOG``, ``constant:MASS_KG[:SIGMA_LOG]``,
``estimator:CHECKPOINT`` (a checkpoint file or a ``masslift train`` run folder), and two ways to
plug in an estimator of your own: ``python:MODULE:FACTORY`` (``MODULE`` a module name or a
``.py`` file; ``FACTORY()`` returns an object following ``MassEstimatorLike``) and ``csv:PATH``
(masses predicted elsewhere, a row per object: ``object_id,mass_kg[,sigma_log]``).
"""

from __future__ import annotations

import csv
import hashlib
import importlib
import importlib.util
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from masslift.assets.object_asset import ObjectAsset
from masslift.core.fusion import MassEstimate, fuse_views
from masslift.sensor.camera import RGBDFrame


@dataclass(frozen=True)
class PriorContext:
    """What a prior may look at: the object record, the env's generator and its camera."""

    asset: ObjectAsset
    np_random: np.random.Generator
    # observe(view) renders the robot's Kinect view ``view`` (0: the rig's own pose; see
    # ``MassLiftEnv``'s ``prior_views``) now, 640 x 480; mask = the object's pixels.
    observe: Callable[..., RGBDFrame]
    views: int = 1  # how many views a view-based prior fuses (the env's prior_views)


def is_sigma_log(value: float) -> bool:
    """Whether ``value`` is a prior's sigma_log: finite and >= 0, or NaN (unknown)."""
    return math.isnan(value) or (math.isfinite(value) and value >= 0)


def _check_sigma_log(sigma_log: float, who: str) -> float:
    """``sigma_log`` given by a user as a float; ValueError naming it unless ``is_sigma_log``."""
    value = float(sigma_log)
    if not is_sigma_log(value):
        raise ValueError(f"{who}: sigma_log must be >= 0 (or NaN: unknown), got {sigma_log!r}")
    return value


def checked_estimate(
    mass_kg: float, sigma_log: float, source: str, about: str = ""
) -> MassEstimate:
    """A ``MassEstimate`` of floats from what ``source`` computed (``about``: e.g. " for
    'mug_3'"); RuntimeError "``source`` returned ..." unless the mass is positive and finite
    and ``is_sigma_log(sigma_log)``."""
    mass_kg, sigma_log = float(mass_kg), float(sigma_log)
    if not (math.isfinite(mass_kg) and mass_kg > 0):
        raise RuntimeError(f"{source} returned {mass_kg!r} kg{about}")
    if not is_sigma_log(sigma_log):
        raise RuntimeError(
            f"{source} returned sigma_log {sigma_log!r}{about}; expected >= 0 (or NaN: unknown)"
        )
    return MassEstimate(mass_kg, sigma_log)


class MassPrior(ABC):
    """Interface: ``estimate(ctx)`` returns a ``MassEstimate`` (mass in kg, ``sigma_log``, NaN
    when unknown), or None for "no prior"."""

    name: str = "prior"

    @abstractmethod
    def estimate(self, ctx: PriorContext) -> MassEstimate | None:
        """The prior for the object in ``ctx`` (mass positive and finite) or None."""

    def estimate_kg(self, ctx: PriorContext) -> float | None:
        """The prior mass in kg alone (None: no prior)."""
        estimate = self.estimate(ctx)
        return None if estimate is None else float(estimate.mass_kg)

    def spec(self) -> str:
        """The ``make_prior`` string that rebuilds this prior."""
        return self.name


class NoPrior(MassPrior):
    """No information: controllers fall back to their default (e.g. maximum grip force)."""

    name = "none"

    def estimate(self, ctx: PriorContext) -> None:
        return None


class OraclePrior(MassPrior):
    """The true mass, with certainty (sigma_log 0)."""

    name = "oracle"

    def estimate(self, ctx: PriorContext) -> MassEstimate:
        return MassEstimate(float(ctx.asset.mass_kg), 0.0)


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

    def estimate(self, ctx: PriorContext) -> MassEstimate:
        noise = self.sigma_log * ctx.np_random.standard_normal()
        return MassEstimate(float(ctx.asset.mass_kg * math.exp(noise)), self.sigma_log)

    def spec(self) -> str:
        return f"noisy:{self.sigma_log!r}"


class ConstantPrior(MassPrior):
    """The same mass for every object (e.g. the median of the object set), with the spread
    ``sigma_log`` of that set if given (``mass_spread_log``), else an unknown one."""

    name = "constant"

    def __init__(self, mass_kg: float, sigma_log: float | None = None) -> None:
        if not (math.isfinite(mass_kg) and mass_kg > 0):
            raise ValueError(f"ConstantPrior: mass_kg must be positive, got {mass_kg!r}")
        self.mass_kg = float(mass_kg)
        self.sigma_log = None
        if sigma_log is not None:
            value = _check_sigma_log(sigma_log, "ConstantPrior")
            self.sigma_log = None if math.isnan(value) else value

    def estimate(self, ctx: PriorContext) -> MassEstimate:
        return MassEstimate(self.mass_kg, math.nan if self.sigma_log is None else self.sigma_log)

    def spec(self) -> str:
        sigma = "" if self.sigma_log is None else f":{self.sigma_log!r}"
        return f"constant:{self.mass_kg!r}{sigma}"


@runtime_checkable
class MassEstimatorLike(Protocol):
    """What a visual mass estimator plugged in as a prior provides; ``MassEstimator`` is one.

    ``predict`` gets one 640 x 480 Kinect view: ``rgb`` (H, W, 3) uint8, ``depth_m`` (H, W)
    float32 planar depth in metres (0 = no return), ``K`` (3, 3) intrinsics in pixels and
    ``mask`` (H, W) bool, the object's pixels (outside it: white RGB, zero depth). It returns the
    mass in kg: a float, or any object with a ``mass_kg`` attribute and optionally a
    ``sigma_log`` one (``MassEstimate``: the standard deviation of ln mass; missing or NaN:
    unknown).
    """

    def predict(
        self, rgb: np.ndarray, depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray
    ) -> Any: ...


def isolated(frame: RGBDFrame) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (H, W, 3) uint8, depth_m (H, W) float32), new arrays: the object's pixels kept, the
    rest set to the dataset's background (white, no depth), as a robot's segmentation would."""
    rgb = np.where(frame.mask[..., None], frame.rgb, np.uint8(255))
    depth_m = np.where(frame.mask, frame.depth_m, np.float32(0.0))
    return rgb, depth_m


def _scalar(value: Any) -> float:
    """A float from a number or a one-element array; TypeError or ValueError otherwise."""
    return float(np.asarray(value, dtype=np.float64).reshape(()))


def _estimate_from_prediction(result: Any, who: str, object_id: str) -> MassEstimate:
    """The ``MassEstimate`` (sigma NaN when not given) of a ``predict`` result: a float, or an
    object with ``mass_kg`` and optionally ``sigma_log``; RuntimeError naming what came back
    otherwise."""
    try:
        mass_kg = _scalar(getattr(result, "mass_kg", result))
        sigma = getattr(result, "sigma_log", None)
        sigma_log = math.nan if sigma is None else _scalar(sigma)
    except (TypeError, ValueError):
        raise RuntimeError(
            f"{who}: predict returned {result!r} ({type(result).__name__}) for {object_id!r}; "
            "expected a mass in kg (a float, or an object with a mass_kg attribute)"
        ) from None
    return checked_estimate(mass_kg, sigma_log, f"{who}: estimator", f" for {object_id!r}")


class ViewPrior(MassPrior):
    """A prior that runs a ``MassEstimatorLike`` on the robot's Kinect views at reset, one
    ``predict`` per view (``ctx.views`` of them, fused by ``fuse_views``; one view is returned
    as the estimator gave it); a subclass says where its estimator comes from (``estimator``)
    and how it rebuilds (``spec``)."""

    isolate: bool = True

    @property
    @abstractmethod
    def estimator(self) -> MassEstimatorLike:
        """The estimator, built on first use in this process."""

    def estimate(self, ctx: PriorContext) -> MassEstimate:
        estimator = self.estimator  # loaded on first use (torch is imported only then)
        who = type(self).__name__
        views = []
        for view in range(ctx.views):
            frame = ctx.observe(view)
            if not frame.mask.any():
                raise RuntimeError(
                    f"{who}: object {ctx.asset.id!r} is not visible from the Kinect (view {view})"
                )
            rgb, depth_m = isolated(frame) if self.isolate else (frame.rgb, frame.depth_m)
            result = estimator.predict(rgb, depth_m, frame.K, frame.mask)
            views.append(_estimate_from_prediction(result, who, ctx.asset.id))
        if len(views) == 1:
            return views[0]
        return fuse_views(
            np.array([v.mass_kg for v in views]), np.array([v.sigma_log for v in views])
        )


class EstimatorPrior(ViewPrior):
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
            from masslift.estimator.runs import resolve_checkpoint

            self.checkpoint = resolve_checkpoint(self.checkpoint)

    @property
    def estimator(self):
        if self._estimator is None:
            from masslift.estimator.inference import MassEstimator

            self._estimator = MassEstimator.from_checkpoint(self.checkpoint, device=self.device)
        return self._estimator

    def spec(self) -> str:
        return f"estimator:{self.checkpoint}"

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        if state["checkpoint"].is_file():
            state["_estimator"] = None  # reloaded from the file in the receiving process
        return state


def load_factory(target: str) -> Callable[[], Any]:
    """``MODULE:FACTORY`` -> the callable; MODULE is a module name or a path to a ``.py`` file."""
    module_name, sep, attr = target.rpartition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"prior 'python:{target}': expected python:MODULE:FACTORY")
    if module_name.endswith(".py"):
        path = Path(module_name)
        if not path.is_file():
            raise ValueError(f"prior 'python:{target}': file {path} not found")
        spec = importlib.util.spec_from_file_location(f"masslift_plugin_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    else:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            raise ValueError(f"prior 'python:{target}': cannot import {module_name!r} ({e})") from e
    factory = getattr(module, attr, None)
    if factory is None:
        raise ValueError(f"prior 'python:{target}': {module_name!r} has no function {attr!r}")
    if not callable(factory):
        raise ValueError(f"prior 'python:{target}': {attr!r} is not callable")
    return factory


class PluginPrior(ViewPrior):
    """Your own estimator: ``FACTORY()`` from ``python:MODULE:FACTORY``, run like the trained
    one on the robot's view. The factory is called once per process (here at once, so that a
    bad plug-in fails before any episode); the prior pickles as its target."""

    name = "python"

    def __init__(self, target: str, *, isolate: bool = True) -> None:
        self.target = target
        self.isolate = isolate
        self._estimator = self._build()

    def _build(self):
        estimator = load_factory(self.target)()
        if not isinstance(estimator, MassEstimatorLike):
            raise ValueError(
                f"prior 'python:{self.target}': the factory returned a "
                f"{type(estimator).__name__} without predict(rgb, depth_m, K, mask)"
            )
        return estimator

    @property
    def estimator(self):
        if self._estimator is None:
            self._estimator = self._build()
        return self._estimator

    def spec(self) -> str:
        return f"python:{self.target}"

    def __getstate__(self) -> dict[str, Any]:
        return {"target": self.target, "isolate": self.isolate, "_estimator": None}


class CsvPrior(MassPrior):
    """Masses predicted elsewhere: a CSV with a header and a row per object, ``object_id,mass_kg``
    and optionally ``sigma_log`` (the standard deviation of ln mass; an empty cell or no column:
    unknown); other columns are ignored. Read and checked at construction; an object without a
    row is an error naming it."""

    name = "csv"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            with open(self.path, newline="", encoding="utf-8-sig") as f:
                rows = list(csv.DictReader(f))
        except FileNotFoundError:
            raise FileNotFoundError(f"prior csv:{self.path}: file not found") from None
        missing = {"object_id", "mass_kg"} - set(rows[0] if rows else ())
        if missing:
            raise ValueError(f"prior csv:{self.path}: needs columns object_id and mass_kg")
        self.masses_kg: dict[str, float] = {}
        self.sigmas_log: dict[str, float] = {}  # NaN: unknown
        for line, row in enumerate(rows, start=2):
            oid, text = (row["object_id"] or "").strip(), (row["mass_kg"] or "").strip()
            try:
                mass = float(text)
            except ValueError:
                mass = math.nan
            if not oid or not (math.isfinite(mass) and mass > 0):
                raise ValueError(
                    f"prior csv:{self.path}, line {line}: need an object_id and a positive "
                    f"mass_kg, got {oid!r}, {text!r}"
                )
            if oid in self.masses_kg:
                raise ValueError(f"prior csv:{self.path}, line {line}: {oid!r} given twice")
            self.masses_kg[oid] = mass
            self.sigmas_log[oid] = self._sigma(row.get("sigma_log"), line)
        self.sha256 = hashlib.sha256(self.path.read_bytes()).hexdigest()

    def _sigma(self, cell: str | None, line: int) -> float:
        text = (cell or "").strip()
        if not text:
            return math.nan
        try:
            return _check_sigma_log(float(text), f"prior csv:{self.path}, line {line}")
        except ValueError:
            raise ValueError(
                f"prior csv:{self.path}, line {line}: sigma_log must be a number >= 0 (or "
                f"empty: unknown), got {text!r}"
            ) from None

    def estimate(self, ctx: PriorContext) -> MassEstimate:
        try:
            return MassEstimate(self.masses_kg[ctx.asset.id], self.sigmas_log[ctx.asset.id])
        except KeyError:
            raise ValueError(
                f"prior csv:{self.path}: no row for object {ctx.asset.id!r} "
                f"({len(self.masses_kg)} objects in the file)"
            ) from None

    def spec(self) -> str:
        return f"csv:{self.path}"


PRIOR_SPECS = (
    "none", "oracle", "noisy:SIGMA_LOG", "constant:MASS_KG[:SIGMA_LOG]", "estimator:CHECKPOINT",
    "python:MODULE:FACTORY", "csv:PATH",
)  # fmt: skip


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
            mass, _, sigma = arg.partition(":")
            return ConstantPrior(float(mass), float(sigma) if sigma else None)
    except ValueError as e:
        raise ValueError(f"prior {spec!r}: {e}") from None
    if kind == "estimator" and arg:
        return EstimatorPrior(arg)
    if kind == "python" and arg:
        return PluginPrior(arg)
    if kind == "csv" and arg:
        return CsvPrior(arg)
    raise ValueError(f"prior {spec!r} not understood; expected one of {PRIOR_SPECS}")
