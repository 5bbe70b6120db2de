import csv
import os
import signal
from dataclasses import dataclass
from pathlib import Path

import pytest
import trimesh

import masslift.assets.procedural as procedural
from masslift.assets import build as build_mod
from masslift.assets.build import (
    INDEX,
    LIBRARY,
    REPORT,
    SIDECAR,
    BuildConfig,
    ImportJob,
    ProceduralJob,
    build_library,
)
from masslift.assets.folder_import import scan_folder
from masslift.assets.object_asset import load_library
from masslift.assets.primitives import write_primitive
from masslift.fileio import read_json


def _files(root: Path) -> dict[str, tuple[int, bytes]]:
    """relative path -> (mtime_ns, bytes) of everything under root but the report."""
    return {
        str(p.relative_to(root)): (p.stat().st_mtime_ns, p.read_bytes())
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != REPORT
    }


def _serial(out, **kw):
    return BuildConfig(out, workers=1, progress=False, **kw)


def _refuse(*args, **kwargs):
    raise AssertionError("a builder was called for an object that should be reused")


def test_rebuild_with_same_arguments_does_no_work(tmp_path, monkeypatch):
    jobs = [ProceduralJob(i, seed=7) for i in range(4)]
    first = build_library(jobs, _serial(tmp_path / "lib"))
    assert (first["built"], first["reused"], first["failed"]) == (4, 0, 0)
    before = _files(tmp_path / "lib")
    monkeypatch.setattr(procedural, "build_procedural", _refuse)
    second = build_library(jobs, _serial(tmp_path / "lib"))
    assert (second["built"], second["reused"], second["failed"]) == (0, 4, 0)
    assert _files(tmp_path / "lib") == before  # not one file rewritten, not even the listings
    assert [r["id"] for r in second["items"]] == [r["id"] for r in first["items"]]


def test_interrupted_or_edited_objects_are_rebuilt_alone(tmp_path):
    jobs = [ProceduralJob(i, seed=3) for i in range(4)]
    first = build_library(jobs, _serial(tmp_path / "lib"))
    ids = [r["id"] for r in first["items"]]
    lib = tmp_path / "lib"
    # An interruption after the folder landed but before its sidecar was written ...
    (lib / ids[0] / SIDECAR).unlink()
    # ... a hand-edited object, and a scratch folder left by a killed writer.
    (lib / ids[1] / "object.xml").write_text("<mujoco/>")
    (lib / f".{ids[2]}.abc.tmp").mkdir()
    # A file another tool added to a finished object does not make it stale.
    (lib / ids[3] / "notes.txt").write_text("seen by a human")
    again = build_library(jobs, _serial(lib))
    assert (again["built"], again["reused"]) == (2, 2)
    assert {r["id"] for r in again["items"] if r["status"] == "built"} == {ids[0], ids[1]}
    assert len(load_library(lib)) == 4
    assert (lib / ids[3] / "notes.txt").is_file()


def test_other_arguments_build_other_objects(tmp_path):
    build_library([ProceduralJob(0, seed=1)], _serial(tmp_path / "lib"))
    report = build_library([ProceduralJob(0, seed=2)], _serial(tmp_path / "lib"))
    assert report["built"] == 1 and report["reused"] == 0


def test_listing_report_and_category_table(tmp_path):
    jobs = [ProceduralJob(i, seed=5) for i in range(3)]
    report = build_library(jobs, _serial(tmp_path / "lib"), {"source": "procedural"})
    lib = tmp_path / "lib"
    with open(lib / INDEX, newline="") as f:
        rows = list(csv.DictReader(f))
    assets = {a.id: a for a in load_library(lib)}
    assert sorted(r["id"] for r in rows) == sorted(assets)
    for r in rows:
        a = assets[r["id"]]
        assert float(r["mass_kg"]) == pytest.approx(a.mass_kg, rel=1e-5)
        assert float(r["dim_z_m"]) == pytest.approx(a.dims_m[2], abs=1e-6)
        assert r["category"] == a.category
    library = read_json(lib / LIBRARY)
    assert library["count"] == 3
    assert read_json(lib / REPORT)["built"] == 3
    for cat, row in report["categories"].items():
        masses = sorted(a.mass_kg for a in assets.values() if a.category == cat)
        assert row["count"] == len(masses)
        assert row["mass_kg"][0] == masses[0] and row["mass_kg"][2] == masses[-1]


