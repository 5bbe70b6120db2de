"""Mass baselines a user would try before training a network.

* :class:`MedianMassBaseline`: every object weighs the training-set median mass. The median is
  the constant that minimises ALDE (``|ln m_hat - ln m|``) on the training set, so this is the
  best any estimator that ignores the image can do on that metric.
* :class:`BoxDensityBaseline`: an image2mass-style geometry heuristic. The volume of a box fitted
  to the depth point cloud times one density fitted on the training split.

How the box is estimated from a single view (:func:`visible_box`): the camera sees only the
front of the object, so

1. the object pixels are back-projected with K to metric camera-frame points (x right, y down,
   z forward);
2. the two visible extents come from a 2-D oriented box of the points' (x, y) in metres: the
   principal axes of the silhouette, extents between the 0.5 and 99.5 percentiles (robust to
   stray edge pixels of a noisy Kinect);
3. the unseen extent along the viewing ray is *mirrored*: the visible relief (near-most to
   far-most visible depth, again 0.5/99.5 percentiles) covers about the front half of a rounded
   or obliquely seen object, whose silhouette lies near its middle, so the full extent is twice
   that. A flat face seen head-on shows no relief at all, so the extent is floored at the
   smaller visible extent (a cube seen face-on is as deep as it is tall).

The box over-estimates the volume of anything that is not a box (cylinders by 4/pi, spheres by
6/pi, bowls and mugs far more, tilted plates through the camera-aligned depth extent). That bias
is why the density is *fitted with the same box estimator* on the training views rather than
taken from a materials table: the median of ``m / V_box`` over training views absorbs the
average over-estimate, so only the view-to-view spread remains as error. The median (in log
space, which the median commutes with) is again the ALDE-optimal choice.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from masslift.core.split import median_mass_kg
from masslift.estimator.pointcloud import points_from_depth

_LO_PCT, _HI_PCT = 0.5, 99.5
MIN_POINTS = 16  # fewer object pixels than this cannot define a box


@dataclass(frozen=True)
class BoxEstimate:
    """Box fitted to one view's visible points (see the module docstring)."""

    width_m: float  # larger visible extent, image plane
    height_m: float  # smaller visible extent, image plane
    depth_m: float  # estimated extent along the viewing ray (mirrored relief, floored)
    relief_m: float  # visible near-to-far depth range before mirroring
    n_points: int

    @property
    def volume_m3(self) -> float:
        return self.width_m * self.height_m * self.depth_m


def visible_box(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray) -> BoxEstimate:
    """The box of the module docstring for one view; ValueError if there is too little object."""
    depth = np.asarray(depth_m)
    msk = np.asarray(mask, dtype=bool)
    if depth.ndim != 2 or msk.shape != depth.shape:
        raise ValueError(
            f"visible_box: depth_m {depth.shape} and mask {msk.shape} must be equal 2-D shapes"
        )
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"visible_box: K must be a finite 3x3 intrinsics matrix, got {K.tolist()}")
    if not np.all(np.isfinite(depth[msk])):
        raise ValueError("visible_box: depth_m has non-finite values inside the mask")
    pts = points_from_depth(depth, K, msk).astype(np.float64)  # (M, 3)
    if len(pts) < MIN_POINTS:
        raise ValueError(
            f"visible_box: only {len(pts)} object pixels with depth > 0 (need {MIN_POINTS})"
        )
    xy = pts[:, :2] - pts[:, :2].mean(axis=0)  # (M, 2)
    _, axes = np.linalg.eigh(np.cov(xy.T))  # columns: principal axes, ascending variance
    proj = xy @ axes  # (M, 2)
    lo, hi = np.percentile(proj, [_LO_PCT, _HI_PCT], axis=0)
    small, large = (hi - lo).tolist()
    z_lo, z_hi = np.percentile(pts[:, 2], [_LO_PCT, _HI_PCT])
    relief = float(z_hi - z_lo)
    depth_extent = max(2.0 * relief, small)
    return BoxEstimate(
        width_m=float(large),
        height_m=float(small),
        depth_m=float(depth_extent),
        relief_m=relief,
        n_points=len(pts),
    )


@dataclass(frozen=True)
class MedianMassBaseline:
    """Predicts the training-set median mass for every view."""

    mass_kg: float
    name: str = "median-mass"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise ValueError(f"MedianMassBaseline: mass_kg must be positive, got {self.mass_kg!r}")

    @classmethod
    def fit(cls, train_masses_kg: Iterable[float]) -> MedianMassBaseline:
        return cls(mass_kg=median_mass_kg(train_masses_kg))

    def predict(self, depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray) -> float:
        """The median mass; the image is ignored (same signature as the other predictors)."""
        return self.mass_kg


