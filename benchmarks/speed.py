"""``masslift bench speed``: one table of the pipeline's throughput, with the machine next to it.

Each probe calls the owning package's own benchmark code in-process with small sizes:

* ``datagen``: ``masslift.datagen.bench.run_benchmark`` (end-to-end RGB-D views/s per process
  with 1 worker and wall views/s with 2);
* ``env``: ``masslift.envs.bench.run_benchmark`` (env steps/s in state and rgbd modes, one
  pinned core, wall and CPU-time rates);
* ``infer``: ``MassEstimator.predict`` ms per 640 x 480 view (batch 1) on the estimator's
  benchmark view, with ``--run``'s checkpoint or random weights of the cpu preset;
* ``train``: ``masslift.estimator.bench.bench_train`` samples/s per variant at the cpu preset.

A probe that fails is recorded with its error and the others still run.
"""

from __future__ import annotations

import statistics
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from masslift.benchmarks.report import markdown_table, write_report
from masslift.core.machine import machine_info, machine_line

TRAIN_VARIANTS = ("densenet", "densenet+pointnet")


@dataclass(frozen=True)
class SpeedBenchConfig:
    """Sizes of the speed probes (small: a quick check of every stage on 2 cores, not a study)."""

    out: Path
    run: Path | None = None  # checkpoint for the inference timing; None: random weights
    n_objects: int = 4  # objects rendered by the datagen probe
    env_steps: int = 400  # env steps per mode
    infer_repeats: int = 20
    train_steps: int = 3  # timed training steps per variant (after one warm-up)
    train_variants: tuple[str, ...] = TRAIN_VARIANTS
    progress: bool = True
    command: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("n_objects", "env_steps", "infer_repeats", "train_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"bench speed: {name} must be >= 1, got {getattr(self, name)}")


def probe_datagen(cfg: SpeedBenchConfig) -> list[dict[str, Any]]:
    from masslift.datagen.bench import run_benchmark

    r = run_benchmark(n_objects=cfg.n_objects, max_workers=2)
    one, last = r["runs"][0], r["runs"][-1]
    return [
        _row("datagen", "RGB-D views/s per process (640x480, 1 worker)",
             one["views_per_s_per_process"], "views/s", f"{one['views']} views, {one['objects']} objects"),
        _row("datagen", f"RGB-D views/s wall ({last['workers']} workers)", last["views_per_s_wall"],
             "views/s", "identical outputs" if r["identical_across_workers"] else "outputs differ"),
    ]  # fmt: skip


def probe_env(cfg: SpeedBenchConfig) -> list[dict[str, Any]]:
    from masslift.envs.bench import run_benchmark

    r = run_benchmark(steps=cfg.env_steps, n_objects=cfg.n_objects)
    return [
        _row("env", f"env steps/s ({m['mode']})", m["steps_per_s"], "steps/s",
             f"{m['cpu_steps_per_s']:.0f}/s in CPU time; one core" + (f"; {m['note']}" if m.get("note") else ""))
        for m in r["modes"]
    ]  # fmt: skip


def probe_infer(cfg: SpeedBenchConfig) -> list[dict[str, Any]]:
    import torch

    from masslift.estimator.bench import sphere_view
    from masslift.estimator.config import preset
    from masslift.estimator.inference import MassEstimator
    from masslift.estimator.model import build_model

    if cfg.run is not None:
        from masslift.estimator.runs import resolve_checkpoint

        ckpt = resolve_checkpoint(cfg.run)
        est, what = MassEstimator.from_checkpoint(ckpt), f"checkpoint {ckpt}"
    else:
        config = preset("cpu", "densenet+pointnet")
        model = build_model(config.model, seed=0, load_weights=False)
        est, what = MassEstimator(model, config), "densenet+pointnet, cpu preset, random weights"
    rgb, depth, K, mask = sphere_view()
    for _ in range(3):  # warm-up: first calls allocate
        est.predict(rgb, depth, K, mask)
    times_ms = []
    for _ in range(cfg.infer_repeats):
        t0 = time.perf_counter()
        est.predict(rgb, depth, K, mask)
        times_ms.append(1e3 * (time.perf_counter() - t0))
    note = (
        f"{what}; median of {cfg.infer_repeats}, {torch.get_num_threads()} threads; target < 50 ms"
    )
    return [_row("estimator", "inference ms per object (batch 1, 640x480 input)",
                 statistics.median(times_ms), "ms", note)]  # fmt: skip


def probe_train(cfg: SpeedBenchConfig) -> list[dict[str, Any]]:
    from masslift.estimator.bench import bench_train

    records = bench_train(list(cfg.train_variants), "cpu", cfg.train_steps, 3780)
    return [
        _row("estimator", f"training samples/s ({r['variant']}, cpu preset)", r["samples_per_s"],
             "samples/s", f"{r['image_px']} px, batch {r['batch']}")
        for r in records
    ]  # fmt: skip


def _row(package: str, metric: str, value: float, unit: str, note: str = "") -> dict[str, Any]:
    return {"package": package, "metric": metric, "value": float(value), "unit": unit, "note": note}


PROBES: dict[str, Callable[[SpeedBenchConfig], list[dict[str, Any]]]] = {
    "datagen": probe_datagen,
    "env": probe_env,
    "infer": probe_infer,
    "train": probe_train,
}


def run_speed_bench(cfg: SpeedBenchConfig) -> dict[str, Any]:
    """Run every probe (recording failures), write ``speed.json`` and ``speed.md``."""
    import torch
    from tqdm import tqdm

    # torchvision (via the estimator) before any probe renders: imported after Mesa's EGL has
    # rendered in this process (the env probe's rgbd mode), it segfaults (triton vs llvmpipe).
    import masslift.estimator.inference  # noqa: F401

    t0 = time.perf_counter()
    torch.set_num_threads(2)
    rows, failures, probe_s = [], {}, {}
    for name, probe in tqdm(PROBES.items(), desc="bench speed", disable=not cfg.progress):
        t = time.perf_counter()
        try:
            rows += probe(cfg)
        except Exception as e:  # a broken probe must not hide the others' figures
            failures[name] = f"{type(e).__name__}: {e}"
            if cfg.progress:
                traceback.print_exc()
        probe_s[name] = time.perf_counter() - t
    if not rows:
        raise RuntimeError(f"bench speed: every probe failed: {failures}")
    machine = machine_info()
    table = markdown_table(
        ["package", "metric", "value", "unit", "note"],
        [[r["package"], r["metric"], r["value"], r["unit"], r["note"]] for r in rows],
    )
    markdown = f"### Speed\n\nMachine: {machine_line(machine)}\n\n{table}"
    if failures:
        markdown += (
            "\nProbes that failed: " + "; ".join(f"{k}: {v}" for k, v in failures.items()) + "\n"
        )
    settings = {
        "run": None if cfg.run is None else str(cfg.run),
        "n_objects": cfg.n_objects,
        "env_steps": cfg.env_steps,
        "infer_repeats": cfg.infer_repeats,
        "train_steps": cfg.train_steps,
        "train_variants": list(cfg.train_variants),
    }
    results = {"rows": rows, "failures": failures, "probe_s": probe_s}
    write_report(cfg.out, "speed", settings=settings, results=results, markdown=markdown,
                 wall_s=time.perf_counter() - t0, command=cfg.command, machine=machine)  # fmt: skip
    return {"results": results, "markdown": markdown, "out": Path(cfg.out)}
