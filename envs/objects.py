"""Where the environment's objects come from: a list, a library folder or a sampler.

``objects=`` of ``gymnasium.make("MassLift-v1", objects=...)`` accepts
- a sequence of ``ObjectAsset`` (or of object folder paths),
- a library folder (``load_library``: one ``<id>/object.json`` sub-folder per object),
- a callable ``sampler(np_random) -> ObjectAsset``, called once per reset;
- nothing: ``ProceduralSampler()``, the embedded procedural library (no download), whose
  objects are built on first use into ``~/.cache/masslift/procedural`` (or
  ``$MASSLIFT_CACHE_DIR/procedural``) and reused afterwards.
``reset(options={"object_id": ...})`` or ``{"object_index": i}`` picks a listed object;
``{"object": asset}`` uses any asset for one episode.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from masslift.assets.object_asset import ObjectAsset, load_library

Sampler = Callable[[np.random.Generator], ObjectAsset]
ObjectSource = Sequence[ObjectAsset | str | os.PathLike] | str | os.PathLike | Sampler


def default_cache_dir() -> Path:
    """Where generated objects are kept between runs."""
    base = os.environ.get("MASSLIFT_CACHE_DIR")
    return Path(base) if base else Path("~/.cache/masslift").expanduser()


@dataclass(frozen=True)
class ProceduralSampler:
    """Procedural object ``index``, drawn uniformly from ``[0, count)``, built on first use.

    Deterministic: the object of an index depends only on (``seed``, index), and the index on
    the env's generator. An object is built once; later episodes reuse its folder.
    """

    seed: int = 0
    count: int = 1000
    root: Path | None = None  # None: default_cache_dir() / "procedural"

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError(f"ProceduralSampler: count must be >= 1, got {self.count}")

    def __call__(self, np_random: np.random.Generator) -> ObjectAsset:
        return self.build(int(np_random.integers(self.count)))

    def build(self, index: int) -> ObjectAsset:
        """Object ``index``: loaded if already built, else generated now."""
        from masslift.assets.procedural import build_procedural

        root = self.root or default_cache_dir() / "procedural"
        for folder in sorted(root.glob(f"proc_{self.seed}_{index:05d}_*")):
            if (folder / "object.json").is_file():
                return ObjectAsset.load(folder)
        return build_procedural(index, self.seed, root)


class ObjectPool:
    """The objects an environment draws from on reset (see module docstring)."""

    def __init__(self, objects: ObjectSource | None) -> None:
        self._sampler: Sampler | None = None
        self._assets: tuple[ObjectAsset, ...] = ()
        if objects is None:
            objects = ProceduralSampler()
        if isinstance(objects, str | os.PathLike):
            self._assets = tuple(load_library(objects))
        elif callable(objects) and not isinstance(objects, Sequence):
            self._sampler = objects
        elif isinstance(objects, Sequence):
            self._assets = tuple(_as_asset(o, i) for i, o in enumerate(objects))
            if not self._assets:
                raise ValueError("objects= is an empty list")
        else:
            raise ValueError(
                f"objects= must be a list, a folder or a sampler, got {type(objects).__name__}"
            )
        self._by_id = {a.id: a for a in self._assets}
        if len(self._by_id) != len(self._assets):
            raise ValueError("objects= lists the same object id twice")

    @property
    def assets(self) -> tuple[ObjectAsset, ...]:
        """The listed objects (empty for a sampler)."""
        return self._assets

    def __len__(self) -> int:
        return len(self._assets)

    def choose(self, np_random: np.random.Generator, options: Mapping[str, Any]) -> ObjectAsset:
        """The object of the next episode: from ``options`` if given, else drawn."""
        if "object" in options:
            asset = options["object"]
            if not isinstance(asset, ObjectAsset):
                raise ValueError(f"options['object'] must be an ObjectAsset, got {asset!r}")
            return asset
        if "object_id" in options:
            key = options["object_id"]
            if key not in self._by_id:
                raise ValueError(f"options['object_id']={key!r} is not among the env's objects")
            return self._by_id[key]
        if "object_index" in options:
            i = options["object_index"]
            if not (isinstance(i, int | np.integer) and 0 <= i < len(self._assets)):
                raise ValueError(
                    f"options['object_index']={i!r} out of range for {len(self._assets)} objects"
                )
            return self._assets[int(i)]
        if self._sampler is not None:
            asset = self._sampler(np_random)
            if not isinstance(asset, ObjectAsset):
                raise ValueError(f"the objects sampler returned {type(asset).__name__}")
            return asset
        return self._assets[int(np_random.integers(len(self._assets)))]


def _as_asset(item: ObjectAsset | str | os.PathLike, i: int) -> ObjectAsset:
    if isinstance(item, ObjectAsset):
        if item.root is None:
            raise ValueError(f"objects[{i}] ({item.id!r}) was not loaded from a folder")
        return item
    if isinstance(item, str | os.PathLike):
        return ObjectAsset.load(Path(item))
    raise ValueError(f"objects[{i}] must be an ObjectAsset or a folder, got {type(item).__name__}")
