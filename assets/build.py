"""Batch builder: one job per object, in parallel, reusing what an earlier run already built.

Each finished object folder gets a ``build_job.json`` next to its ``object.json``: the job's key
(SHA-256 of the job's parameters, its input files, the import settings and the source code of
the modules that produce objects) and the SHA-256 of every file the object consists of. A
later run with the same arguments finds the key, checks the files and reuses the folder without
calling any builder; anything else (missing, edited, different key) is rebuilt. Because the
sidecar is written only after the object folder is complete, an interrupted run resumes where it
stopped.

A job that failed on bad input (a ValueError/FileNotFoundError naming the file and reason) is
recorded in build_report.json under its key, and a re-run reports it again without redoing it;
other failures are retried. Failures never stop the batch: an exception in a job is recorded
with its message; a worker
process that dies (native crash, OOM kill) breaks the pool, so the jobs that were running are
retried one at a time in a fresh single-worker pool, and the one that kills that pool too is
recorded as failed.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
import traceback
from collections import deque
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from masslift.assets.mesh_import import ImportItem, ImportSettings, import_object, input_files
from masslift.assets.object_asset import ObjectAsset
from masslift.fileio import atomic_write_json, read_json, sha256_bytes, sha256_file

SIDECAR = "build_job.json"
REPORT = "build_report.json"
LIBRARY = "library.json"
INDEX = "index.csv"
INDEX_COLUMNS = (
    "id",
    "source",
    "category",
    "material",
    "mass_kg",
    "dim_x_m",
    "dim_y_m",
    "dim_z_m",
    "decomposition",
)
# Source files that cannot change an object's bytes; every other .py file of masslift.assets
# (writer, materials, procedural*, importers, ...) is part of the job key, so editing the code
# that makes objects invalidates reuse. Conservative: a docstring edit also forces a rebuild.
_NOT_OUTPUT_CODE = frozenset({"build.py", "cli.py", "__init__.py"})
_NOT_WRITTEN = frozenset({SIDECAR})


@dataclass(frozen=True)
class ProceduralJob:
    """Object number ``index`` of the procedural library with master ``seed``."""

    index: int
    seed: int
    category: str | None = None
    preset: str = "default"  # a key of masslift.assets.procedural.PRESETS
    mass_range_kg: tuple[float, float] | None = None  # None: the generator's 5 g - 5 kg

    @property
    def label(self) -> str:
        return f"procedural#{self.index}"

    def key_payload(self) -> dict[str, Any]:
        return {"kind": "procedural", **asdict(self)}

    def run(self, out_root: Path, settings: ImportSettings) -> ObjectAsset:
        from masslift.assets.procedural import build_procedural

        return build_procedural(
            self.index, self.seed, out_root, self.category, self.preset, self.mass_range_kg
        )


@dataclass(frozen=True)
class ImportJob:
    """One imported mesh (ShapeNetSem row or folder CSV row)."""

    item: ImportItem

    @property
    def label(self) -> str:
        return self.item.id

    def key_payload(self) -> dict[str, Any]:
        payload = asdict(self.item)
        payload["mesh_path"] = self.item.mesh_path.name
        payload["texture_dirs"] = [p.name for p in self.item.texture_dirs]
        # Content, not paths: moving the dataset does not force a rebuild, editing it does.
        payload["input_sha256"] = {
            p.name: sha256_file(p) if p.is_file() else "missing" for p in input_files(self.item)
        }
        return {"kind": "import", **payload}

    def run(self, out_root: Path, settings: ImportSettings) -> ObjectAsset:
        return import_object(self.item, out_root / self.item.id, settings)


Job = ProceduralJob | ImportJob


@dataclass(frozen=True)
class BuildConfig:
    """Where and how a batch runs."""

    out_root: Path
    settings: ImportSettings = field(default_factory=ImportSettings)
    workers: int = 0  # 0: one per CPU core; 1: in this process (no pool)
    progress: bool = True
    # "spawn": workers start clean (the parent may hold threads and native state).
    start_method: str = "spawn"

    def __post_init__(self) -> None:
        if self.workers < 0:
            raise ValueError(f"workers must be >= 0, got {self.workers}")
        if self.start_method not in ("spawn", "forkserver", "fork"):
            raise ValueError(f"start_method {self.start_method!r} not spawn/forkserver/fork")

    @property
    def n_workers(self) -> int:
        if self.workers:
            return self.workers
        # The cores this process may use (a container's CPU set), not all of the machine's.
        return (
            len(os.sched_getaffinity(0))
            if hasattr(os, "sched_getaffinity")
            else os.cpu_count() or 1
        )


def code_digest() -> str:
    """SHA-256 over the package version, masslift.fileio and the object-making asset modules."""
    import masslift.assets

    files = sorted(Path(masslift.assets.__file__).parent.glob("*.py"))
    files = [p for p in files if p.name not in _NOT_OUTPUT_CODE]
    parts = [
        masslift.__version__,
        f"fileio:{sha256_file(Path(masslift.__file__).parent / 'fileio.py')}",
    ]
    parts += [f"{p.name}:{sha256_file(p)}" for p in files]
    return sha256_bytes("\n".join(parts).encode())


def job_key(job: Job, settings: ImportSettings, code: str) -> str:
    """SHA-256 of everything that decides the job's output (see the module docstring)."""
    payload = {"job": job.key_payload(), "code": code}
    if isinstance(job, ImportJob):
        settings_d = asdict(settings)
        settings_d["decompose"].pop("cache_dir")  # where the cache lives changes no result
        settings_d["decompose"].pop("timeout_s")
        payload["settings"] = settings_d
    return sha256_bytes(json.dumps(payload, sort_keys=True, default=str).encode())