@pytest.fixture
def csv_with_a_bad_mesh(tmp_path):
    trimesh.creation.box(extents=(0.05, 0.05, 0.05)).export(tmp_path / "cube.stl")
    trimesh.creation.box(extents=(0.04, 0.06, 0.02)).export(tmp_path / "slab.ply")
    (tmp_path / "broken.obj").write_text("mtllib missing.mtl\nv 0 0 0\n")
    path = tmp_path / "objects.csv"
    path.write_text(
        "name,mesh,mass_kg\ncube,cube.stl,0.1\nbroken,broken.obj,0.1\nslab,slab.ply,0.05\n"
    )
    return path


def test_a_bad_object_is_recorded_and_the_batch_goes_on(csv_with_a_bad_mesh, tmp_path, monkeypatch):
    items, scan = scan_folder(csv_with_a_bad_mesh)
    jobs = [ImportJob(i) for i in items]
    report = build_library(jobs, _serial(tmp_path / "lib"), scan)
    assert (report["built"], report["failed"]) == (2, 1)
    (failure,) = report["failed_items"]
    assert failure["job"] == "broken" and "missing.mtl" in failure["reason"]
    assert sorted(a.id for a in load_library(tmp_path / "lib")) == ["cube", "slab"]
    # A bad-input failure is reported again without being redone.
    monkeypatch.setattr(build_mod, "import_object", _refuse)
    again = build_library(jobs, _serial(tmp_path / "lib"), scan)
    assert (again["built"], again["reused"], again["failed"]) == (0, 2, 1)
    assert again["failed_items"][0]["reason"] == failure["reason"]
    # Fixing the input changes the job key, so it is built.
    monkeypatch.undo()
    (tmp_path / "broken.stl").write_bytes((tmp_path / "cube.stl").read_bytes())
    csv_with_a_bad_mesh.write_text(
        "name,mesh,mass_kg\ncube,cube.stl,0.1\nbroken,broken.stl,0.1\nslab,slab.ply,0.05\n"
    )
    items, scan = scan_folder(csv_with_a_bad_mesh)
    fixed = build_library([ImportJob(i) for i in items], _serial(tmp_path / "lib"), scan)
    assert (fixed["built"], fixed["reused"], fixed["failed"]) == (1, 2, 0)


@dataclass(frozen=True)
class CubeJob:
    """Test job: a primitive cube (fast, no CoACD)."""

    name: str
    size_m: float = 0.05

    @property
    def label(self):
        return self.name

    def key_payload(self):
        return {"kind": "test-cube", "name": self.name, "size_m": self.size_m}

    def run(self, out_root, settings):
        s = self.size_m
        return write_primitive(out_root / self.name, "box", (s, s, s), 500.0)


@dataclass(frozen=True)
class CrashJob(CubeJob):
    """Test job whose worker process dies the way a native crash or an OOM kill does."""

    def run(self, out_root, settings):
        os.kill(os.getpid(), signal.SIGKILL)


@dataclass(frozen=True)
class BuggyJob(CubeJob):
    def run(self, out_root, settings):
        return {}["no such key"]


