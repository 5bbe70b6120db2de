"""Render a whole object library into a dataset: in process, in local worker processes, or on Ray.

Guarantees (see also generate.py):
- resumable: objects whose folder is complete (matching fingerprint and file checks) are
  skipped; anything else is rendered again from scratch;
- an object that fails (broken MJCF, missing texture, too large for the clip range) is
  recorded with its reason in ``report.json`` and the run goes on;
- a worker process that dies (killed, out of memory) is replaced; the objects it may have
  been rendering are retried once, then recorded as failed;
- a full or read-only disk stops the run with a clear error; finished objects are kept and
  rerunning the same command resumes;
- the manifest and the split are rebuilt from the complete objects at the end of every run,
  so they depend only on the objects, the options and the seed.
"""

from __future__ import annotations

import errno
import fcntl
import multiprocessing
import os
import shutil
import sys
import time
from collections import Counter
from collections.abc import Callable, Generator, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path

from masslift.assets.object_asset import ASSET_JSON, ObjectAsset
from masslift.core.executor import check_executor, ray_runtime
from masslift.datagen.generate import (
    DatagenConfig,
    RendererPool,
    is_complete,
    render_object,
    warm_up,
)
from masslift.datagen.index import OBJECTS_DIR, build_index
from masslift.fileio import atomic_write_json, read_json

DATASET_JSON = "dataset.json"
REPORT_JSON = "report.json"
LOCK_FILE = ".lock"
# Errors that will hit every later object too: stop instead of failing them one by one.
FATAL_ERRNOS = {errno.ENOSPC, errno.EROFS, errno.EDQUOT, errno.EACCES, errno.EPERM}
RASTERISER_THREADS = "0"  # workers' LP_NUM_THREADS unless the environment sets it
WORKER_DIED = "the worker process died while rendering it (killed, or crashed e.g. out of memory)"


@dataclass(frozen=True)
class RunOptions:
    """Scheduling options: they never change the bytes of the dataset."""

    workers: int | None = None  # None: all cores
    executor: str = "local"
    ray_address: str | None = None
    progress: bool = True
    in_process: bool | None = None  # None: render in this process iff workers == 1
    crash_retries: int = 1

    def __post_init__(self) -> None:
        check_executor(self.executor, self.ray_address)
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")

    @property
    def n_workers(self) -> int:
        # The CPUs this process may run on (a container's or taskset's share), not the host's.
        return self.workers or len(os.sched_getaffinity(0)) or 1


@dataclass(frozen=True)
class ObjectResult:
    """What one object's job did; ``error`` is None on success."""

    object_id: str
    folder: str
    n_views: int = 0
    error: str | None = None
    errno: int | None = None  # set for OS errors (disk full, read-only), which stop a run
    total_s: float = 0.0  # the worker's time on this object (views/s per process)


# ---- the worker side -------------------------------------------------------------------------

_POOL = RendererPool()  # this process's renderer, kept from one object to the next


def _init_worker(config: DatagenConfig) -> None:
    # Mesa's software rasteriser starts one thread per core in every process; with one worker
    # per core that oversubscribes the CPU, so workers rasterise in their own thread.
    os.environ.setdefault("LP_NUM_THREADS", RASTERISER_THREADS)
    warm_up(_POOL, config)


def render_job(asset: ObjectAsset, out_root: str, config: DatagenConfig) -> ObjectResult:
    """Render one object; never raises for a bad object (the error is in the result)."""
    t0 = time.perf_counter()
    try:
        n_views = render_object(asset, Path(out_root) / OBJECTS_DIR / asset.id, config, _POOL)
    except Exception as e:  # one bad object is recorded, never stops the run
        _POOL.close()  # start the next object with a fresh GL context, whatever broke
        code = e.errno if isinstance(e, OSError) else None
        error = f"{type(e).__name__}: {e}"
        return ObjectResult(asset.id, str(asset.folder), error=error, errno=code)
    return ObjectResult(asset.id, str(asset.folder), n_views, total_s=time.perf_counter() - t0)


def render_chunk(assets: list[ObjectAsset], out_root: str, config: DatagenConfig) -> list:
    """Several objects in one Ray task, sharing one GL context."""
    _init_worker(config)
    return [render_job(asset, out_root, config) for asset in assets]


# ---- the driver side -------------------------------------------------------------------------


