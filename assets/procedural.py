"""Procedural household objects: the embedded default library (no download needed).

Fifteen categories of graspable things, 1-40 cm and 5 g-5 kg, each built from exact convex parts
of real materials (``masslift.assets.materials``). Dimensions are sampled per category from ranges
calibrated on real objects (see the samplers' docstrings); appearance is drawn from the material's
colour, specularity and texture; containers are hollow (sampled wall thickness) and may hold
liquid or granular contents up to a sampled level.

**Mass is computed from the geometry**: every part's watertight volume times its material's
density (itself drawn from the material's real range), contents included. It is never sampled on
its own: a draw whose computed mass or size falls outside the library's range is redrawn.

Round parts are regular 32-gon polyhedra with the area of their circles
(``masslift.assets.procedural_shapes``), so closed-form volumes hold exactly; the collision hulls
are the parts' own convex pieces, or the convex pieces of the outer silhouette for closed objects
(``decomposition="exact-convex-parts"``).

Usage::

    from masslift.assets.procedural import CATEGORIES, build_procedural, sample_design
    asset = build_procedural(index=7, seed=0, out_root=Path("library"))   # writes library/<id>/
    design = sample_design("mug", np.random.default_rng(1))              # pure, writes nothing
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType

import numpy as np

from masslift.assets import procedural_containers as containers
from masslift.assets import procedural_hard as hard
from masslift.assets import procedural_household as household
from masslift.assets import procedural_solids as solids
from masslift.assets.object_asset import ObjectAsset
from masslift.assets.procedural_design import Design, design_bounds, design_solids, design_to_build
from masslift.assets.procedural_profiles import Reject
from masslift.assets.writer import write_object
from masslift.fileio import derive_seed

SAMPLERS: Mapping[str, Callable[[np.random.Generator], Design]] = MappingProxyType(
    {
        "box": solids.carton,
        "can": containers.can,
        "bottle": containers.bottle,
        "jar": containers.jar,
        "mug": containers.mug,
        "cup": containers.cup,
        "bowl": containers.bowl,
        "plate": containers.plate,
        "book": solids.book,
        "ball": solids.ball,
        "block": solids.block,
        "tool": solids.tool,
        "tube": containers.tube,
        "candle": solids.candle,
        "vase": containers.vase,
        "knife": hard.knife,
        "scissors": hard.scissors,
        "cutting_board": hard.cutting_board,
        "wrench": hard.wrench,
        "pan": hard.pan,
        "egg": hard.egg,
        "fruit": hard.fruit,
        "soft_fruit": household.soft_fruit,
        "jug": household.jug,
    }
)
# The default library's categories, taken in turn by index (its objects never change).
CATEGORIES: tuple[str, ...] = tuple(SAMPLERS)[:15]
# The hard library, taken in turn the same way: a fixed mix of what real households hold and the
# default shapes lack. Flat things lying down (knife, scissors, cutting board, plate), heavy heads
# on long handles (hammer = tool, wrench, pan), objects wider than tall (bowl), and fragile
# objects whose mass varies (produce, eggs, paper cups and thin bottles full of liquid).
HARD_CATEGORIES: tuple[str, ...] = (
    "knife", "tool", "plate", "egg", "scissors", "wrench", "fruit", "cup", "cutting_board",
    "pan", "bottle", "bowl",
)  # fmt: skip
# The household library: the hard mix plus the two ends a kitchen also holds, ripe soft fruit
# (bruised by ~10 N) and full 1-4 kg jugs (held only by 15-50 N), so that no single grip force
# suits every object. Frozen like the others: protocol v1 pins "hard", this is its successor.
HOUSEHOLD_CATEGORIES: tuple[str, ...] = (*HARD_CATEGORIES, "soft_fruit", "jug")
PRESETS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"default": CATEGORIES, "hard": HARD_CATEGORIES, "household": HOUSEHOLD_CATEGORIES}
)

MASS_RANGE_KG = (0.005, 5.0)
SIZE_RANGE_M = (0.01, 0.40)  # largest bounding-box side
MAX_DRAWS = 200
GENERATOR = "masslift.assets.procedural"


def check_category(category: str) -> str:
    """``category`` if it is a procedural category, else a ValueError listing them."""
    if category not in SAMPLERS:
        raise ValueError(f"unknown procedural category {category!r}; choose from {CATEGORIES}")
    return category


def design_mass_kg(design: Design) -> float:
    """Sum over parts of mesh volume x density (the same meshes the writer integrates)."""
    return float(sum(s.mesh.volume * s.density_kg_m3 for s in design_solids(design)))


def sample_design(
    category: str, rng: np.random.Generator, mass_range_kg: tuple[float, float] = MASS_RANGE_KG
) -> Design:
    """Draw one design of ``category`` from ``rng`` (no files written).

    Draws are repeated (from the same generator, so still deterministic) until the computed mass
    lies in ``mass_range_kg`` (a library restricted to household masses passes a narrower one)
    and the largest side in SIZE_RANGE_M.
    """
    sampler = SAMPLERS[check_category(category)]
    reasons: dict[str, int] = {}
    for _ in range(MAX_DRAWS):
        try:
            design = sampler(rng)
        except Reject as e:
            reasons[str(e)] = reasons.get(str(e), 0) + 1
            continue
        solids_ = design_solids(design)
        mass = float(sum(s.mesh.volume * s.density_kg_m3 for s in solids_))
        bounds = design_bounds(solids_)
        size = float(np.max(bounds[1] - bounds[0]))
        if not mass_range_kg[0] <= mass <= mass_range_kg[1]:
            reasons["mass out of range"] = reasons.get("mass out of range", 0) + 1
        elif not SIZE_RANGE_M[0] <= size <= SIZE_RANGE_M[1]:
            reasons["size out of range"] = reasons.get("size out of range", 0) + 1
        else:
            return design
    raise RuntimeError(f"{category}: no valid design in {MAX_DRAWS} draws ({reasons})")


def object_id(seed: int, index: int, category: str, preset: str = "default") -> str:
    """The id (and folder name) of procedural object ``index`` of ``seed`` in ``preset``."""
    prefix = "proc" if preset == "default" else preset
    return f"{prefix}_{seed}_{index:05d}_{category}"


def build_procedural(
    index: int,
    seed: int,
    out_root: str | Path,
    category: str | None = None,
    preset: str = "default",
    mass_range_kg: tuple[float, float] | None = None,
) -> ObjectAsset:
    """Build procedural object ``index`` of ``seed`` into ``out_root/<id>/`` and return it.

    Deterministic in (seed, index, preset): the generator is seeded with
    ``derive_seed("procedural", seed, index)`` (``"procedural-<preset>"`` for other presets).
    Without ``category`` the preset's categories are taken in turn
    (``PRESETS[preset][index % len]``), which guarantees coverage of every one of them.
    ``mass_range_kg`` (inside MASS_RANGE_KG) redraws designs outside it, from the same stream.
    """
    if not isinstance(index, int | np.integer) or index < 0:
        raise ValueError(f"index must be a non-negative integer, got {index!r}")
    if preset not in PRESETS:
        raise ValueError(f"unknown procedural preset {preset!r}; choose from {tuple(PRESETS)}")
    mix = PRESETS[preset]
    category = check_category(category) if category else mix[index % len(mix)]
    stream = "procedural" if preset == "default" else f"procedural-{preset}"
    rng = np.random.default_rng(derive_seed(stream, seed, index))
    lo, hi = mass_range_kg or MASS_RANGE_KG
    if not MASS_RANGE_KG[0] <= lo < hi <= MASS_RANGE_KG[1]:
        raise ValueError(f"mass_range_kg {mass_range_kg!r} must lie within {MASS_RANGE_KG} kg")
    design = sample_design(category, rng, (lo, hi))
    oid = object_id(seed, int(index), category, preset)
    provenance = {"generator": GENERATOR, "seed": seed, "index": int(index), "preset": preset}
    if mass_range_kg is not None:
        provenance["mass_range_kg"] = [lo, hi]
    build = design_to_build(design, oid, provenance)
    return write_object(build, Path(out_root) / oid)


__all__ = [
    "CATEGORIES",
    "HARD_CATEGORIES",
    "HOUSEHOLD_CATEGORIES",
    "PRESETS",
    "MASS_RANGE_KG",
    "SAMPLERS",
    "SIZE_RANGE_M",
    "Design",
    "Reject",
    "build_procedural",
    "check_category",
    "design_mass_kg",
    "object_id",
    "sample_design",
]
