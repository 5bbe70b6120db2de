"""Where independent tasks run: in this process, in local worker processes, or on Ray.

``run_tasks(fn, tasks, executor, workers)`` yields ``(index, fn(*tasks[index]))`` as tasks
finish. Worker processes are spawned, not forked: a forked child would inherit the parent's
OpenGL/EGL and torch thread state, which neither library supports. On Ray each task takes one
CPU; on a cluster every node needs masslift installed and the task's files at the same paths
(shared storage). ``fn`` must be importable (a module-level function or a partial of one).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from multiprocessing import get_context
from typing import Any

EXECUTORS = ("local", "ray")
LOCAL_RAY_STARTS = 3


def check_executor(executor: str, ray_address: str | None) -> None:
    """ValueError for an unknown executor, or a Ray address without the Ray executor."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor {executor!r} not in {EXECUTORS}")
    if ray_address is not None and executor != "ray":
        raise ValueError("--ray-address needs --executor ray")


def add_executor_args(p: argparse.ArgumentParser) -> None:
    """``--executor`` and ``--ray-address``: where the episodes run (masslift.core.executor)."""
    p.add_argument(
        "--executor", choices=("local", "ray"), default="local",
        help="local: --workers processes here; ray: Ray tasks (a local node, or --ray-address)",
    )  # fmt: skip
    p.add_argument("--ray-address", help="a Ray cluster to join (with --executor ray)")


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RuntimeError("--executor ray needs Ray: pip install 'masslift[ray]'") from None
    return ray


@contextmanager
def ray_runtime(num_cpus: int, address: str | None = None) -> Iterator[Any]:
    """Ray, initialised: connected to ``address``, or a local node of ``num_cpus`` CPUs (tried
    again after a failed start: on a loaded machine a fresh node can miss Ray's start-up
    deadlines). A Ray runtime this call started is shut down at the end."""
    ray = import_ray()
    started = not ray.is_initialized()
    if started and address:
        ray.init(address=address, log_to_driver=False)
    elif started:
        for attempt in range(1, LOCAL_RAY_STARTS + 1):
            try:
                ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
                break
            except Exception as e:  # Ray raises bare Exception, RuntimeError or RpcError here
                ray.shutdown()
                if attempt == LOCAL_RAY_STARTS:
                    raise RuntimeError(
                        f"could not start a local Ray node in {LOCAL_RAY_STARTS} tries: {e}"
                    ) from e
                print(f"Ray failed to start ({e}); trying again", file=sys.stderr)
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def _call(fn: Callable[..., Any], *args: Any) -> Any:
    # ray.remote takes Python functions only; this one runs any callable (a builtin, a partial).
    return fn(*args)


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    executor: str = "local",
    workers: int = 1,
    ray_address: str | None = None,
) -> Iterator[tuple[int, Any]]:
    """``(i, fn(*tasks[i]))`` for every task, in the order they finish. Locally with one worker
    (or one task) they run in this process; a task's exception propagates."""
    check_executor(executor, ray_address)
    if not tasks:
        return
    if executor == "ray":
        with ray_runtime(workers, ray_address) as ray:
            remote = ray.remote(num_cpus=1)(_call)
            index = {remote.remote(fn, *task): i for i, task in enumerate(tasks)}
            refs = list(index)
            while refs:
                ready, refs = ray.wait(refs, num_returns=1)
                yield index[ready[0]], ray.get(ready[0])
    elif workers == 1 or len(tasks) == 1:
        for i, task in enumerate(tasks):
            yield i, fn(*task)
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(fn, *task): i for i, task in enumerate(tasks)}
            for future in as_completed(futures):
                yield futures[future], future.result()