def _object_files(folder: Path) -> dict[str, str]:
    return {
        p.name: sha256_file(p)
        for p in sorted(folder.iterdir())
        if p.is_file() and p.name not in _NOT_WRITTEN and not p.name.startswith(".")
    }


def reusable_objects(out_root: Path) -> dict[str, Path]:
    """job key -> folder, for every folder whose sidecar's file hashes all still match."""
    found = {}
    for sidecar in sorted(out_root.glob(f"*/{SIDECAR}")):
        folder = sidecar.parent
        try:
            record = read_json(sidecar)
            if record["object_id"] != ObjectAsset.load(folder).id:
                continue
            # Files added later by other tools do not matter; every recorded one must match.
            files = record["files"]
            if not files or any(
                sha256_file(folder / name) != digest for name, digest in files.items()
            ):
                continue  # edited or half-replaced: rebuild
        except (ValueError, FileNotFoundError, KeyError, TypeError, AttributeError):
            continue
        found[record["job_key"]] = folder
    return found


def previous_input_failures(out_root: Path) -> dict[str, dict[str, Any]]:
    """job key -> result, for jobs the last report recorded as failing on bad input."""
    try:
        items = read_json(out_root / REPORT).get("items", [])
    except (ValueError, FileNotFoundError, AttributeError):
        return {}
    return {
        r["key"]: {k: v for k, v in r.items() if k != "from_previous_run"}
        for r in items
        if isinstance(r, dict) and r.get("status") == "failed" and r.get("input_error")
    }


def run_job(job: Job, key: str, out_root: Path, settings: ImportSettings) -> dict[str, Any]:
    """Build one object and its sidecar; never raises (a failure is a result)."""
    start = time.perf_counter()
    try:
        asset = job.run(out_root, settings)
        atomic_write_json(
            asset.folder / SIDECAR,
            {
                "job_key": key,
                "job": job.label,
                "object_id": asset.id,
                "files": _object_files(asset.folder),
            },
        )
        status: dict[str, Any] = {"status": "built", "id": asset.id, "folder": asset.folder.name}
    except (ValueError, FileNotFoundError) as e:
        # Bad input: the same input fails the same way, so a re-run may report it from cache.
        status = {"status": "failed", "reason": str(e), "input_error": True}
    except RuntimeError as e:
        status = {"status": "failed", "reason": str(e)}
    except Exception as e:  # a bug or an unforeseen input: keep the traceback for the report
        status = {
            "status": "failed",
            "reason": f"{type(e).__name__}: {e}",
            "traceback": traceback.format_exc(limit=8),
        }
    return {"job": job.label, "key": key, "seconds": time.perf_counter() - start, **status}


def _died(job: Job, key: str) -> dict[str, Any]:
    return {
        "job": job.label,
        "key": key,
        "seconds": 0.0,
        "status": "failed",
        "reason": "worker process died while building it (native crash or killed)",
    }


def _run_pool(todo: Sequence[tuple[Job, str]], config: BuildConfig) -> Iterator[dict[str, Any]]:
    """Results of ``todo`` in completion order, surviving workers that die."""
    ctx = get_context(config.start_method)
    normal, suspects = deque(todo), deque[tuple[Job, str]]()
    while normal or suspects:
        isolated = bool(suspects)
        queue = deque([suspects.popleft()]) if isolated else normal
        size = 1 if isolated else min(config.n_workers, len(normal))
        pool = ProcessPoolExecutor(max_workers=size, mp_context=ctx)
        try:
            running: dict = {}
            broken = False
            while (queue and not broken) or running:
                while queue and not broken and len(running) < 2 * size:
                    job, key = queue.popleft()
                    fut = pool.submit(run_job, job, key, config.out_root, config.settings)
                    running[fut] = (job, key)
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in done:
                    job, key = running.pop(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        if not isolated:
                            suspects.append((job, key))
                            continue
                        result = _died(job, key)
                    yield result
        except BaseException:
            # Ctrl-C (or the consumer stopping): do not wait for the queue; running workers
            # get the same SIGINT, and what they already wrote is complete (atomic folders).
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)


def _write_if_changed(path: Path, text: str) -> None:
    # Unchanged listings keep their bytes and mtime, so a pure reuse run rewrites nothing but
    # the report.
    if path.is_file() and path.read_text(encoding="utf-8") == text:
        return
    from masslift.fileio import atomic_write_text

    atomic_write_text(path, text)


