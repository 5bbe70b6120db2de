"""A tiny mass estimator for the tutorial: the visible box of the object times a density.

It follows ``masslift.envs.view_priors.MassEstimatorLike``: ``predict(rgb, depth_m, K, mask)`` on one
Kinect view returns a mass in kg. The object's pixels are back-projected with the intrinsics;
their extent across the image and in depth, enlarged to a full box, times a household density
gives the mass. No training, no torch.
"""

from __future__ import annotations

import numpy as np

DENSITY_KG_M3 = 350.0  # a household middle: hollow containers and solids together


class BoxDensityEstimator:
    def __init__(self, density_kg_m3: float = DENSITY_KG_M3) -> None:
        self.density_kg_m3 = density_kg_m3

    def predict(self, rgb, depth_m, K, mask) -> float:
        v, u = np.nonzero(mask & (depth_m > 0))  # (N,) pixel rows and columns with depth
        if len(u) < 10:
            return 0.1  # nothing measurable (glass): a light guess
        z = depth_m[v, u].astype(np.float64)
        # Through glass the Kinect sees what lies behind: keep the surface near the object.
        near = z <= np.median(z) + 0.25
        u, v, z = u[near], v[near], z[near]
        x = (u - K[0, 2]) * z / K[0, 0]
        y = (v - K[1, 2]) * z / K[1, 1]
        # Robust extents (5th to 95th percentile): a few stray pixels (edges, the table seen
        # through glass) must not inflate the box.
        width, height, deep = (float(np.subtract(*np.percentile(c, [95, 5]))) for c in (x, y, z))
        # The camera sees the front surface only: the object is about as deep as it is wide.
        depth = min(max(deep, min(width, height)), max(width, height))
        return float(max(width * height * depth * self.density_kg_m3, 1e-3))


def make() -> BoxDensityEstimator:
    """The factory that ``python:docs/examples/box_density.py:make`` calls."""
    return BoxDensityEstimator()
