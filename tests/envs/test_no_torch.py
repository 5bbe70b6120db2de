"""Making and resetting each registered env with the oracle prior imports neither torch nor
the estimator: the envs need only the torch-free masslift.core, and an estimator prior loads
torch when it is asked for. Each id runs in a fresh interpreter, since this test process (its
conftest among others) has imported torch already."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from masslift.envs.registration import ENV_IDS

_CHILD = """
import sys

import gymnasium

import masslift.envs  # noqa: F401  (registers the ids)

env = gymnasium.make(sys.argv[1], objects=sys.argv[2], prior="oracle")
env.reset(seed=0)
env.close()
heavy = sorted(m for m in sys.modules if m == "torch" or m.startswith("masslift.estimator"))
print("\\n".join(heavy))
"""


@pytest.fixture(scope="module")
def tiny_library(tmp_path_factory):
    """Folder with one light box (the env tests' shared library has ten objects)."""
    from masslift.assets.primitives import write_primitive

    root = tmp_path_factory.mktemp("no_torch_objects")
    write_primitive(root / "box", "box", (0.05, 0.07, 0.10), 100.0, friction=0.5)
    return root


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_make_and_reset_import_no_torch(env_id, tiny_library):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, env_id, str(tiny_library)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    imported = done.stdout.split()
    assert imported == [], f"{env_id}: make + reset imported {', '.join(imported[:10])}"
