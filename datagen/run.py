"""Render a whole object library into a dataset: in process, in local worker processes, or on Ray.

Guarantees (see also generate.py):
- resumable: objects whose folder is complete (matching fingerprint and file hashes) are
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
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from masslift.assets.object_asset import ASSET_JSON, ObjectAsset
from masslift.datagen.generate import (
    DatagenConfig,
    ObjectResult,
    RendererPool,
    is_complete,
    object_fingerprint,
    render_object,
    warm_up,
)
from masslift.datagen.index import OBJECTS_DIR, build_index
from masslift.fileio import atomic_write_json, read_json

EXECUTORS = ("local", "ray")
DATASET_JSON = "dataset.json"
REPORT_JSON = "report.json"
LOCK_FILE = ".lock"
# Errors that will hit every later object too: stop instead of failing them one by one.
FATAL_ERRNOS = {errno.ENOSPC, errno.EROFS, errno.EDQUOT, errno.EACCES, errno.EPERM}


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
        if self.executor not in EXECUTORS:
            raise ValueError(f"executor {self.executor!r} not in {EXECUTORS}")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.ray_address is not None and self.executor != "ray":
            raise ValueError("--ray-address needs --executor ray")

    @property
    def n_workers(self) -> int:
        # The CPUs this process may run on (a container's or taskset's share), not the host's.
        return self.workers or len(os.sched_getaffinity(0)) or 1


@dataclass(frozen=True)
class _Job:
    object_id: str
    folder: str  # the object's source folder
    asset_sha256: str | None = None  # its digest, once the driver has checked for a finished one


# ---- the worker side -------------------------------------------------------------------------

_POOL = RendererPool()
RASTERISER_THREADS = "0"  # workers' LP_NUM_THREADS unless the environment sets it (see below)


def _init_worker(config_json: dict) -> None:
    # Mesa's software rasteriser starts one thread per core in every process; with one worker
    # per core that oversubscribes the CPU. 0 rasterises in the worker's own thread: one
    # worker rendered 15% faster than with one rasteriser thread (no hand-off between
    # threads per draw), and two workers on two cores as fast.
    os.environ.setdefault("LP_NUM_THREADS", RASTERISER_THREADS)
    _warm_up(config_json)


def _warm_up(config_json: dict) -> None:
    """Before the first object: the GL context and the shaders, so that start-up is not
    counted in that object's time."""
    # Best effort: if rendering cannot work here, every object records why (a broken
    # initializer would instead look like dead workers).
    try:
        warm_up(_POOL, DatagenConfig.from_json_dict(config_json))
    except Exception:
        _POOL.close()


def render_job(
    folder: str, out_root: str, config_json: dict, asset_sha256: str | None = None
) -> dict:
    """Render one object; never raises for a bad object (the error is in the result)."""
    t0 = time.perf_counter()
    config = DatagenConfig.from_json_dict(config_json)
    object_id = Path(folder).name
    try:
        asset = ObjectAsset.load(folder)
        object_id = asset.id
        out_folder = Path(out_root) / OBJECTS_DIR / asset.id
        result = render_object(asset, out_folder, config, _POOL, asset_sha256)
        # The worker's whole time on the job: what the benchmark divides by.
        result = replace(result, total_s=time.perf_counter() - t0)
    except Exception as e:  # one bad object is recorded, never stops the run
        _POOL.close()  # start the next object with a fresh GL context, whatever broke
        result = ObjectResult(
            object_id=object_id,
            folder=folder,
            error=f"{type(e).__name__}: {e}",
            errno=e.errno if isinstance(e, OSError) else None,
        )
    return asdict(result)


def render_chunk(
    jobs: list[tuple[str, str | None]], out_root: str, config_json: dict
) -> list[dict]:
    """Several objects (folder, asset digest) in one task (Ray), sharing one GL context."""
    _init_worker(config_json)
    return [render_job(folder, out_root, config_json, digest) for folder, digest in jobs]


# ---- the driver side -------------------------------------------------------------------------


def discover_objects(objects_dir: Path) -> tuple[list[_Job], list[dict]]:
    """Jobs for every ``<id>/object.json`` under ``objects_dir``, and unreadable ones."""
    if not objects_dir.is_dir():
        raise FileNotFoundError(f"{objects_dir}: object library folder not found")
    jobs, failures, seen = [], [], {}
    for path in sorted(objects_dir.glob(f"*/{ASSET_JSON}")):
        folder = path.parent
        if folder.name.startswith("."):
            continue  # a scratch directory of an unfinished write
        try:
            asset = ObjectAsset.load(folder)
        except (OSError, ValueError) as e:
            failures.append({"object_id": folder.name, "folder": str(folder), "error": str(e)})
            continue
        if asset.id in seen:
            failures.append(
                {
                    "object_id": asset.id,
                    "folder": str(folder),
                    "error": f"duplicate object id {asset.id!r} (also in {seen[asset.id]})",
                }
            )
            continue
        seen[asset.id] = folder
        jobs.append(_Job(asset.id, str(folder)))
    if not jobs and not failures:
        raise FileNotFoundError(f"{objects_dir}: no objects (expected <id>/{ASSET_JSON})")
    return jobs, failures