def test_a_killed_worker_is_recorded_and_the_others_finish(tmp_path):
    jobs = [CubeJob(f"cube{i}") for i in range(5)]
    jobs.insert(2, CrashJob("crasher"))
    # fork: the children must find this test module's job classes (importlib test imports).
    config = BuildConfig(tmp_path / "lib", workers=2, progress=False, start_method="fork")
    report = build_library(jobs, config)
    assert (report["built"], report["failed"]) == (5, 1)
    (failure,) = report["failed_items"]
    assert failure["job"] == "crasher" and "worker process died" in failure["reason"]
    assert [r["job"] for r in report["items"]] == [j.name for j in jobs]  # job order kept


def test_unexpected_exception_keeps_traceback_and_is_retried(tmp_path):
    jobs = [CubeJob("ok"), BuggyJob("buggy")]
    report = build_library(jobs, _serial(tmp_path / "lib"))
    (failure,) = report["failed_items"]
    assert failure["reason"].startswith("KeyError") and "Traceback" in failure["traceback"]
    again = build_library(jobs, _serial(tmp_path / "lib"))
    assert not again["items"][1].get("from_previous_run")  # a bug is not a bad input: retried


def test_parallel_build_gives_the_same_bytes_as_serial(tmp_path):
    jobs = [ProceduralJob(i, seed=11) for i in range(4)]
    build_library(jobs, _serial(tmp_path / "serial"))
    build_library(jobs, BuildConfig(tmp_path / "parallel", workers=2, progress=False))
    serial = {k: v[1] for k, v in _files(tmp_path / "serial").items()}
    parallel = {k: v[1] for k, v in _files(tmp_path / "parallel").items()}
    assert serial == parallel and len(serial) > 4 * 4


def test_config_is_validated(tmp_path):
    with pytest.raises(ValueError, match="workers"):
        BuildConfig(tmp_path, workers=-1)
    with pytest.raises(ValueError, match="start_method"):
        BuildConfig(tmp_path, start_method="thread")


def test_cli_builds_the_hard_preset_and_rejects_an_unknown_one(tmp_path, capsys):
    from masslift.cli import main

    out = tmp_path / "hard"
    rc = main(["assets", "build", "--source", "procedural", "--preset", "hard", "--count", "3",
               "--out", str(out), "--workers", "1", "--no-progress"])  # fmt: skip
    assert rc == 0
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == [
        "hard_0_00000_knife", "hard_0_00001_tool", "hard_0_00002_plate",
    ]  # fmt: skip
    rc = main(["assets", "build", "--source", "procedural", "--preset", "easy", "--count", "1",
               "--out", str(tmp_path / "x"), "--no-progress"])  # fmt: skip
    assert rc == 2 and "--preset 'easy'" in capsys.readouterr().err


_BUILD_AND_HASH = """
import sys
from pathlib import Path
from masslift.assets.build import BuildConfig, ProceduralJob, build_library
from masslift.benchmarks.protocol import library_sha256
out = Path(sys.argv[1])
build_library([ProceduralJob(i, 0, None, "household") for i in (0, 1, 98)],
              BuildConfig(out, workers=1, progress=False))
print(library_sha256(out))
"""


@pytest.mark.slow
def test_library_bytes_do_not_depend_on_the_blas_kernel(tmp_path):
    # Object 98 is a two-part knife: its inertia sums parallel-axis terms, which a BLAS dot
    # computed to kernel-dependent last bits before the writer rounded them.
    import subprocess
    import sys

    hashes = {}
    for kernel in ("Haswell", "SkylakeX", None):
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        env |= {"OPENBLAS_CORETYPE": kernel} if kernel else {}
        out = tmp_path / str(kernel)
        done = subprocess.run([sys.executable, "-c", _BUILD_AND_HASH, str(out)], env=env,
                              capture_output=True, text=True, check=True, timeout=300)  # fmt: skip
        hashes[kernel] = done.stdout.split()[-1]
    knife = read_json(tmp_path / "None" / "household_0_00098_knife" / "object.json")
    assert len(knife["parts"]) == 2
    assert len(set(hashes.values())) == 1, hashes
