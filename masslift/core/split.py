"""The object split: which objects a benchmark evaluates on and which its baselines may fit.

One seeded, object-level rule (``split_objects``) serves datagen's datasets, ``bench grasp``,
the protocol and RL, so that "test objects" means the same objects everywhere; the constant
prior's mass and spread (``median_mass_kg``, ``mass_spread_log``) are computed here alone.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from masslift.fileio import derive_seed


def split_objects(
    object_ids: Sequence[str], seed: int, test_fraction: float
) -> dict[str, list[str]]:
    """Object-level split: the ``round(test_fraction * n)`` ids ranked first by a seeded hash.

    Ranking by a per-object hash keeps an object's side stable as objects are added; at least
    one test object is kept whenever there are two objects and ``test_fraction`` > 0.
    """
    ids = sorted(set(object_ids))
    n_test = int(round(test_fraction * len(ids)))
    if test_fraction > 0 and len(ids) >= 2:
        n_test = min(max(n_test, 1), len(ids) - 1)
    ranked = sorted(ids, key=lambda i: (derive_seed(seed, "split", i), i))
    test = set(ranked[:n_test])
    return {"train": [i for i in ids if i not in test], "test": [i for i in ids if i in test]}


def _positive(masses_kg: Iterable[float], who: str) -> np.ndarray:
    m = np.asarray(list(masses_kg), dtype=np.float64)
    if m.size == 0 or not np.all(np.isfinite(m) & (m > 0)):
        raise ValueError(f"{who}: need positive finite masses, got {m.tolist()}")
    return m


def median_mass_kg(masses_kg: Iterable[float]) -> float:
    """The median in log space: the middle mass for an odd count, the geometric mean of the
    middle pair for an even one (unlike their arithmetic mean, still ALDE-optimal)."""
    return float(np.exp(np.median(np.log(_positive(masses_kg, "median_mass_kg")))))


def mass_spread_log(masses_kg: Iterable[float]) -> float:
    """The spread of a set of masses: the (population) standard deviation of ln(mass), the
    ``sigma_log`` of a constant prior fitted to them."""
    return float(np.std(np.log(_positive(masses_kg, "mass_spread_log"))))


@dataclass(frozen=True)
class ObjectSplit:
    """Evaluation (test) objects, and the training objects baselines may be fitted on."""

    test: list[Any]  # assets, sorted by id
    train: list[Any]  # assets in the library (those fixed:best is tuned on)
    constant_kg: float  # median mass of the training objects (median_mass_kg)
    source: str  # where the split comes from, for the report
    constant_sigma_log: float  # their spread: the std of ln mass (mass_spread_log)

    @classmethod
    def of(cls, test: list[Any], train: list[Any], source: str) -> ObjectSplit:
        """The split with its constant prior fitted to the training objects' masses."""
        masses = [a.mass_kg for a in train]
        return cls(test, train, median_mass_kg(masses), source, mass_spread_log(masses))