def discover_objects(objects_dir: Path) -> tuple[list[ObjectAsset], list[dict]]:
    """The objects ``<id>/object.json`` under ``objects_dir``, and failures for unreadable ones."""
    if not objects_dir.is_dir():
        raise FileNotFoundError(f"{objects_dir}: object library folder not found")
    assets: list[ObjectAsset] = []
    failures: list[dict] = []
    seen: dict[str, Path] = {}
    # Hidden folders are left out: scratch directories of unfinished writes.
    for path in sorted(objects_dir.glob(f"[!.]*/{ASSET_JSON}")):
        folder = path.parent
        try:
            asset = ObjectAsset.load(folder)
        except (OSError, ValueError) as e:
            failures.append({"object_id": folder.name, "folder": str(folder), "error": str(e)})
            continue
        if asset.id in seen:
            error = f"duplicate object id {asset.id!r} (also in {seen[asset.id]})"
            failures.append({"object_id": asset.id, "folder": str(folder), "error": error})
            continue
        seen[asset.id] = folder
        assets.append(asset)
    if not assets and not failures:
        raise FileNotFoundError(f"{objects_dir}: no objects (expected <id>/{ASSET_JSON})")
    return assets, failures


@contextmanager
def locked_output(out_dir: Path, config: DatagenConfig) -> Iterator[None]:
    """Hold the lock on ``out_dir`` (created if need be) and record the options in its
    dataset.json, refusing a dataset that was made with other options."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        lock = open(out_dir / LOCK_FILE, "a+b")
    except OSError as e:
        raise RuntimeError(f"{out_dir}: cannot write the dataset here ({e.strerror})") from None
    with lock:  # closing the file releases the lock
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise RuntimeError(f"{out_dir}: another masslift datagen run is writing here") from None
        remove_scratch(out_dir)
        dataset_json, wanted = out_dir / DATASET_JSON, config.to_json_dict()
        if dataset_json.exists():
            existing = read_json(dataset_json)
            # test_fraction only changes the split, which every run rebuilds.
            existing["test_fraction"] = wanted["test_fraction"]
            diff = sorted(k for k in existing | wanted if existing.get(k) != wanted.get(k))
            if diff:
                raise ValueError(
                    f"{dataset_json}: this dataset was made with other options "
                    f"({', '.join(diff)}); use another --out folder or the same options"
                )
        try:
            atomic_write_json(dataset_json, wanted)
        except OSError as e:
            raise RuntimeError(f"{dataset_json}: cannot write ({e.strerror})") from None
        yield


def remove_scratch(out_dir: Path) -> None:
    """Drop the scratch folders of objects a killed run or worker was writing (never published);
    only while this run holds the lock and no worker of it is alive."""
    for stale in (out_dir / OBJECTS_DIR).glob(".*.tmp"):
        shutil.rmtree(stale, ignore_errors=True)


def _serial(
    assets: list[ObjectAsset], out_root: str, config: DatagenConfig, _options: RunOptions
) -> Generator[ObjectResult, None, None]:
    try:
        warm_up(_POOL, config)
        for asset in assets:
            yield render_job(asset, out_root, config)
    finally:
        _POOL.close()


def _local_pool(
    assets: list[ObjectAsset], out_root: str, config: DatagenConfig, options: RunOptions
) -> Generator[ObjectResult, None, None]:
    """Worker processes (spawned: a forked GL or thread state is unsafe) with crash recovery.

    When a worker dies, every job in flight fails with the pool and any of them may be the
    culprit. They become suspects and are rerun one at a time, so that an object that kills
    its worker again takes only itself down; it is recorded as failed after ``crash_retries``.
    """
    pending, suspects, crashes = list(assets), list[ObjectAsset](), Counter[str]()
    ctx = multiprocessing.get_context("spawn")
    while pending or suspects:
        pool = ProcessPoolExecutor(
            options.n_workers, ctx, initializer=_init_worker, initargs=(config,)
        )
        in_flight: dict[Future[ObjectResult], ObjectAsset] = {}
        broken = False
        try:
            while (pending or suspects or in_flight) and not broken:
                # Few jobs in flight, since all of them become suspects when a worker dies.
                queue, limit = (suspects, 1) if suspects else (pending, 2 * options.n_workers)
                while queue and len(in_flight) < limit:
                    asset = queue.pop(0)
                    in_flight[pool.submit(render_job, asset, out_root, config)] = asset
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                for future in done:
                    if isinstance(future.exception(), BrokenProcessPool):
                        broken = True  # the job stays in flight; handled below
                        continue
                    del in_flight[future]
                    yield future.result()
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        if broken:
            print("masslift datagen: a worker process died; restarting them", file=sys.stderr)
            for asset in in_flight.values():
                crashes[asset.id] += 1
                if crashes[asset.id] <= options.crash_retries:
                    suspects.append(asset)
                else:
                    yield ObjectResult(asset.id, str(asset.folder), error=WORKER_DIED)


def _ray(
    assets: list[ObjectAsset], out_root: str, config: DatagenConfig, options: RunOptions
) -> Generator[ObjectResult, None, None]:
    """Ray tasks of a few objects each (one GL context per task); on a cluster every node needs
    masslift installed and the object and output folders at the same paths (shared storage)."""
    if not assets:
        return  # no Ray start for a run with nothing left to render
    with ray_runtime(options.n_workers, options.ray_address) as ray:
        # A few tasks per CPU, so that objects of uneven cost still keep every CPU busy.
        n_tasks = max(1, min(len(assets), 4 * int(ray.cluster_resources().get("CPU", 1))))
        chunks = [assets[i::n_tasks] for i in range(n_tasks)]
        task = ray.remote(num_cpus=1, max_retries=options.crash_retries)(render_chunk)
        by_ref = {task.remote(chunk, out_root, config): chunk for chunk in chunks}
        refs = list(by_ref)
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            try:
                yield from ray.get(ready[0])
            except ray.exceptions.RayError as e:
                error = f"Ray task failed: {str(e).strip().splitlines()[0][:300]}"
                for asset in by_ref[ready[0]]:
                    yield ObjectResult(asset.id, str(asset.folder), error=error)


def _executor(options: RunOptions) -> Callable[..., Generator[ObjectResult, None, None]]:
    if options.executor == "ray":
        return _ray
    in_process = options.in_process if options.in_process is not None else options.n_workers == 1
    return _serial if in_process else _local_pool


def generate_dataset(
    objects_dir: str | Path,
    out_dir: str | Path,
    config: DatagenConfig | None = None,
    options: RunOptions | None = None,
) -> dict:
    """Render every object of ``objects_dir`` into ``out_dir``; returns (and writes) the report."""
    from tqdm import tqdm

    config = config or DatagenConfig()
    options = options or RunOptions()
    objects_dir, out_dir = Path(objects_dir), Path(out_dir)
    t0 = time.perf_counter()
    assets, failures = discover_objects(objects_dir)
    n_total = len(assets) + len(failures)
    with locked_output(out_dir, config):
        todo = [a for a in assets if not is_complete(out_dir / OBJECTS_DIR / a.id, a, config)]
        done, fatal = [], None
        results = _executor(options)(todo, str(out_dir), config, options)
        bar = tqdm(total=len(todo), unit="obj", disable=not options.progress, desc="datagen")
        with closing(results), bar:  # closing the results stops the workers
            for result in results:
                bar.update(1)
                if result.error is None:
                    done.append(result)
                    continue
                failures.append({k: getattr(result, k) for k in ("object_id", "folder", "error")})
                bar.set_postfix(failed=len(failures))
                if result.errno in FATAL_ERRNOS:
                    fatal = result
                    break
        remove_scratch(out_dir)  # a worker killed mid-object leaves its scratch folder
        n_finished = len(assets) - len(todo) + len(done)
        if fatal is not None:
            raise RuntimeError(
                f"{out_dir}: {fatal.error} (while writing {fatal.object_id}); the {n_finished} "
                "finished objects are kept; fix the disk and rerun the same command to resume"
            )
        try:
            index = build_index(out_dir, config)
        except OSError as e:
            raise RuntimeError(
                f"{out_dir}: cannot write the manifest and split ({e.strerror}); the finished "
                "objects are kept; fix the disk and rerun the same command"
            ) from None
        wall_s = time.perf_counter() - t0
        views = sum(r.n_views for r in done)
        report = {
            "objects_dir": str(objects_dir),
            "out_dir": str(out_dir),
            "executor": options.executor,
            "workers": options.n_workers,
            "objects_total": n_total,
            "objects_done": len(done),
            "objects_skipped": len(assets) - len(todo),
            "objects_failed": len(failures),
            "failures": sorted(failures, key=lambda f: f["object_id"]),
            "views_written": views,
            "wall_s": wall_s,
            "views_per_s": views / wall_s if wall_s > 0 else 0.0,
            "worker_s": sum(r.total_s for r in done),
            "dataset_objects": index["objects"],
            "dataset_views": index["views"],
            "split": {"train": index["train"], "test": index["test"]},
        }
        try:
            atomic_write_json(out_dir / REPORT_JSON, report)
        except OSError as e:  # the dataset itself is complete; only the run report is lost
            print(f"masslift datagen: cannot write {out_dir / REPORT_JSON} ({e})", file=sys.stderr)
        return report
