"""Inference API for the environments: mass from one RGB-D view, or from a batch of views.

    est = MassEstimator.from_checkpoint("runs/pointnet/final.pt")
    est.predict(rgb, depth_m, K, mask)            # one view -> MassEstimate of floats
    est.predict(rgbs, depths, Ks, masks)          # leading batch dim -> MassEstimate of (B,)
    est.predict_views(rgbs, depths, Ks, masks)    # K views of one object, fused -> floats

``MassEstimate.sigma_log`` is the standard deviation of ln(mass) the model predicts (NaN for a
model without an uncertainty head).

Inputs follow the dataset contract: rgb uint8 (H, W, 3), planar depth in metres float (H, W),
K (3, 3), mask bool (H, W). Preprocessing is the checkpoint's own (the same functions as in
training). A view that cannot give a meaningful estimate (wrong shape or dtype, empty mask, no
depth on the object, NaN) raises ValueError instead of returning a number.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from masslift.core.fusion import MassEstimate, fuse_views
from masslift.estimator.checkpoint import load_checkpoint, model_from_checkpoint
from masslift.estimator.config import TrainConfig
from masslift.estimator.evaluate import prediction_columns
from masslift.estimator.model import MassModel, MassPrediction
from masslift.estimator.pointcloud import keys_from_seeds, pad_point_sets, sample_point_cloud
from masslift.estimator.preprocess import normalize_images, prepare_view


class MassEstimator:
    """A trained model plus its preprocessing, ready to predict masses."""

    def __init__(
        self,
        model: MassModel,
        config: TrainConfig,
        device: str | torch.device = "cpu",
        depth=None,
    ):
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.config = config
        # One fixed seed for every view: the same view always gets the same point subset.
        self.cloud_seed = config.seed
        # A DepthPredictor (estimator/depth/source.py): depth comes from the RGB, never the input.
        self.depth = depth

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, device: str | torch.device = "cpu", depth_source: str | None = None
    ) -> MassEstimator:
        """Load ``final.pt`` / ``checkpoint.pt`` written by ``masslift train``, with the depth
        model of its ``depth_source`` (or of ``depth_source``, e.g. ``"predicted:RUN"`` to run
        a true-depth model on predicted depth) attached."""
        from masslift.estimator.depth.source import metric_predictor

        state = load_checkpoint(path)
        config = state["config"]
        depth = metric_predictor(depth_source or config.depth_source, str(device))
        return cls(model_from_checkpoint(state, device), config, device, depth)

    def predict(
        self, rgb: np.ndarray, depth_m: np.ndarray | None, K: np.ndarray, mask: np.ndarray
    ) -> MassEstimate:
        """Mass in kg and sigma of ln(mass): floats for one view, ``(B,)`` float64 arrays for
        inputs with a leading batch dim. With a depth model attached ``depth_m`` is ignored
        (None is fine): an RGB-only camera."""
        pred, single = self._run(rgb, depth_m, K, mask)
        masses = pred.mass_kg.double().cpu().numpy()  # (B,)
        if not np.all(np.isfinite(masses)):
            raise ValueError(f"model produced a non-finite mass {masses}: the checkpoint is broken")
        sigma = np.full_like(masses, np.nan)
        if pred.sigma_log is not None:
            sigma = pred.sigma_log.double().cpu().numpy()
        if single:
            return MassEstimate(float(masses[0]), float(sigma[0]))
        return MassEstimate(masses, sigma)

    def predict_views(
        self, rgbs: np.ndarray, depths_m: np.ndarray, Ks: np.ndarray, masks: np.ndarray
    ) -> MassEstimate:
        """One estimate from K views ``(K, H, W, ...)`` of the same object (``fuse_views``)."""
        if np.asarray(rgbs).ndim != 4:
            raise ValueError(f"predict_views needs (K, H, W, 3) rgbs, got {np.shape(rgbs)}")
        est = self.predict(rgbs, depths_m, Ks, masks)
        return fuse_views(np.asarray(est.mass_kg), np.asarray(est.sigma_log))  # (K,) each

    def predict_details(
        self, rgb: np.ndarray, depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray
    ) -> dict[str, np.ndarray | list[str]]:
        """Mass, density, volume (and sigma, predicted category and material where the model
        has those heads), each ``(B,)`` (B = 1 for a single view)."""
        pred, _ = self._run(rgb, depth_m, K, mask)
        return prediction_columns(pred, self.config)

    def _run(self, rgb, depth_m, K, mask) -> tuple[MassPrediction, bool]:
        if self.depth is None and depth_m is None:
            raise ValueError("depth_m is None, but this estimator has no depth model attached")
        if self.depth is not None:
            depth_m = np.zeros(np.shape(mask), np.float32)  # (B, H, W) or (H, W): predicted below
        views, single = _as_views(rgb, depth_m, K, mask)
        p = self.config.preprocess
        images, clouds = [], []
        for i, (r, d, k, m) in enumerate(views):
            if self.depth is not None:
                d = self.depth.predict(r, m, name=f"view {i}")
            image, cloud_m = prepare_view(r, d, k, m, p, name=f"view {i}")
            images.append(image)
            clouds.append(cloud_m)
        batch_images = normalize_images(torch.from_numpy(np.stack(images)), p).to(self.device)
        points: torch.Tensor | None = None
        geometry: torch.Tensor | None = None
        if self.model.points is not None:
            padded, counts = pad_point_sets(clouds)
            keys = keys_from_seeds([self.cloud_seed] * len(clouds), padded.shape[1])
            cloud = sample_point_cloud(padded, counts, keys, p.n_points, p.point_scale_m)
            points = cloud.points.to(self.device)
            geometry = cloud.log_extent_m.to(self.device)
        with torch.inference_mode():
            pred, _ = self.model(batch_images, points, geometry=geometry)
        return pred, single


def _as_views(rgb, depth_m, K, mask) -> tuple[list[tuple], bool]:
    """Split inputs into per-view tuples; single views are ``(H, W, 3)``-shaped rgb."""
    rgb, depth_m, K, mask = (np.asarray(a) for a in (rgb, depth_m, K, mask))
    if rgb.ndim == 3:
        return [(rgb, depth_m, K, mask)], True
    if rgb.ndim != 4:
        raise ValueError(f"rgb must be (H, W, 3) or (B, H, W, 3), got shape {rgb.shape}")
    b = rgb.shape[0]
    if b == 0:
        raise ValueError("empty batch: rgb has 0 views")
    if K.shape == (3, 3):
        K = np.broadcast_to(K, (b, 3, 3))
    for name, a, ndim in (("depth_m", depth_m, 3), ("K", K, 3), ("mask", mask, 3)):
        if a.ndim != ndim or a.shape[0] != b:
            raise ValueError(
                f"{name} must have a leading batch dim of {b} like rgb, got shape {a.shape}"
            )
    return [(rgb[i], depth_m[i], K[i], mask[i]) for i in range(b)], False
