"""Mass estimates with uncertainty, and fusing several views of one object (numpy only).

A :class:`MassEstimate` is a log-normal-style belief: ``ln m ~ (ln mass_kg, sigma_log)``, where
``sigma_log`` is the standard deviation of ln(mass) the model predicts (NaN when the model has
no uncertainty head). The envs import this module, so it must not import torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MassEstimate:
    """A mass belief: floats for one view, ``(B,)`` arrays for a batch of views."""

    mass_kg: float | np.ndarray
    # Standard deviation of ln(mass); NaN when the model does not predict one.
    sigma_log: float | np.ndarray

    def __float__(self) -> float:
        return float(self.mass_kg)


def fuse_views(mass_kg: np.ndarray, sigma_log: np.ndarray) -> MassEstimate:
    """One estimate from K views of the same object, fused in log space.

    The log masses are averaged with weights ``1 / sigma^2`` (equal weights when any sigma is
    NaN). Views of one object share the object and the model's bias, so their errors are far
    from independent: the fused sigma is not shrunk by sqrt(K) but is the spread of the
    precision-weighted mixture, the harmonic mean of the variances plus the views'
    disagreement. K identical views therefore give back exactly the single view.
    """
    m = np.asarray(mass_kg, dtype=np.float64).reshape(-1)  # (K,)
    s = np.asarray(sigma_log, dtype=np.float64).reshape(-1)  # (K,)
    if m.size == 0 or m.shape != s.shape:
        raise ValueError(f"fuse_views: need K >= 1 masses and sigmas, got {m.shape} and {s.shape}")
    if not np.all(np.isfinite(m) & (m > 0)):
        raise ValueError(f"fuse_views: masses must be finite and > 0, got {m.tolist()}")
    log_m = np.log(m)
    if np.any(np.isnan(s)):
        mean = float(log_m.mean())
        return MassEstimate(math.exp(mean), math.nan)
    if not np.all(np.isfinite(s) & (s > 0)):
        raise ValueError(f"fuse_views: sigma_log must be finite and > 0, got {s.tolist()}")
    w = 1.0 / s**2  # (K,)
    mean = float(np.sum(w * log_m) / w.sum())
    variance = float((w.size + np.sum(w * (log_m - mean) ** 2)) / w.sum())
    return MassEstimate(math.exp(mean), math.sqrt(variance))
