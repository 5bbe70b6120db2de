"""Density and volume heads; their product is the mass. Optionally a scale head.

Both heads: Linear(2E -> 512, no bias) -> BN -> ReLU -> Dropout -> Linear(512 -> 64) -> BN ->
ReLU -> Dropout -> Linear(64 -> 1). The density head ends in the fitted exponential
``rho = exp(b (x - c)) / a`` (kg/m^3), the volume head in ``ReLU(x) + eps`` (m^3; the paper's)
or ``softplus(x) + eps``. Given the cloud's measured box (``box_log_m3``), the volume head
predicts the fill ratio V / box instead, so size comes from the measurement and the network
only has to learn shape. With ``uncertainty`` set, a third head of the same shape predicts the
standard deviation of ln(mass), trained by the Laplace or Gaussian negative log-likelihood.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TypeVar

import torch
import torch.nn as nn
import torch.nn.functional as F

_Values = TypeVar("_Values", float, torch.Tensor)


@dataclass(frozen=True)
class DensityActivationConfig:
    """``rho = exp(b (x - c)) / a``. Defaults: image2mass's fit to its own density distribution
    (the ``paper`` preset); ``masslift fit-density`` refits them to a dataset."""

    a: float = 0.05809935762708783
    b: float = 4.309885529518155
    c: float = 0.05747969878947174

    def __post_init__(self) -> None:
        if not (self.a > 0 and self.b > 0 and math.isfinite(self.c)):
            raise ValueError(f"density activation needs a > 0, b > 0, finite c: {self}")

    def log_density(self, x: _Values) -> _Values:
        """ln rho for pre-activations ``x``; kept in log space so large x cannot overflow the loss."""
        return self.b * (x - self.c) - math.log(self.a)


VOLUME_ACTIVATIONS = ("relu", "softplus")
UNCERTAINTY = ("none", "laplace", "gaussian")
# Floor on the predicted sigma of ln(mass): a 2% error is below what a single view can resolve,
# and it keeps the NLL's log term bounded.
MIN_SIGMA_LOG = 0.02


@dataclass(frozen=True)
class HeadConfig:
    """The seed code's regression heads."""

    # Hidden widths of both heads.
    hidden: tuple[int, ...] = (512, 64)
    # Dropout after each hidden layer, as in the seed code.
    dropout: float = 0.5
    # "relu" (the paper's) or "softplus". A ReLU head that lands at x < 0 on an unseen view
    # predicts the floor eps, a mass wrong by orders of magnitude, and gets no gradient there;
    # softplus has no dead zone (ln V is ~linear in x below 0), so such views err gracefully.
    volume_activation: str = "relu"
    # The volume head's output is in units of this many m^3 (paper: 1 = m^3). Household
    # objects are 1e-5 to 1e-2 m^3, far below the O(1) outputs a freshly initialised layer
    # gives; the cpu preset uses litres (1e-3) so the head starts at the right scale.
    volume_unit_m3: float = 1.0
    # Floor on the ReLU output (in volume units) so the product and its log never hit zero.
    volume_eps: float = 1e-6
    # mass = (rho * k) * (V / k): the paper's balancing constant (~1 / 16.6). It cancels exactly
    # in the product, so it changes neither the mass nor its gradients; kept for fidelity.
    balance_k: float = 0.0601060
    density: DensityActivationConfig = field(default_factory=DensityActivationConfig)
    # "laplace" (its NLL is ALDE / b + ln 2b, the same |error| the mass is trained on),
    # "gaussian", or "none" (the paper: a point estimate).
    uncertainty: str = "none"
    # Weight of the NLL next to ALDE. The NLL sees the mean and the features detached, so it
    # trains only the scale head and the mass is learned exactly as without uncertainty.
    nll_weight: float = 1.0

    def __post_init__(self) -> None:
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden={self.hidden} must be positive widths")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"dropout={self.dropout} must be in [0, 1)")
        if self.volume_activation not in VOLUME_ACTIVATIONS:
            raise ValueError(
                f"volume_activation={self.volume_activation!r}: expected one of {VOLUME_ACTIVATIONS}"
            )
        if self.uncertainty not in UNCERTAINTY:
            raise ValueError(f"uncertainty={self.uncertainty!r}: expected one of {UNCERTAINTY}")
        if self.nll_weight < 0:
            raise ValueError(f"nll_weight={self.nll_weight} must be >= 0")
        if min(self.volume_unit_m3, self.volume_eps, self.balance_k) <= 0:
            raise ValueError(
                f"volume_unit_m3={self.volume_unit_m3}, volume_eps={self.volume_eps} and "
                f"balance_k={self.balance_k} must be > 0"
            )


