"""From a view dataset (the datagen contract) to cached tensors and training / evaluation batches.

Decoding PNGs and back-projecting 640 x 480 depth maps dominates a naive data loader on two
cores, so every view is read once: its crop is resized to the model's input size and at most
``cache_points`` of its back-projected points are kept. Each epoch then redraws the
``n_points`` cloud from the cached points (a uniform subset of a uniform subset is uniform).
A view that cannot be read or fails validation is recorded in ``skipped`` and left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from masslift.estimator.augment import AugmentConfig, augment_batch
from masslift.estimator.pointcloud import (
    choose_points,
    keys_from_generator,
    keys_from_seeds,
    pad_point_sets,
    sample_point_cloud,
    subsample,
    surface_in_view,
)
from masslift.estimator.preprocess import PreprocessConfig, normalize_images, prepare_view
from masslift.fileio import derive_seed

LABELS = ("object_id", "view", "category", "material")


def view_seed(seed: int, object_id: str, view: str, purpose: str) -> int:
    """A view's own seed: the same view gets the same random choices in any order or batch."""
    return derive_seed(seed, purpose, object_id, view)


class _PreparedViews(Dataset):
    """Reads and preprocesses views (in DataLoader workers); failures come back as records."""

    def __init__(
        self, dataset: Dataset, preprocess: PreprocessConfig, seed: int, with_surface: bool
    ):
        self.dataset = dataset
        self.preprocess = preprocess
        self.seed = seed
        self.with_surface = with_surface

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]  # torch's Dataset declares no __len__

    def __getitem__(self, index: int) -> dict[str, Any]:
        labels = {k: "?" for k in LABELS}
        name = f"view {index}"
        try:
            item = self.dataset[index]
            labels = {k: str(item.get(k, "?")) for k in LABELS}
            name = f"view {index} ({labels['object_id']}/{labels['view']})"
            mass = float(item["mass_kg"])
            if not np.isfinite(mass) or mass <= 0:
                raise ValueError(f"{name}: mass_kg={mass} must be finite and > 0")
            image, points = prepare_view(
                item["rgb"], item["depth_m"], item["K"], item["mask"], self.preprocess, name
            )
            rng = np.random.default_rng(
                view_seed(self.seed, labels["object_id"], labels["view"], "cache")
            )
            out = {
                "image": image,
                "points": subsample(points, self.preprocess.cache_points, rng),
                "mass_kg": mass,
            }
            if self.with_surface:
                n_surface = len(item["surface_points_m"])
                if n_surface < self.preprocess.target_points:
                    raise ValueError(
                        f"{name}: surface_points_m has {n_surface} points, fewer than "
                        f"target_points={self.preprocess.target_points}"
                    )
                out["surface"] = surface_in_view(
                    item["surface_points_m"], item["T_obj_cam"], self.preprocess.cache_points, rng
                )
        except (KeyError, ValueError, OSError, np.linalg.LinAlgError) as e:
            detail = f"{name}: missing field {e}" if isinstance(e, KeyError) else str(e)
            return {"error": detail, "index": index, **labels}
        return {**out, "index": index, **labels}


def _identity(item: Any) -> Any:
    return item


@dataclass
class ViewCache:
    """Preprocessed views held in memory."""

    images: torch.Tensor  # (V, S, S, 3) uint8
    points_m: torch.Tensor  # (V, C, 3) float32 camera-frame metres, zero-padded
    counts: torch.Tensor  # (V,) real points per view
    mass_kg: torch.Tensor  # (V,) float64
    surface_m: torch.Tensor | None  # (V, T, 3) float32 complete surface in the camera frame
    surface_counts: torch.Tensor | None  # (V,) real surface points per view
    labels: dict[str, list[str]]  # LABELS -> one string per view
    skipped: list[dict[str, Any]] = field(default_factory=list)
    # (V, 2) category and material indices into a model's vocabularies, -1 outside them
    # (set by with_vocabularies for models with label heads).
    label_ids: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.mass_kg.shape[0])

    def with_vocabularies(self, categories: Sequence[str], materials: Sequence[str]) -> ViewCache:
        """This cache with ``label_ids`` for the given vocabularies (shares the tensors)."""
        ids = [
            [vocab.index(v) if v in vocab else -1 for v in self.labels[key]]
            for key, vocab in (("category", list(categories)), ("material", list(materials)))
        ]
        return replace(self, label_ids=torch.tensor(ids, dtype=torch.long).T.reshape(-1, 2))

    def subset(self, keep: np.ndarray) -> ViewCache:
        """The views where ``keep (V,)`` is True, as a new cache (skipped records kept)."""
        idx = torch.from_numpy(np.flatnonzero(np.asarray(keep, dtype=bool)))
        take = lambda t: None if t is None else t[idx]  # noqa: E731
        return ViewCache(
            images=self.images[idx],
            points_m=self.points_m[idx],
            counts=self.counts[idx],
            mass_kg=self.mass_kg[idx],
            surface_m=take(self.surface_m),
            surface_counts=take(self.surface_counts),
            labels={k: [v[i] for i in idx.tolist()] for k, v in self.labels.items()},
            skipped=list(self.skipped),
            label_ids=take(self.label_ids),
        )


