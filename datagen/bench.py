"""``masslift bench datagen``: end-to-end RGB-D views/s per process, 1 vs N workers, overhead.

Each configuration renders the same objects into a fresh dataset through the real pipeline
(render, depth linearisation, PNG encoding, file checks, writing, manifest) in worker processes
rasterising in their own thread (Mesa llvmpipe, ``LP_NUM_THREADS=0``), so "per process" is
"per core". Each worker draws a probe scene before its first object (GL context, shader
compiles), so the figures are steady state. Reported per run:
- ``views_per_s_per_process``: views / seconds the workers spent on objects;
- ``views_per_s_wall``: views / wall time of the whole run (process start-up included);
- ``render_fraction``: share of worker time inside MuJoCo's own render calls (context setup,
  scene update, render, read-back); ``overhead_fraction`` is everything else;
- ``stages_s``: worker seconds per stage (scene build, render, postprocess, encode, ...).
``speedup_wall`` compares whole runs (start-up included); ``speedup_steady`` compares N workers'
summed per-process rate with one worker's, which shows contention for the cores (a shared or
busy machine) rather than start-up. ``machine.load_average_1_5_15min`` tells how busy it was.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

from masslift.datagen.encode import PNG_COMPRESS_LEVEL
from masslift.datagen.generate import DatagenConfig
from masslift.datagen.run import RASTERISER_THREADS, RunOptions, generate_dataset
from masslift.fileio import read_json

PRIMITIVE_SIZES = (
    ("box", (0.12, 0.08, 0.2)),
    ("cylinder", (0.04, 0.18)),
    ("sphere", (0.06,)),
    ("box", (0.3, 0.2, 0.1)),
    ("cylinder", (0.08, 0.1)),
)


def build_objects(out_root: Path, n_objects: int, seed: int = 0) -> str:
    """Procedural objects if the generator is installed, else primitives; returns which."""
    try:
        from masslift.assets.procedural import build_procedural
    except ImportError:
        build_procedural = None
    if build_procedural is not None:
        for i in range(n_objects):
            build_procedural(i, seed, out_root)
        return "procedural"
    from masslift.assets.primitives import write_primitive

    for i in range(n_objects):
        shape, size = PRIMITIVE_SIZES[i % len(PRIMITIVE_SIZES)]
        scale = 1.0 + 0.1 * (i // len(PRIMITIVE_SIZES))
        size = tuple(s * scale for s in size)
        write_primitive(out_root / f"prim_{i:03d}", shape, size, 500.0 + 100.0 * i)
    return "primitive"


def _measure(objects_dir: Path, out_dir: Path, workers: int) -> dict:
    report = generate_dataset(
        objects_dir,
        out_dir,
        DatagenConfig(),
        RunOptions(workers=workers, progress=False, in_process=False),
    )
    if report["failures"]:
        raise RuntimeError(f"benchmark objects failed: {report['failures']}")
    views = report["views_written"]
    worker_s = report["worker_s"]
    render_s = report["render_s"]
    stages = report["stages_s"]
    return {
        "workers": workers,
        "objects": report["objects_done"],
        "views": views,
        "wall_s": report["wall_s"],
        "worker_s": worker_s,
        "views_per_s_wall": views / report["wall_s"],
        "views_per_s_per_process": views / worker_s,
        "render_fraction": render_s / worker_s,
        "overhead_fraction": 1.0 - render_s / worker_s,
        "stages_s": stages,
        "bytes_per_view": _dataset_bytes(out_dir) / views,
    }


def _dataset_bytes(root: Path) -> int:
    return sum(p.stat().st_size for p in (root / "objects").rglob("*") if p.is_file())


def run_benchmark(
    objects_dir: Path | None = None,
    n_objects: int = 24,
    max_workers: int = 2,
    keep: Path | None = None,
) -> dict:
    """Render with 1 and ``max_workers`` workers; returns the figures (see module docstring)."""
    if max_workers < 1:
        raise ValueError(f"max_workers must be >= 1, got {max_workers}")
    with tempfile.TemporaryDirectory(prefix="masslift_bench_datagen_") as tmp:
        work = Path(keep) if keep else Path(tmp)
        if objects_dir is None:
            objects_dir = work / "objects"
            t0 = time.perf_counter()
            kind = build_objects(objects_dir, n_objects)
            build_s = time.perf_counter() - t0
        else:
            kind, build_s = "given", 0.0
        runs = []
        for workers in sorted({1, max_workers}):
            out = work / f"data_w{workers}"
            if out.exists():
                raise ValueError(f"{out}: exists; --keep needs an empty folder")
            runs.append(_measure(Path(objects_dir), out, workers))
        if len(runs) == 2:
            a, b = (
                (work / "data_w1" / "manifest.parquet"),
                (work / f"data_w{max_workers}" / "manifest.parquet"),
            )
            same = a.read_bytes() == b.read_bytes()
        else:
            same = None
        split = read_json(work / "data_w1" / "split.json")
    one = runs[0]
    return {
        "machine": {
            "cpus": os.cpu_count(),
            "load_average_1_5_15min": [round(x, 2) for x in os.getloadavg()],
            "platform": platform.platform(),
            "python": platform.python_version(),
            # What the workers rasterise with: their default unless the caller's environment
            # sets it (it is inherited).
            "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", RASTERISER_THREADS),
        },
        "objects": {"kind": kind, "count": one["objects"], "build_s": build_s},
        "image": "640x480, RGB PNG + uint16 depth PNG + 1-bit mask PNG + float depth, "
        f"Pillow zlib level {PNG_COMPRESS_LEVEL}",
        "runs": runs,
        "speedup_wall": (runs[-1]["views_per_s_wall"] / one["views_per_s_wall"]),
        # Excludes process start-up: N busy workers render N x their per-process rate.
        "speedup_steady": (
            runs[-1]["workers"]
            * runs[-1]["views_per_s_per_process"]
            / one["views_per_s_per_process"]
        ),
        "manifest_identical_across_workers": same,
        "split": {"train": len(split["train"]), "test": len(split["test"])},
        "targets": {
            "views_per_s_per_core_min": 10.0,
            "overhead_fraction_max": 0.25,
            "met_views_per_s": one["views_per_s_per_process"] >= 10.0,
            "met_overhead": one["overhead_fraction"] < 0.25,
        },
    }