def prepare_output(out_dir: Path, config: DatagenConfig):
    """Create and lock ``out_dir``, check it is writable, refuse to mix options in one dataset.

    Returns the open lock file: closing it (or the process ending) releases the lock.
    """
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".write_probe.{os.getpid()}"
        probe.write_bytes(b"ok")
        probe.unlink()
        lock = open(out_dir / LOCK_FILE, "a+b")  # held for the whole run
    except OSError as e:
        raise RuntimeError(f"{out_dir}: cannot write the dataset here ({e.strerror})") from None
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise RuntimeError(f"{out_dir}: another masslift datagen run is writing here") from None
        remove_scratch(out_dir)
        _check_same_options(out_dir / DATASET_JSON, config)
    except BaseException:
        lock.close()
        raise
    return lock


def _check_same_options(dataset_json: Path, config: DatagenConfig) -> None:
    wanted = config.to_json_dict()
    if dataset_json.exists():
        existing = read_json(dataset_json)
        diff = sorted(
            k
            for k in set(existing) | set(wanted)
            if k != "test_fraction" and existing.get(k) != wanted.get(k)
        )
        if diff:
            raise ValueError(
                f"{dataset_json}: this dataset was made with other options ({', '.join(diff)}); "
                "use another --out folder or the same options"
            )
    try:
        atomic_write_json(dataset_json, wanted)
    except OSError as e:
        raise RuntimeError(f"{dataset_json}: cannot write ({e.strerror})") from None


def remove_scratch(out_dir: Path) -> None:
    """Drop scratch folders of objects a killed run or worker was writing (never published).

    Only called while this run holds the lock and no worker of it is alive.
    """
    for stale in (out_dir / OBJECTS_DIR).glob(".*.tmp"):
        shutil.rmtree(stale, ignore_errors=True)


def _serial(jobs: list[_Job], out: str, cfg: dict, _options: RunOptions) -> Iterator[dict]:
    try:
        _warm_up(cfg)
        for job in jobs:
            yield render_job(job.folder, out, cfg, job.asset_sha256)
    finally:
        _POOL.close()


def _local_pool(jobs: list[_Job], out: str, cfg: dict, options: RunOptions) -> Iterator[dict]:
    """Worker processes (spawned: a forked GL or thread state is unsafe) with crash recovery.

    When a worker dies, every job in flight fails with the pool and any of them may be the
    culprit. They become suspects and are rerun one at a time, so that an object that kills
    its worker again takes only itself down; it is recorded as failed after ``crash_retries``.
    """
    pending = list(jobs)
    suspects: list[_Job] = []
    crashes: dict[str, int] = {}
    ctx = multiprocessing.get_context("spawn")
    while pending or suspects:
        pool = ProcessPoolExecutor(
            options.n_workers, ctx, initializer=_init_worker, initargs=(cfg,)
        )
        in_flight = {}
        broken = False
        try:
            while (pending or suspects or in_flight) and not broken:
                # A short queue: few jobs are lost with a dead worker, none wait idle.
                queue, limit = (suspects, 1) if suspects else (pending, 2 * options.n_workers)
                while queue and len(in_flight) < limit:
                    job = queue.pop(0)
                    in_flight[pool.submit(render_job, job.folder, out, cfg, job.asset_sha256)] = job
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                for future in done:
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        broken = True  # the job stays in flight; handled below
                        continue
                    del in_flight[future]
                    yield result
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        if broken:
            print(
                "masslift datagen: a worker process died; restarting the workers", file=sys.stderr
            )
            for job in in_flight.values():
                crashes[job.object_id] = crashes.get(job.object_id, 0) + 1
                if crashes[job.object_id] > options.crash_retries:
                    yield asdict(
                        ObjectResult(
                            job.object_id,
                            job.folder,
                            error="the worker process died while rendering it "
                            "(killed, or crashed e.g. out of memory)",
                        )
                    )
                else:
                    suspects.append(job)


def _ray(jobs: list[_Job], out: str, cfg: dict, options: RunOptions) -> Iterator[dict]:
    """Ray tasks of a few objects each (one GL context per task); on a cluster every node needs
    masslift installed and the object and output folders at the same paths (shared storage)."""
    if not jobs:
        return
    try:
        import ray
    except ImportError:
        raise RuntimeError("--executor ray needs Ray: pip install 'masslift[ray]'") from None
    started = not ray.is_initialized()
    if started:
        if options.ray_address:
            ray.init(address=options.ray_address, log_to_driver=False)
        else:
            _start_local_ray(ray, options.n_workers)
    try:
        cpus = options.n_workers if started and not options.ray_address else None
        if cpus is None:
            cpus = int(ray.cluster_resources().get("CPU", 1))
        n_tasks = max(1, min(len(jobs), 4 * cpus))
        chunks = [jobs[i::n_tasks] for i in range(n_tasks)]  # n_tasks <= len(jobs): none empty
        task = ray.remote(num_cpus=1, max_retries=options.crash_retries)(render_chunk)
        by_ref = {
            task.remote([(j.folder, j.asset_sha256) for j in chunk], out, cfg): chunk
            for chunk in chunks
        }
        refs = list(by_ref)
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            try:
                yield from ray.get(ready[0])
            except ray.exceptions.RayError as e:
                reason = str(e).strip().splitlines()[0][:300]
                for job in by_ref[ready[0]]:
                    yield asdict(
                        ObjectResult(job.object_id, job.folder, error=f"Ray task failed: {reason}")
                    )
    finally:
        if started:
            ray.shutdown()