def concat_caches(caches: Sequence[ViewCache]) -> ViewCache:
    """One cache of all views of ``caches`` (clouds and surfaces re-padded to the largest)."""
    if not caches:
        raise ValueError("concat_caches: no caches")
    if len(caches) == 1:
        return caches[0]

    def padded(tensors: list[torch.Tensor]) -> torch.Tensor:  # (V_i, M_i, 3) -> (V, M, 3)
        width = max(t.shape[1] for t in tensors)
        return torch.cat(
            [torch.nn.functional.pad(t, (0, 0, 0, width - t.shape[1])) for t in tensors]
        )

    surfaces = [c.surface_m for c in caches if c.surface_m is not None]
    surface_counts = [c.surface_counts for c in caches if c.surface_counts is not None]
    with_surface = len(surfaces) == len(surface_counts) == len(caches)
    if not with_surface and (surfaces or surface_counts):
        raise ValueError("concat_caches: only some caches have complete surfaces")
    ids = [c.label_ids for c in caches if c.label_ids is not None]
    return ViewCache(
        images=torch.cat([c.images for c in caches]),
        points_m=padded([c.points_m for c in caches]),
        counts=torch.cat([c.counts for c in caches]),
        mass_kg=torch.cat([c.mass_kg for c in caches]),
        surface_m=padded(surfaces) if with_surface else None,
        surface_counts=torch.cat(surface_counts) if with_surface else None,
        labels={k: [v for c in caches for v in c.labels[k]] for k in caches[0].labels},
        skipped=[s for c in caches for s in c.skipped],
        label_ids=torch.cat(ids) if len(ids) == len(caches) else None,
    )


def build_cache(
    dataset: Dataset,
    preprocess: PreprocessConfig,
    seed: int,
    with_surface: bool,
    workers: int = 0,
    progress: bool = False,
    desc: str = "caching views",
) -> ViewCache:
    """Read every view of ``dataset`` once; see the module docstring."""
    from tqdm import tqdm

    loader = DataLoader(
        _PreparedViews(dataset, preprocess, seed, with_surface),
        batch_size=None,
        num_workers=workers,
        collate_fn=_identity,
    )
    kept: list[dict[str, Any]] = []
    skipped: list[dict[str, Any]] = []
    for item in tqdm(loader, total=len(loader), desc=desc, disable=not progress, leave=False):
        (skipped if "error" in item else kept).append(item)
    if not kept:
        first = skipped[0]["error"] if skipped else "dataset is empty"
        raise ValueError(f"no usable views ({len(skipped)} skipped; first: {first})")
    points, counts = pad_point_sets([k["points"] for k in kept])
    surface = surface_counts = None
    if with_surface:
        surface, surface_counts = pad_point_sets([k["surface"] for k in kept])
    return ViewCache(
        images=torch.from_numpy(np.stack([k["image"] for k in kept])),
        points_m=points,
        counts=counts,
        mass_kg=torch.tensor([k["mass_kg"] for k in kept], dtype=torch.float64),
        surface_m=surface,
        surface_counts=surface_counts,
        labels={name: [k[name] for k in kept] for name in LABELS},
        skipped=skipped,
    )


