"""Objects of every procedural category and a primitive, built once for the asset tests."""

import pytest

from masslift.assets.object_asset import ObjectAsset
from masslift.assets.primitives import write_primitive
from masslift.assets.procedural import build_procedural


@pytest.fixture(scope="session")
def object_assets(tmp_path_factory) -> list[ObjectAsset]:
    root = tmp_path_factory.mktemp("objects")
    folders = [build_procedural(i, 3, root).folder for i in range(12)]  # every category
    write_primitive(root / "cyl", "cylinder", (0.04, 0.15), 900.0)  # no texture coordinates
    return [ObjectAsset.load(f) for f in folders] + [ObjectAsset.load(root / "cyl")]
