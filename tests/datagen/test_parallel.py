"""Parallel runs, interrupted runs and Ray: all must give the bytes of one serial run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from masslift.datagen.generate import DatagenConfig
from masslift.datagen.reader import RGBDDataset
from masslift.datagen.run import RunOptions, generate_dataset

SHAPES = ("box", "cylinder", "sphere")


def varied_library(root: Path, n: int, factory) -> Path:
    specs = []
    for i in range(n):
        shape = SHAPES[i % 3]
        s = 1.0 + 0.15 * (i // 3)
        size = {"box": (0.1 * s, 0.06 * s, 0.15 * s), "cylinder": (0.03 * s, 0.12 * s)}.get(
            shape, (0.05 * s,)
        )
        specs.append((f"obj_{i:02d}", shape, size, 400.0 + 50.0 * i))
    return factory(root, specs)


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name not in ("report.json", ".lock")
    }


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "masslift.cli", "datagen", "--no-progress", *map(str, args)]


def _finished(out: Path) -> int:
    return len(list((out / "objects").glob("*/meta.json")))


def _wait_for(condition, proc, timeout_s=120.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"run ended early with rc {proc.returncode}: {proc.stderr.read()}")
        if time.monotonic() > deadline:
            pytest.fail("timed out waiting for the run")
        time.sleep(0.05)


@pytest.mark.slow
def test_twenty_procedural_objects_killed_midway_resume_to_the_same_bytes(tmp_path):
    from masslift.assets.procedural import build_procedural

    lib = tmp_path / "objects"
    for i in range(20):
        build_procedural(i, 0, lib)
    reference = tmp_path / "reference"
    report = generate_dataset(
        lib, reference, DatagenConfig(), RunOptions(workers=1, progress=False)
    )
    assert report["objects_done"] == 20 and report["views_written"] == 280, report["failures"]
    split = json.loads((reference / "split.json").read_text())
    assert (len(split["train"]), len(split["test"])) == (18, 2)
    assert not set(split["train"]) & set(split["test"])
    ds = RGBDDataset(reference, "all")
    assert len(ds) == 280 and ds.objects["category"].nunique() >= 10
    for i in range(0, 280, 23):
        item = ds[i]
        assert item["rgb"].shape == (480, 640, 3) and item["surface_points_m"].shape == (2048, 3)
        assert item["mask"].sum() > 100 and (item["depth_m"][~item["mask"]] == 0).all()

    out = tmp_path / "interrupted"
    proc = subprocess.Popen(
        cli("--objects", lib, "--out", out, "--workers", 2),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: the kill takes the workers too
    )
    try:
        _wait_for(lambda: _finished(out) >= 6, proc)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    done = _finished(out)
    assert 6 <= done < 20, "the run should have been killed midway"
    visible = [p for p in (out / "objects").iterdir() if not p.name.startswith(".")]
    assert all((p / "meta.json").exists() for p in visible)  # no half-written object visible
    rerun = subprocess.run(
        cli("--objects", lib, "--out", out, "--workers", 2), capture_output=True, text=True
    )
    assert rerun.returncode == 0, rerun.stderr
    resumed = json.loads((out / "report.json").read_text())
    assert resumed["objects_skipped"] == done and resumed["objects_done"] == 20 - done
    assert tree_bytes(out) == tree_bytes(reference)


@pytest.mark.slow
def test_a_killed_worker_is_replaced_and_the_run_finishes(tmp_path, library_factory):
    lib = varied_library(tmp_path / "objects", 6, library_factory)
    out = tmp_path / "data"
    proc = subprocess.Popen(
        cli("--objects", lib, "--out", out, "--workers", 2),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        _wait_for(lambda: _finished(out) >= 1, proc)
        workers = _worker_pids(proc.pid)
        assert workers, "no worker processes found"
        os.kill(workers[0], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert "a worker process died" in stderr
    report = json.loads((out / "report.json").read_text())
    assert report["objects_failed"] == 0 and report["dataset_objects"] == 6
    serial = tmp_path / "serial"
    generate_dataset(lib, serial, DatagenConfig(), RunOptions(workers=1, progress=False))
    assert tree_bytes(out) == tree_bytes(serial)


def _worker_pids(parent: int) -> list[int]:
    """Pool workers among the children of ``parent`` (not multiprocessing's resource tracker)."""
    children = Path(f"/proc/{parent}/task/{parent}/children").read_text().split()
    pids = []
    for pid in map(int, children):
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
        except FileNotFoundError:
            continue
        if b"spawn_main" in cmdline and b"resource_tracker" not in cmdline:
            pids.append(pid)
    return pids


@pytest.mark.slow
def test_ray_executor_matches_a_serial_run(tmp_path, library_factory):
    pytest.importorskip("ray")
    lib = varied_library(tmp_path / "objects", 3, library_factory)
    serial, on_ray = tmp_path / "serial", tmp_path / "ray"
    generate_dataset(lib, serial, DatagenConfig(), RunOptions(workers=1, progress=False))
    report = generate_dataset(
        lib, on_ray, DatagenConfig(), RunOptions(workers=2, executor="ray", progress=False)
    )
    assert report["objects_done"] == 3 and report["executor"] == "ray"
    assert tree_bytes(on_ray) == tree_bytes(serial)
