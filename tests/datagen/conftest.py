"""Small object libraries for the datagen tests (primitives: exact, fast to build)."""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from masslift.assets.massprops import SolidPart
from masslift.assets.primitives import write_primitive
from masslift.assets.writer import ObjectBuild, VisualPart, write_object

LIBRARY = (
    ("box_a", "box", (0.12, 0.08, 0.2), 700.0),
    ("cyl_a", "cylinder", (0.04, 0.15), 1200.0),
    ("sph_a", "sphere", (0.05,), 300.0),
)


def make_library(root: Path, specs=LIBRARY) -> Path:
    for object_id, shape, size, density in specs:
        write_primitive(root / object_id, shape, size, density)
    return root


def make_textured(folder: Path) -> Path:
    """A box with a checkerboard texture (to test a missing texture file)."""
    mesh = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    checker = (np.indices((16, 16)).sum(0) % 2 * 255).astype(np.uint8)
    texture = np.repeat(checker[:, :, None], 3, axis=2)
    uv = (mesh.vertices[:, :2] + 0.05) / 0.1
    build = ObjectBuild(
        id=folder.name,
        source="primitive",
        category="box",
        friction=0.8,
        crush_force_n=100.0,
        solids=(SolidPart("body", mesh, "wood", 600.0),),
        visuals=(VisualPart("body", mesh, (1, 1, 1, 1), texture_rgb=texture, uv=uv),),
        hulls=(mesh,),
        decomposition="exact-convex-parts",
    )
    write_object(build, folder)
    return folder


@pytest.fixture
def library(tmp_path) -> Path:
    return make_library(tmp_path / "objects")


@pytest.fixture
def library_factory():
    """``make_library(root, specs)`` for tests that need their own objects."""
    return make_library


@pytest.fixture
def textured_factory():
    return make_textured
