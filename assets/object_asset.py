"""The ``ObjectAsset`` record: everything the rest of masslift knows about one graspable object.

An asset lives in its own folder::

    <root>/<id>/
        object.json     # the fields below (paths relative to the folder)
        object.xml      # standalone MJCF: body "object" with a free joint and explicit inertial
        visual_*.obj    # visual meshes (group 2, no collision, no mass)
        hull_*.stl      # convex collision hulls (group 3)
        *.png           # textures, if any

``object.json`` is the source of truth for labels (``mass_kg`` above all); ``object.xml`` is built
from it and the compiled body mass equals ``mass_kg`` (checked by the writer and the tests).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from masslift.fileio import atomic_write_json, read_json

SCHEMA_VERSION = 1
ASSET_JSON = "object.json"
ASSET_MJCF = "object.xml"
SOURCES = ("procedural", "shapenetsem", "folder", "primitive")
# How the collision geometry was obtained; recorded so users can filter inexact hulls.
DECOMPOSITIONS = ("exact-convex-parts", "coacd", "convex-hull-fallback")


@dataclass(frozen=True)
class PartRecord:
    """One solid part that contributes mass: a material volume or the contents of a container."""

    name: str
    material: str
    density_kg_m3: float
    volume_m3: float
    mass_kg: float


@dataclass(frozen=True)
class ObjectAsset:
    """Labels, physical properties and file paths of one object (see module docstring)."""

    id: str
    source: str  # one of SOURCES
    category: str
    material: str  # dominant material (largest mass share of the body itself, not its contents)
    mass_kg: float
    dims_m: tuple[float, float, float]  # axis-aligned bounding box extents in the object frame
    friction: float  # sliding friction coefficient against the gripper pads (MuJoCo friction[0])
    volume_m3: float  # solid volume of all parts (material + contents, not enclosed air)
    com_m: tuple[float, float, float]  # centre of mass in the object frame
    inertia_kgm2: tuple[tuple[float, float, float], ...]  # (3, 3) about the COM, object frame
    crush_force_n: (
        float  # largest safe squeeze force between two fingers before it counts as crushed
    )
    visual_meshes: tuple[str, ...]
    collision_meshes: tuple[str, ...]
    decomposition: str  # one of DECOMPOSITIONS
    parts: tuple[PartRecord, ...] = ()
    mjcf: str = ASSET_MJCF
    provenance: Mapping[str, Any] = field(default_factory=dict)
    # Folder the relative paths refer to; not serialised.
    root: Path | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        where = f"object {self.id!r}"
        if not self.id or "/" in self.id:
            raise ValueError(f"{where}: id must be a non-empty name without '/'")
        if self.source not in SOURCES:
            raise ValueError(f"{where}: source {self.source!r} not in {SOURCES}")
        if self.decomposition not in DECOMPOSITIONS:
            raise ValueError(
                f"{where}: decomposition {self.decomposition!r} not in {DECOMPOSITIONS}"
            )
        for name in ("mass_kg", "volume_m3", "friction", "crush_force_n"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{where}: {name} must be a positive finite number, got {value!r}")
        # On Python floats, not numpy: these checks run on every load (datagen loads each
        # object in its worker), and numpy's per-call overhead dwarfs 3-vector checks. NaN
        # fails every comparison.
        try:
            dims = [float(x) for x in self.dims_m]
            rows = [[float(x) for x in row] for row in self.inertia_kgm2]
        except (TypeError, ValueError):
            dims, rows = [], []
        if len(dims) != 3 or not all(0 < x < math.inf for x in dims):
            raise ValueError(
                f"{where}: dims_m must be 3 positive finite numbers, got {self.dims_m!r}"
            )
        if [len(r) for r in rows] != [3, 3, 3] or not all(
            math.isfinite(x) for r in rows for x in r
        ):
            raise ValueError(f"{where}: inertia_kgm2 must be a finite 3x3 matrix")
        if not self.collision_meshes:
            raise ValueError(f"{where}: no collision meshes")

    @property
    def folder(self) -> Path:
        if self.root is None:
            raise ValueError(f"object {self.id!r} was not loaded from a folder")
        return self.root

    @property
    def mjcf_path(self) -> Path:
        return self.folder / self.mjcf

    @property
    def bbox_diag_m(self) -> float:
        return float(np.linalg.norm(self.dims_m))

    def to_json_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("root")
        d["schema_version"] = SCHEMA_VERSION
        return d

    def save(self, folder: str | Path) -> Path:
        return atomic_write_json(Path(folder) / ASSET_JSON, self.to_json_dict())

    @classmethod
    def from_json_dict(cls, d: Mapping[str, Any], root: Path | None = None) -> ObjectAsset:
        where = f"{root / ASSET_JSON if root else 'object record'}"
        known = cls.__dataclass_fields__.keys() - {"root"}
        missing = sorted(
            n for n in known if n not in d and n not in ("parts", "mjcf", "provenance")
        )
        if missing:
            raise ValueError(f"{where}: missing field(s) {', '.join(missing)}")
        kwargs = {k: v for k, v in d.items() if k in known}
        try:
            kwargs["dims_m"] = tuple(float(x) for x in d["dims_m"])
            kwargs["com_m"] = tuple(float(x) for x in d["com_m"])
            kwargs["inertia_kgm2"] = tuple(
                tuple(float(x) for x in row) for row in d["inertia_kgm2"]
            )
            kwargs["visual_meshes"] = tuple(d["visual_meshes"])
            kwargs["collision_meshes"] = tuple(d["collision_meshes"])
            kwargs["parts"] = tuple(PartRecord(**p) for p in d.get("parts", ()))
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: malformed field ({e})") from None
        try:
            return cls(**kwargs, root=root)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None

    @classmethod
    def load(cls, folder: str | Path) -> ObjectAsset:
        folder = Path(folder)
        return cls.from_json_dict(read_json(folder / ASSET_JSON), root=folder)


def load_library(root: str | os.PathLike[str]) -> list[ObjectAsset]:
    """All assets under ``root`` (one sub-folder each with an object.json), sorted by id."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: asset library folder not found")
    assets = [ObjectAsset.load(p.parent) for p in sorted(root.glob(f"*/{ASSET_JSON}"))]
    if not assets:
        raise FileNotFoundError(f"{root}: no objects (expected <id>/{ASSET_JSON} sub-folders)")
    return assets
