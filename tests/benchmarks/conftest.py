"""Tiny fixtures for the benchmark smoke tests: primitives, a small rendered dataset and a
random-weight estimator checkpoint (plumbing only: no training in tests)."""

from pathlib import Path

import pytest

# (id, shape, size_m, density kg/m^3, crush force N): masses from 0.1 to 0.7 kg, one fragile.
PRIMITIVES = (
    ("p0_box", "box", (0.06, 0.06, 0.10), 600.0, 40.0),
    ("p1_cyl", "cylinder", (0.03, 0.12), 900.0, 100.0),
    ("p2_box", "box", (0.05, 0.08, 0.12), 1500.0, 200.0),
    ("p3_cyl", "cylinder", (0.035, 0.10), 300.0, 15.0),
)


@pytest.fixture(scope="session")
def prim_library(tmp_path_factory) -> Path:
    from masslift.assets.primitives import write_primitive

    root = tmp_path_factory.mktemp("bench") / "objects"
    for object_id, shape, size, density, crush in PRIMITIVES:
        write_primitive(root / object_id, shape, size, density, crush_force_n=crush, friction=0.7)
    return root


@pytest.fixture(scope="session")
def tiny_dataset(prim_library) -> Path:
    """6 canonical views per object at 160 x 120 (the Kinect scaled by 1/4); 3 train, 1 test."""
    from masslift.datagen.generate import DatagenConfig
    from masslift.datagen.run import RunOptions, generate_dataset
    from masslift.sensor.camera import KinectCamera

    out = prim_library.parent / "data"
    camera = KinectCamera(
        width_px=160, height_px=120, fx_px=147.0, fy_px=147.0, cx_px=80.0, cy_px=60.0
    )
    config = DatagenConfig(view_set="canonical", camera=camera, test_fraction=0.25)
    report = generate_dataset(prim_library, out, config, RunOptions(workers=1, progress=False))
    assert not report["failures"], report["failures"]
    return out


@pytest.fixture(scope="session")
def tiny_checkpoint(prim_library) -> Path:
    """densenet+pointnet with random weights at 32 px (timing-free plumbing checks only)."""
    import torch

    from masslift.estimator.checkpoint import save_checkpoint
    from masslift.estimator.config import preset, with_overrides
    from masslift.estimator.model import build_model

    torch.set_num_threads(2)
    config = with_overrides(
        preset("cpu", "densenet+pointnet"),
        **{"preprocess.image_size": 32, "preprocess.n_points": 128},
    )
    path = prim_library.parent / "run" / "final.pt"
    save_checkpoint(path, build_model(config.model, seed=0, load_weights=False), config, 0, 0)
    return path