LOCAL_RAY_STARTS = 3


def _start_local_ray(ray, num_cpus: int) -> None:
    """Start a local Ray node, trying again after a failed start.

    On a loaded machine a fresh node's processes can miss Ray's start-up deadlines (the raylet's
    registration, a node-info RPC to the GCS); a second start then usually succeeds. Nothing has
    been rendered yet, so a retry repeats no work.
    """
    for attempt in range(1, LOCAL_RAY_STARTS + 1):
        try:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
            return
        except Exception as e:  # Ray raises bare Exception, RuntimeError or RpcError here
            ray.shutdown()
            if attempt == LOCAL_RAY_STARTS:
                raise RuntimeError(
                    f"could not start a local Ray node in {LOCAL_RAY_STARTS} tries: {e}"
                ) from e
            print(f"Ray failed to start ({e}); trying again", file=sys.stderr)


def _executor(options: RunOptions) -> Callable[..., Iterator[dict]]:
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
    config = config or DatagenConfig()
    options = options or RunOptions()
    objects_dir, out_dir = Path(objects_dir), Path(out_dir)
    t0 = time.perf_counter()
    jobs, failures = discover_objects(objects_dir)
    n_unreadable = len(failures)
    lock = prepare_output(out_dir, config)
    try:
        todo, skipped = [], 0
        for job in jobs:
            expected = object_fingerprint(ObjectAsset.load(job.folder), config)
            if is_complete(out_dir / OBJECTS_DIR / job.object_id, expected):
                skipped += 1
            else:
                todo.append(replace(job, asset_sha256=expected["asset_sha256"]))
        stats = _run_jobs(todo, out_dir, config, options, failures, t0)
        remove_scratch(out_dir)  # a worker killed mid-object leaves its scratch folder
        if stats["fatal"] is not None:
            fatal = stats["fatal"]
            raise RuntimeError(
                f"{out_dir}: {fatal['error']} (while writing {fatal['object_id']}); the "
                f"{skipped + stats['done']} finished objects are kept; fix the disk and rerun "
                "the same command to resume"
            )
        try:
            index = build_index(out_dir, config)
        except OSError as e:
            raise RuntimeError(
                f"{out_dir}: cannot write the manifest and split ({e.strerror}); the finished "
                "objects are kept; fix the disk and rerun the same command"
            ) from None
        wall_s = time.perf_counter() - t0
        report = {
            "objects_dir": str(objects_dir),
            "out_dir": str(out_dir),
            "executor": options.executor,
            "workers": options.n_workers,
            "objects_total": len(jobs) + n_unreadable,
            "objects_done": stats["done"],
            "objects_skipped": skipped,
            "objects_failed": len(failures),
            "failures": sorted(failures, key=lambda f: f["object_id"]),
            "views_written": stats["views"],
            "wall_s": wall_s,
            "views_per_s": stats["views"] / wall_s if wall_s > 0 else 0.0,
            "worker_s": stats["worker_s"],
            "dataset_objects": index["objects"],
            "dataset_views": index["views"],
            "split": {"train": index["train"], "test": index["test"]},
        }
        try:
            atomic_write_json(out_dir / REPORT_JSON, report)
        except OSError as e:  # the dataset itself is complete; only the run report is lost
            print(f"masslift datagen: cannot write {out_dir / REPORT_JSON} ({e})", file=sys.stderr)
        return report
    finally:
        lock.close()


def _run_jobs(
    todo: list[_Job],
    out_dir: Path,
    config: DatagenConfig,
    options: RunOptions,
    failures: list[dict],
    t0: float,
) -> dict:
    """Run the jobs with the chosen executor, appending failures; stops at a fatal OS error."""
    from tqdm import tqdm

    stats = {"done": 0, "views": 0, "worker_s": 0.0, "fatal": None}
    results = _executor(options)(todo, str(out_dir), config.to_json_dict(), options)
    try:
        with tqdm(total=len(todo), unit="obj", disable=not options.progress, desc="datagen") as bar:
            for r in results:
                bar.update(1)
                if r["error"] is None:
                    stats["done"] += 1
                    stats["views"] += r["n_views"]
                    stats["worker_s"] += r["total_s"]
                else:
                    failures.append({k: r[k] for k in ("object_id", "folder", "error")})
                    if r["errno"] in FATAL_ERRNOS:
                        stats["fatal"] = r
                        break
                elapsed = max(time.perf_counter() - t0, 1e-9)
                bar.set_postfix(views_per_s=f"{stats['views'] / elapsed:.1f}", failed=len(failures))
    finally:
        results.close()  # stops the workers (the finished objects stay)
    return stats
