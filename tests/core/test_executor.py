"""run_tasks: the same results in process, in a local pool and on a local Ray node."""

from __future__ import annotations

import math

import pytest

import masslift.core.executor as executor
from masslift.core.executor import LOCAL_RAY_STARTS, ray_runtime, run_tasks

# math.sqrt: workers must import the function, and test modules are not importable there.
TASKS = [(float(x),) for x in range(7)]
EXPECTED = {i: math.sqrt(i) for i in range(7)}


def test_in_process_and_local_pool_give_the_same_results():
    assert dict(run_tasks(math.sqrt, TASKS)) == EXPECTED
    assert dict(run_tasks(math.sqrt, TASKS, workers=2)) == EXPECTED


def test_a_task_that_raises_propagates_and_bad_options_are_refused():
    with pytest.raises(ValueError, match="math domain error"):
        dict(run_tasks(math.sqrt, [(-1.0,)]))
    with pytest.raises(ValueError, match="executor 'dask' not in"):
        dict(run_tasks(math.sqrt, TASKS, executor="dask"))
    with pytest.raises(ValueError, match="--ray-address needs --executor ray"):
        dict(run_tasks(math.sqrt, TASKS, ray_address="auto"))


@pytest.mark.slow
def test_ray_gives_the_same_results():
    pytest.importorskip("ray")
    assert dict(run_tasks(math.sqrt, TASKS, executor="ray", workers=2)) == EXPECTED


class _FlakyRay:
    """Stands in for the ``ray`` module: ``init`` fails ``failures`` times, then works."""

    def __init__(self, failures: int):
        self.failures, self.inits, self.shutdowns = failures, 0, 0

    def is_initialized(self) -> bool:
        return False

    def init(self, **kwargs):
        self.inits += 1
        if self.inits <= self.failures:
            raise Exception("The current node timed out during startup.")  # as Ray raises it

    def shutdown(self):
        self.shutdowns += 1


def test_a_local_ray_node_that_fails_to_start_is_started_again(monkeypatch):
    flaky = _FlakyRay(failures=LOCAL_RAY_STARTS - 1)
    monkeypatch.setattr(executor, "import_ray", lambda: flaky)
    with ray_runtime(num_cpus=2):
        assert flaky.inits == LOCAL_RAY_STARTS and flaky.shutdowns == LOCAL_RAY_STARTS - 1
    assert flaky.shutdowns == LOCAL_RAY_STARTS  # the runtime it started is shut down
    broken = _FlakyRay(failures=LOCAL_RAY_STARTS)
    monkeypatch.setattr(executor, "import_ray", lambda: broken)
    with pytest.raises(RuntimeError, match=f"in {LOCAL_RAY_STARTS} tries: The current node"):
        with ray_runtime(num_cpus=2):
            pass