@dataclass
class Batch:
    """Model inputs and targets for a set of views."""

    images: torch.Tensor  # (B, 3, S, S) normalised
    points: torch.Tensor | None  # (B, N, 3) preprocessed clouds; None for RGB-only models
    mass_kg: torch.Tensor  # (B,)
    surface: torch.Tensor | None  # (B, T, 3) reconstruction target in the clouds' frame
    geometry: torch.Tensor | None = None  # (B, 3) the clouds' ln principal extents, metres
    labels: torch.Tensor | None = None  # (B, 2) category / material ids, -1 unknown

    def to(self, device: torch.device) -> Batch:
        move = lambda t: None if t is None else t.to(device, non_blocking=True)  # noqa: E731
        return Batch(
            self.images.to(device, non_blocking=True),
            move(self.points),
            self.mass_kg.to(device, non_blocking=True),
            move(self.surface),
            move(self.geometry),
            move(self.labels),
        )

    def inputs(self) -> dict[str, torch.Tensor | None]:
        """The model's keyword inputs (no targets)."""
        return {"images": self.images, "points": self.points, "geometry": self.geometry}

    def targets(self) -> dict[str, torch.Tensor | None]:
        """The model's keyword targets."""
        return {"mass_kg": self.mass_kg, "surface": self.surface, "labels": self.labels}


def make_batch(
    cache: ViewCache,
    idx: torch.Tensor,
    preprocess: PreprocessConfig,
    need_points: bool,
    need_surface: bool,
    augment: AugmentConfig | None = None,
    generator: torch.Generator | None = None,
    seed: int = 0,
) -> Batch:
    """Views ``idx (B,)`` as a batch.

    Training (``augment`` given): every random draw comes from ``generator``. Evaluation: no
    augmentation, and each view draws its cloud from its own seed so its prediction does not
    depend on batch size or order.
    """
    if augment is not None and generator is None:
        raise ValueError("make_batch: augment= draws from generator=, and none was given")
    b = len(idx)

    def keys(m: int, purpose: str) -> torch.Tensor:
        if augment is not None and generator is not None:  # (generator is given with augment)
            return keys_from_generator((b, m), generator)
        ids, views = cache.labels["object_id"], cache.labels["view"]
        return keys_from_seeds(
            [view_seed(seed, ids[i], views[i], purpose) for i in idx.tolist()], m
        )

    points = surface = geometry = None
    if need_points or need_surface:
        cloud = sample_point_cloud(
            cache.points_m[idx],
            cache.counts[idx],
            keys(cache.points_m.shape[1], "cloud"),
            preprocess.n_points,
            preprocess.point_scale_m,
        )
        points = cloud.points if need_points else None
        geometry = cloud.log_extent_m if need_points else None
        if need_surface and cache.surface_m is not None and cache.surface_counts is not None:
            full = cache.surface_m[idx]  # (B, T, 3)
            chosen, _ = choose_points(
                full,
                cache.surface_counts[idx],
                keys(full.shape[1], "surface"),
                preprocess.target_points,
            )
            # Same frame and scale as the input cloud: centred on the *visible* points' mean.
            surface = (chosen - cloud.centroid_m.unsqueeze(1)) / preprocess.point_scale_m
    images = cache.images[idx]
    if augment is not None and generator is not None:
        images, points, surface = augment_batch(images, points, surface, augment, generator)
    labels = None if cache.label_ids is None else cache.label_ids[idx]
    return Batch(
        normalize_images(images, preprocess),
        points,
        cache.mass_kg[idx].float(),
        surface,
        geometry,
        labels,
    )


def epoch_batches(
    sizes: Sequence[int], batch_size: int, epoch: int, seed: int, rank: int = 0, world: int = 1
) -> list[tuple[int, torch.Tensor]]:
    """This process's batches for one epoch as ``(source, view indices)``, all sources interleaved.

    Each source is shuffled per epoch and sharded across processes with DistributedSampler
    (padded so every rank gets as many batches); the sources' batches are then interleaved in a
    random order that every rank shares, so all ranks step through the same kind of batch.
    A last batch of one view is dropped (BatchNorm cannot train on it).
    """
    if batch_size % world:
        raise ValueError(f"batch_size={batch_size} must be divisible by the {world} processes")
    per_rank = batch_size // world
    batches: list[tuple[int, torch.Tensor]] = []
    for source, n in enumerate(sizes):
        sampler: DistributedSampler[int] = DistributedSampler(
            range(n),  # type: ignore[arg-type]  # DistributedSampler reads only its len()
            num_replicas=world,
            rank=rank,
            shuffle=True,
            seed=derive_seed(seed, "shuffle", source) % 2**31,
        )
        sampler.set_epoch(epoch)
        idx = torch.tensor(list(sampler), dtype=torch.long)
        batches += [
            (source, chunk) for chunk in idx.split(per_rank) if len(chunk) >= min(2, per_rank)
        ]
    order = torch.randperm(
        len(batches),
        generator=torch.Generator().manual_seed(derive_seed(seed, "interleave", epoch)),
    )
    return [batches[i] for i in order.tolist()]
