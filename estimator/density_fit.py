"""Fitting the density head's exponential activation to a dataset's density distribution.

The activation ``rho(x) = exp(b (x - c)) / a`` maps the head's pre-activation to a density. As
fitted by image2mass, x in [0, 1] spans its data's density range: rho(0) ~ 13 kg/m^3 (the
lightest items), rho(1) ~ 1000 kg/m^3 (water-dense ones). We fit the same form as the quantile
function of the data: with the densities sorted and q_i = (i + 1/2) / n their quantile levels,
least squares on ``ln rho_i = ln(1/a) + b (q_i - c)``. The form has one redundant parameter (a and
c trade off), so c is fixed at 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from masslift.estimator.config import from_dict, to_dict
from masslift.estimator.datasets import open_dataset
from masslift.estimator.heads import DensityActivationConfig
from masslift.fileio import atomic_write_json, read_json

VOLUME_KINDS = ("solid", "bbox")
# The levels of DatasetDensityFit.quantiles_kg_m3: min, p10, median, p90, max.
QUANTILE_LEVELS = (0.0, 0.1, 0.5, 0.9, 1.0)


def object_densities(objects: pd.DataFrame, volume: str = "solid") -> np.ndarray:
    """Density in kg/m^3 per object row: mass over the solid volume or the bounding-box volume."""
    if volume not in VOLUME_KINDS:
        raise ValueError(f"volume={volume!r}: expected one of {VOLUME_KINDS}")
    needed = (
        ["mass_kg", "volume_m3"]
        if volume == "solid"
        else ["mass_kg", "dim_x_m", "dim_y_m", "dim_z_m"]
    )
    missing = [c for c in needed if c not in objects.columns]
    if missing:
        raise ValueError(f"objects table lacks column(s) {missing}")
    mass = objects["mass_kg"].to_numpy(dtype=np.float64)
    if volume == "solid":
        vol = objects["volume_m3"].to_numpy(dtype=np.float64)
    else:
        vol = objects[["dim_x_m", "dim_y_m", "dim_z_m"]].to_numpy(dtype=np.float64).prod(axis=1)
    bad = ~(np.isfinite(mass) & np.isfinite(vol) & (mass > 0) & (vol > 0))
    if bad.any():
        row = objects.iloc[int(np.flatnonzero(bad)[0])]
        raise ValueError(
            f"object {row.get('object_id', '?')}: mass_kg and the {volume} volume must be finite and > 0"
        )
    return mass / vol


def fit_density_activation(densities_kg_m3: np.ndarray) -> DensityActivationConfig:
    """Least-squares fit of the activation to the empirical quantile function (module docstring)."""
    rho = np.sort(np.asarray(densities_kg_m3, dtype=np.float64).ravel())
    if rho.size < 2:
        raise ValueError(
            f"fitting the density activation needs at least 2 densities, got {rho.size}"
        )
    if not np.all(np.isfinite(rho)) or rho[0] <= 0:
        raise ValueError("densities must be finite and > 0")
    q = (np.arange(rho.size) + 0.5) / rho.size
    b, intercept = np.polyfit(q, np.log(rho), 1)
    if not b > 1e-6:  # equal densities fit a slope of rounding noise
        raise ValueError(
            f"densities have no spread ({rho[0]:.4g} to {rho[-1]:.4g} kg/m^3): the activation's "
            "slope would not be positive"
        )
    return DensityActivationConfig(a=float(np.exp(-intercept)), b=float(b), c=0.0)


def dataset_objects(dataset: object) -> pd.DataFrame:
    """The per-object table of a dataset (``dataset.objects``), limited to its split if it has one."""
    objects = getattr(dataset, "objects", None)
    if not isinstance(objects, pd.DataFrame):
        raise ValueError(
            f"{type(dataset).__name__} has no `objects` table; the density fit needs per-object "
            "mass and volume"
        )
    split = getattr(dataset, "split", None)
    if "split" in objects.columns and split in ("train", "test"):
        objects = objects[objects["split"] == split]
    if objects.empty:
        raise ValueError(f"{type(dataset).__name__}: no objects in split {split!r}")
    return objects


@dataclass(frozen=True)
class DatasetDensityFit:
    """The activation fitted to a dataset split's object densities, and what it was fitted on."""

    activation: DensityActivationConfig
    n_objects: int
    volume: str
    split: str
    quantiles_kg_m3: tuple[float, ...]  # at QUANTILE_LEVELS

    def record(self) -> dict[str, Any]:
        """The JSON of ``masslift fit-density --out`` (what :func:`read_density_fit` reads)."""
        return {
            "activation": to_dict(self.activation),
            "n_objects": self.n_objects,
            "volume": self.volume,
            "split": self.split,
            "quantiles_kg_m3": list(self.quantiles_kg_m3),
        }


def fit_dataset_density(
    root: str | Path, split: str = "train", volume: str = "solid", out: str | Path | None = None
) -> DatasetDensityFit:
    """Fit the activation to the densities of ``split``'s objects of the datagen dataset
    ``root`` (mass over the ``volume`` kind); with ``out``, also write the fit there as JSON."""
    rho = object_densities(dataset_objects(open_dataset(root, split)), volume)
    fit = DatasetDensityFit(
        activation=fit_density_activation(rho),
        n_objects=len(rho),
        volume=volume,
        split=split,
        quantiles_kg_m3=tuple(float(v) for v in np.quantile(rho, QUANTILE_LEVELS)),
    )
    if out is not None:
        atomic_write_json(out, fit.record())
    return fit


def read_density_fit(path: str | Path) -> DensityActivationConfig:
    """The activation in a JSON file: a :meth:`DatasetDensityFit.record` or the bare
    ``{"a", "b", "c"}`` of a ``DensityActivationConfig``."""
    fit = read_json(path)
    fit = fit.get("activation", fit) if isinstance(fit, dict) else fit
    return from_dict(DensityActivationConfig, fit, where=str(path))
