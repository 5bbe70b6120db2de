"""``masslift bench datagen``: end-to-end RGB-D views/s, per process and wall, 1 vs N workers.

Each run renders the same objects into a fresh dataset through the real pipeline, in worker
processes that rasterise in their own thread, so "per process" is "per core":
``views_per_s_per_process`` is views / seconds the workers spent on objects,
``views_per_s_wall`` views / the run's wall time, start-up included.
``identical_across_workers`` compares every file of the datasets the runs wrote.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from masslift.core.machine import machine_info
from masslift.datagen.encode import PNG_COMPRESS_LEVEL
from masslift.datagen.generate import DatagenConfig
from masslift.datagen.run import RASTERISER_THREADS, RunOptions, generate_dataset

# The floors the user set: far above what training reads.
TARGET_VIEWS_PER_S_PER_PROCESS = 60.0
TARGET_VIEWS_PER_S_WALL_2_WORKERS = 100.0


def _measure(objects_dir: Path, out_dir: Path, workers: int) -> dict:
    options = RunOptions(workers=workers, progress=False, in_process=False)
    report = generate_dataset(objects_dir, out_dir, DatagenConfig(), options)
    if report["failures"]:
        raise RuntimeError(f"benchmark objects failed: {report['failures']}")
    views = report["views_written"]
    return {
        "workers": workers,
        "objects": report["objects_done"],
        "views": views,
        "wall_s": report["wall_s"],
        "worker_s": report["worker_s"],
        "views_per_s_wall": views / report["wall_s"],
        "views_per_s_per_process": views / report["worker_s"],
        "bytes_per_view": sum(p.stat().st_size for p in _files(out_dir).values()) / views,
        "split": report["split"],
    }


def _files(root: Path) -> dict[str, Path]:
    # Every file of a dataset by relative path, but the run's own report and lock.
    return {
        p.relative_to(root).as_posix(): p
        for p in root.rglob("*")
        if p.is_file() and p.name not in ("report.json", ".lock")
    }


def _identical(a: Path, b: Path) -> bool:
    fa, fb = _files(a), _files(b)
    return fa.keys() == fb.keys() and all(fa[k].read_bytes() == fb[k].read_bytes() for k in fa)


def run_benchmark(
    objects_dir: Path | None = None, n_objects: int = 24, max_workers: int = 2
) -> dict:
    """Render with 1 and ``max_workers`` workers; returns the figures (see module docstring)."""
    from masslift.assets.procedural import build_procedural

    if max_workers < 1:
        raise ValueError(f"max_workers must be >= 1, got {max_workers}")
    with tempfile.TemporaryDirectory(prefix="masslift_bench_datagen_") as tmp:
        if objects_dir is None:
            objects_dir = Path(tmp) / "objects"
            for i in range(n_objects):
                build_procedural(i, 0, objects_dir)
        runs, outs = [], []
        for workers in sorted({1, max_workers}):
            outs.append(Path(tmp) / f"data_w{workers}")
            runs.append(_measure(Path(objects_dir), outs[-1], workers))
        same = _identical(*outs) if len(outs) == 2 else None
    one, last = runs[0], runs[-1]
    machine = machine_info()  # plus the load and the rasteriser threads the workers inherit
    machine["load_average_1_5_15min"] = [round(x, 2) for x in os.getloadavg()]
    machine["LP_NUM_THREADS"] = os.environ.get("LP_NUM_THREADS", RASTERISER_THREADS)
    return {
        "machine": machine,
        "objects": {"folder": str(objects_dir), "count": one["objects"]},
        "image": f"640x480 PNG crops (RGB, mm depth, mask; zlib {PNG_COMPRESS_LEVEL}), float depth",
        "runs": runs,
        "identical_across_workers": same,
        "targets": {
            "views_per_s_per_process_min": TARGET_VIEWS_PER_S_PER_PROCESS,
            "met_per_process": one["views_per_s_per_process"] >= TARGET_VIEWS_PER_S_PER_PROCESS,
            "views_per_s_wall_2_workers_min": TARGET_VIEWS_PER_S_WALL_2_WORKERS,
            "met_wall": last["workers"] >= 2
            and last["views_per_s_wall"] >= TARGET_VIEWS_PER_S_WALL_2_WORKERS,
        },
    }