@dataclass(frozen=True)
class BoxDensityBaseline:
    """``mass = density_kg_m3 * visible_box(view).volume_m3`` with a fitted density."""

    density_kg_m3: float
    n_fit_views: int
    name: str = "bbox-density"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.density_kg_m3) and self.density_kg_m3 > 0):
            raise ValueError(
                f"BoxDensityBaseline: density_kg_m3 must be positive, got {self.density_kg_m3!r}"
            )

    @classmethod
    def fit(
        cls, views: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray, float]]
    ) -> BoxDensityBaseline:
        """Median of ``mass / box volume`` over ``(depth_m, K, mask, mass_kg)`` training views.

        Views too small to define a box are skipped (they are also unpredictable at test time);
        if none is usable the fit fails with a ValueError.
        """
        log_rho = []
        for depth, K, mask, mass in views:
            try:
                volume = visible_box(depth, K, mask).volume_m3
            except ValueError:
                continue
            if volume > 0 and mass > 0:
                log_rho.append(np.log(mass) - np.log(volume))
        if not log_rho:
            raise ValueError("BoxDensityBaseline.fit: no training view gave a usable box")
        return cls(density_kg_m3=float(np.exp(np.median(log_rho))), n_fit_views=len(log_rho))

    @classmethod
    def from_boxes(
        cls, boxes: Sequence[BoxEstimate], masses_kg: Sequence[float]
    ) -> BoxDensityBaseline:
        """The same fit from boxes already measured (``visible_box``) and their masses."""
        log_rho = [
            np.log(m) - np.log(b.volume_m3)
            for b, m in zip(boxes, masses_kg, strict=True)
            if b.volume_m3 > 0 and m > 0
        ]
        if not log_rho:
            raise ValueError("BoxDensityBaseline.from_boxes: no box with a positive volume")
        return cls(density_kg_m3=float(np.exp(np.median(log_rho))), n_fit_views=len(log_rho))

    def predict(self, depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray) -> float:
        """Mass in kg for one view; ValueError when the view has too few object pixels."""
        volume = visible_box(depth_m, K, mask).volume_m3
        if volume <= 0:
            raise ValueError("BoxDensityBaseline.predict: the fitted box has zero volume")
        return self.density_kg_m3 * volume


def _one_hot(values: Sequence[str], vocabulary: Sequence[str]) -> np.ndarray:
    """``(N, len(vocabulary))`` indicators; a value outside the vocabulary is all zeros (an
    unseen category falls back to the intercept and the box)."""
    index = {v: i for i, v in enumerate(vocabulary)}
    out = np.zeros((len(values), len(vocabulary)))
    for row, v in enumerate(values):
        if v in index:
            out[row, index[v]] = 1.0
    return out


@dataclass(frozen=True)
class StructuredBaseline:
    """The log-linear mass model ``ln m = w . [1, ln box extents, category, material]``.

    Recognising *what* an object is (category, material) and measuring *how big* it is (the
    :func:`visible_box` of its cloud) is most of what a view says about its mass: fitted with
    the true labels this is the privileged-label ceiling of a recogniser; fed the labels a
    trained model predicts, it is the structured baseline an end-to-end model must match.
    ``w`` is a ridge least-squares fit on training views (the ridge keeps rare one-hot columns
    finite; it is tiny next to the ~1,000 views a fit sees).
    """

    weights: tuple[float, ...]
    categories: tuple[str, ...]
    materials: tuple[str, ...]
    n_fit_views: int
    ridge: float = 1e-3
    name: str = "structured"

    @staticmethod
    def features(
        boxes: Sequence[BoxEstimate],
        categories: Sequence[str],
        materials: Sequence[str],
        vocab_categories: Sequence[str],
        vocab_materials: Sequence[str],
    ) -> np.ndarray:
        """The design matrix ``(N, 4 + C + M)``."""
        dims = np.array([[b.width_m, b.height_m, b.depth_m] for b in boxes], dtype=float)
        if len(dims) and not np.all(dims > 0):
            raise ValueError("StructuredBaseline: a box has a zero extent")
        return np.hstack(
            [
                np.ones((len(boxes), 1)),
                np.log(dims.reshape(-1, 3)),
                _one_hot(categories, vocab_categories),
                _one_hot(materials, vocab_materials),
            ]
        )

    @classmethod
    def fit(
        cls,
        boxes: Sequence[BoxEstimate],
        categories: Sequence[str],
        materials: Sequence[str],
        mass_kg: Sequence[float],
        ridge: float = 1e-3,
    ) -> StructuredBaseline:
        """Fit on training views: their boxes, true labels and masses."""
        y = np.log(np.asarray(mass_kg, dtype=float))
        if y.size < 2 or not np.all(np.isfinite(y)):
            raise ValueError(f"StructuredBaseline.fit: need >= 2 positive masses, got {y.size}")
        vocab_c, vocab_m = tuple(sorted(set(categories))), tuple(sorted(set(materials)))
        X = cls.features(boxes, categories, materials, vocab_c, vocab_m)
        penalty = ridge * len(y) * np.eye(X.shape[1])
        penalty[0, 0] = 0.0  # no shrinkage of the intercept
        w = np.linalg.solve(X.T @ X + penalty, X.T @ y)
        return cls(tuple(w.tolist()), vocab_c, vocab_m, len(y), ridge)

    def predict_many(
        self, boxes: Sequence[BoxEstimate], categories: Sequence[str], materials: Sequence[str]
    ) -> np.ndarray:
        """Masses in kg ``(N,)`` for views with the given (true or predicted) labels."""
        X = self.features(boxes, categories, materials, self.categories, self.materials)
        return np.exp(X @ np.asarray(self.weights))