def write_listing(out_root: Path, assets: Sequence[ObjectAsset]) -> None:
    """library.json and index.csv: one summary row per object (object.json has the rest)."""
    assets = sorted(assets, key=lambda a: a.id)
    library = {
        "objects": [
            {
                "id": a.id,
                "folder": a.folder.name,
                "source": a.source,
                "category": a.category,
                "material": a.material,
                "mass_kg": a.mass_kg,
                "dims_m": list(a.dims_m),
                "volume_m3": a.volume_m3,
                "friction": a.friction,
                "crush_force_n": a.crush_force_n,
                "decomposition": a.decomposition,
            }
            for a in assets
        ],
        "count": len(assets),
    }
    _write_if_changed(out_root / LIBRARY, json.dumps(library, indent=2, sort_keys=True) + "\n")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(INDEX_COLUMNS)
    for a in assets:
        dims = [f"{d:.6f}" for d in a.dims_m]
        writer.writerow(
            [a.id, a.source, a.category, a.material, f"{a.mass_kg:.6g}", *dims, a.decomposition]
        )
    _write_if_changed(out_root / INDEX, buf.getvalue())


def build_library(
    jobs: Sequence[Job], config: BuildConfig, scan_report: dict | None = None
) -> dict[str, Any]:
    """Run ``jobs`` into ``config.out_root``; write and return the build report."""
    from tqdm import tqdm

    start = time.perf_counter()
    out_root = Path(config.out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    code = code_digest()
    keyed = [(job, job_key(job, config.settings, code)) for job in jobs]
    reuse = reusable_objects(out_root)
    known_failures = previous_input_failures(out_root)
    results: list[dict[str, Any]] = []
    todo = []
    for job, key in keyed:
        if key in known_failures:
            results.append({**known_failures[key], "seconds": 0.0, "from_previous_run": True})
        elif key in reuse:
            folder = reuse[key]
            results.append(
                {
                    "job": job.label,
                    "key": key,
                    "status": "reused",
                    "id": folder.name,
                    "folder": folder.name,
                    "seconds": 0.0,
                }
            )
        else:
            todo.append((job, key))
    interrupted = False
    bar = tqdm(total=len(keyed), initial=len(results), unit="obj", disable=not config.progress)
    try:
        stream: Iterator[dict[str, Any]]
        if config.n_workers == 1 or len(todo) <= 1:
            stream = (run_job(j, k, out_root, config.settings) for j, k in todo)
        else:
            stream = _run_pool(todo, config)
        for result in stream:
            results.append(result)
            bar.update(1)
            if result["status"] == "failed" and config.progress:
                bar.write(f"skipped {result['job']}: {result['reason']}")
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        bar.close()
        report = _finish(out_root, keyed, results, scan_report, start, interrupted)
    return report


def category_table(assets: Sequence[ObjectAsset]) -> dict[str, dict[str, Any]]:
    """Per category: count, mass and longest side as [min, median, max], median dims."""
    by_cat: dict[str, list[ObjectAsset]] = {}
    for a in assets:
        by_cat.setdefault(a.category, []).append(a)
    table = {}
    for cat in sorted(by_cat):
        mass = np.array([a.mass_kg for a in by_cat[cat]])
        dims = np.array([a.dims_m for a in by_cat[cat]])  # (N, 3)
        longest = dims.max(axis=1)
        table[cat] = {
            "count": len(mass),
            "mass_kg": [float(mass.min()), float(np.median(mass)), float(mass.max())],
            "longest_side_m": [
                float(longest.min()),
                float(np.median(longest)),
                float(longest.max()),
            ],
            "dims_median_m": [float(x) for x in np.median(dims, axis=0)],
        }
    return table


def _finish(out_root, keyed, results, scan_report, start, interrupted) -> dict[str, Any]:
    order = {key: i for i, (_, key) in enumerate(keyed)}
    results = sorted(results, key=lambda r: order[r["key"]])
    folders, seen = [], set()
    for r in results:
        if r["status"] in ("built", "reused"):
            if r["folder"] in seen:
                r.update(
                    status="failed",
                    reason=f"object folder {r['folder']} already written "
                    "by another job of this batch (duplicate id)",
                )
                continue
            seen.add(r["folder"])
            folders.append(out_root / r["folder"])
    assets = [ObjectAsset.load(f) for f in folders]
    write_listing(out_root, assets)
    counts = {s: sum(r["status"] == s for r in results) for s in ("built", "reused", "failed")}
    report = {
        "out": str(out_root),
        "jobs": len(keyed),
        **counts,
        "not_run": len(keyed) - len(results),
        "interrupted": interrupted,
        "seconds": time.perf_counter() - start,
        "build_seconds": sum(r["seconds"] for r in results if r["status"] == "built"),
        "scan": scan_report or {},
        "failed_items": [
            {k: r[k] for k in ("job", "reason", "traceback") if k in r}
            for r in results
            if r["status"] == "failed"
        ],
        "categories": category_table(assets),
        "items": results,
    }
    atomic_write_json(out_root / REPORT, report)
    return report
