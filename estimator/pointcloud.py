"""Depth image to the sparse, centred point cloud the point encoders read.

Scale convention (identical in training, evaluation and ``MassEstimator.predict``; the values
are stored in every checkpoint's preprocessing config):

1. Back-project every object pixel with depth > 0 through the intrinsics K:
   ``x = (u - cx) d / fx, y = (v - cy) d / fy, z = d`` (metres, OpenCV camera frame: x right,
   y down, z forward; ``u``, ``v`` are integer pixel indices, ``d`` the planar depth).
2. Keep ``n_points`` of them drawn uniformly without replacement (all of them if fewer).
3. Subtract the mean of the kept points (so the cloud's centroid is the origin).
4. Pad with points at the origin up to ``n_points``.
5. Divide by ``scale_m``: the model sees ``points_m / scale_m``. The paper's code uses 5.0 m;
   the ``cpu`` preset uses a scale that puts household objects near unit size.

The metric size of the object survives every step (only a fixed constant divides it), which is
what lets the depth branch disambiguate scale for the mass estimate.

Random choices come from keys passed in by the caller (one uniform number per candidate point),
so the same function serves the batched training path (one generator per step) and the
per-view deterministic evaluation / inference path (one seed per view).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from masslift.sensor.geometry import backproject


def points_from_depth(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Back-project object pixels (``mask`` and depth > 0) to ``(M, 3)`` float32 camera-frame
    metres (the sensor's back-projection, in the model's float32)."""
    return backproject(depth_m, K, mask).astype(np.float32)  # (M, 3)


def subsample(points: np.ndarray, m: int, rng: np.random.Generator) -> np.ndarray:
    """A uniform random subset of at most ``m`` rows of ``points (M, 3)`` (a copy, never a view)."""
    if len(points) <= m:
        return points.copy()
    return points[np.sort(rng.choice(len(points), size=m, replace=False))]


def pad_point_sets(sets: list[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack clouds of different sizes: ``(B, M_max, 3)`` zero-padded and counts ``(B,)``."""
    counts = torch.tensor([len(s) for s in sets], dtype=torch.long)
    out = torch.zeros(len(sets), max(int(counts.max()), 1), 3)
    for i, s in enumerate(sets):
        out[i, : len(s)] = torch.from_numpy(np.ascontiguousarray(s, dtype=np.float32))
    return out, counts


def keys_from_generator(shape: tuple[int, ...], generator: torch.Generator) -> torch.Tensor:
    """Sampling keys ``(B, M)`` for a whole batch from one generator (the training path)."""
    return torch.rand(shape, generator=generator)


def keys_from_seeds(seeds: list[int], m: int) -> torch.Tensor:
    """Sampling keys ``(B, M)`` with one seed per view, so a view's cloud does not depend on
    which batch it is in (evaluation and inference)."""
    rows = [torch.rand(m, generator=torch.Generator().manual_seed(int(s))) for s in seeds]
    return torch.stack(rows) if rows else torch.empty(0, m)


@dataclass(frozen=True)
class SampledCloud:
    """Output of :func:`sample_point_cloud`."""

    points: torch.Tensor  # (B, n_points, 3) centred, divided by scale_m, padded with zeros
    centroid_m: torch.Tensor  # (B, 3) camera-frame mean of the kept points, metres
    n_valid: torch.Tensor  # (B,) number of real (not padding) points
    # (B, 3) ln of the kept points' standard deviations along their principal axes, largest
    # first, in ln metres: the object's visible size, which every later step keeps.
    log_extent_m: torch.Tensor


def sample_point_cloud(
    points_m: torch.Tensor,
    counts: torch.Tensor,
    keys: torch.Tensor,
    n_points: int,
    scale_m: float,
) -> SampledCloud:
    """Steps 2-5 of the module docstring for a batch of padded clouds.

    ``points_m (B, M, 3)`` holds ``counts[b]`` real points per row (the rest is padding),
    ``keys (B, M)`` uniform numbers that decide which points are kept: the ``n_points`` real
    points with the smallest keys, a uniform subset without replacement.
    """
    batch = points_m.shape[0]
    chosen, keep = choose_points(points_m, counts, keys, n_points)  # (B, take, 3), (B, take, 1)
    n_valid = keep.sum(dim=(1, 2))  # (B,)
    centroid = (chosen * keep).sum(1) / n_valid.unsqueeze(1).to(chosen.dtype)  # (B, 3)
    centred = torch.where(keep, chosen - centroid.unsqueeze(1), torch.zeros_like(chosen))
    out = torch.zeros(batch, n_points, 3, dtype=points_m.dtype)
    out[:, : chosen.shape[1]] = centred / scale_m
    return SampledCloud(
        points=out,
        centroid_m=centroid,
        n_valid=n_valid,
        log_extent_m=principal_log_std(centred, n_valid),
    )


# Floor on a principal standard deviation: a flat face seen head-on has ~0 relief, and the
# Kinect's 1 mm depth quantisation is the size below which nothing is measured anyway.
MIN_EXTENT_M = 1e-3


def principal_log_std(centred_m: torch.Tensor, n_valid: torch.Tensor) -> torch.Tensor:
    """``(B, 3)`` ln standard deviations along the principal axes, largest first, of centred
    clouds ``(B, M, 3)`` whose padding rows are zero (they add nothing to the sums)."""
    x = centred_m.double()
    cov = x.transpose(1, 2) @ x / n_valid.clamp(min=1).to(x.dtype).view(-1, 1, 1)  # (B, 3, 3)
    variances = torch.linalg.eigvalsh(cov).flip(-1).clamp(min=MIN_EXTENT_M**2)  # (B, 3)
    return (0.5 * variances.log()).to(centred_m.dtype)


def choose_points(
    points_m: torch.Tensor, counts: torch.Tensor, keys: torch.Tensor, n: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """The real points with the ``n`` smallest keys: ``(B, min(n, M), 3)`` and a mask ``(B, ., 1)``
    of which rows are real (a row with fewer than ``n`` real points is filled up with padding)."""
    batch, m, _ = points_m.shape
    if keys.shape != (batch, m):
        raise ValueError(f"choose_points: keys shape {tuple(keys.shape)} != {(batch, m)}")
    if bool((counts < 1).any()):
        raise ValueError("choose_points: every cloud needs at least one point")
    valid = torch.arange(m).unsqueeze(0) < counts.unsqueeze(1)  # (B, M)
    keys = torch.where(valid, keys, torch.full_like(keys, 2.0))  # padding sorts last
    take = min(n, m)
    order = keys.topk(take, dim=1, largest=False, sorted=True).indices  # (B, take)
    chosen = points_m.gather(1, order.unsqueeze(-1).expand(-1, -1, 3))  # (B, take, 3)
    keep = torch.arange(take).unsqueeze(0) < counts.clamp(max=n).unsqueeze(1)  # (B, take)
    return chosen, keep.unsqueeze(-1)


def surface_in_view(
    surface_obj_m: np.ndarray, T_obj_cam: np.ndarray, m: int, rng: np.random.Generator
) -> np.ndarray:
    """``m`` of the object-frame surface points mapped into the view's camera frame, ``(m, 3)``.

    ``T_obj_cam`` is the camera pose in the object frame (p_obj = T p_cam), so points go to
    the camera frame with its inverse.
    """
    T_cam_obj = np.linalg.inv(T_obj_cam)
    pts = subsample(np.asarray(surface_obj_m, dtype=np.float64), m, rng)
    return (pts @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]).astype(np.float32)