def regression_head(in_dim: int, config: HeadConfig) -> nn.Sequential:
    """MLP from the fused embedding to one pre-activation per sample."""
    layers: list[nn.Module] = []
    widths = [in_dim, *config.hidden]
    for i, (c_in, c_out) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
        layers += [
            nn.Linear(c_in, c_out, bias=i > 0),  # the first layer has no bias in the seed code
            nn.BatchNorm1d(c_out),
            nn.ReLU(),
            nn.Dropout(config.dropout),
        ]
    layers.append(nn.Linear(widths[-1], 1))
    return nn.Sequential(*layers)


@dataclass
class HeadOutput:
    """Per-sample outputs, each ``(B,)``."""

    log_mass: torch.Tensor
    density_kg_m3: torch.Tensor
    volume_m3: torch.Tensor
    sigma_log: torch.Tensor | None = None  # std of ln(mass), calibrated; None without the head

    @property
    def mass_kg(self) -> torch.Tensor:
        return self.log_mass.exp()


class MassHeads(nn.Module):
    """Fused embedding ``(B, D)`` to density, volume, mass and (optionally) sigma."""

    sigma_scale: torch.Tensor  # a buffer (register_buffer below)

    def __init__(self, in_dim: int, config: HeadConfig) -> None:
        super().__init__()
        self.config = config
        self.density = regression_head(in_dim, config)
        self.volume = regression_head(in_dim, config)
        self.scale = regression_head(in_dim, config) if config.uncertainty != "none" else None
        # Post-hoc calibration of sigma (fitted on held-out training objects after training,
        # see calibrate_sigma); a buffer, so checkpoints carry it.
        self.register_buffer("sigma_scale", torch.ones((), dtype=torch.float64))

    def forward(self, z: torch.Tensor, box_log_m3: torch.Tensor | None = None) -> HeadOutput:
        """``z (B, D)``; ``box_log_m3 (B,)`` the measured box's ln volume, when the model has one."""
        cfg = self.config
        log_rho = cfg.density.log_density(self.density(z).squeeze(1))  # (B,)
        act = torch.relu if cfg.volume_activation == "relu" else F.softplus
        units = act(self.volume(z).squeeze(1)) + cfg.volume_eps  # (B,)
        if box_log_m3 is None:
            log_volume = (cfg.volume_unit_m3 * units).log()
        else:  # units is the fill ratio V / box
            log_volume = box_log_m3.to(units.dtype) + units.log()
        k = math.log(cfg.balance_k)
        log_mass = (log_rho + k) + (log_volume - k)  # ln((rho k) (V / k))
        sigma = None
        if self.scale is not None:
            # On detached features: the NLL trains the scale head alone, never the encoders
            # the mass estimate depends on.
            raw = F.softplus(self.scale(z.detach()).squeeze(1)) + MIN_SIGMA_LOG  # (B,)
            sigma = raw * self.sigma_scale.to(raw.dtype)
        return HeadOutput(
            log_mass=log_mass,
            density_kg_m3=log_rho.exp(),
            volume_m3=log_volume.exp(),
            sigma_log=sigma,
        )

    @torch.no_grad()
    def init_outputs(
        self,
        density_kg_m3: float,
        mass_kg: float,
        box_m3: float | None = None,
        sigma_log: float = 1.0,
    ) -> None:
        """Start the heads at constants: ``density_kg_m3``, the volume that gives ``mass_kg``
        (the training medians, i.e. the best constant under ALDE), as a fill ratio of
        ``box_m3`` (the median measured box) when the model measures one, and ``sigma_log``.

        The last layers' weights are zeroed and their biases set, so training refines that
        guess instead of first climbing out of a 10^4 scale error (a default-initialised last
        layer already spreads predictions over a factor of ~20 through the exponential
        activation). Gradients still reach every layer from the second step on."""
        if not (density_kg_m3 > 0 and mass_kg > 0 and sigma_log > MIN_SIGMA_LOG):
            raise ValueError(
                f"init_outputs needs positive density and mass and sigma_log > {MIN_SIGMA_LOG}, "
                f"got {density_kg_m3}, {mass_kg}, {sigma_log}"
            )
        act = self.config.density
        x_density = act.c + (math.log(density_kg_m3) + math.log(act.a)) / act.b
        unit = self.config.volume_unit_m3 if box_m3 is None else box_m3
        volume_units = mass_kg / density_kg_m3 / unit
        if self.config.volume_activation == "softplus":
            volume_units = _softplus_inverse(volume_units)
        targets = [
            (_last_linear(self.density), x_density),
            (_last_linear(self.volume), volume_units),
        ]
        if self.scale is not None:
            targets.append((_last_linear(self.scale), _softplus_inverse(sigma_log - MIN_SIGMA_LOG)))
        for layer, bias in targets:
            layer.weight.zero_()
            layer.bias.fill_(bias)


def _last_linear(head: nn.Sequential) -> nn.Linear:
    layer = head[-1]
    if not isinstance(layer, nn.Linear):
        raise TypeError(f"a regression head ends in {type(layer).__name__}, not Linear")
    return layer


def _softplus_inverse(y: float) -> float:
    return y + math.log(-math.expm1(-y))
