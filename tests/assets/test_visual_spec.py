"""Render specs built from the writer's MJCF compile to the model MuJoCo's parser makes."""

from xml.etree import ElementTree as ET

import mujoco
import numpy as np
import pytest

from masslift.assets.object_spec import load_object_spec, visual_tree
from masslift.assets.visual_spec import spec_from_tree


def _absolute(spec: mujoco.MjSpec, folder) -> mujoco.MjSpec:
    for item in [*spec.meshes, *spec.textures]:
        item.file = str(folder.resolve() / item.file)
    return spec


def _arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {
        n: np.array(v)
        for n in dir(model)
        if not n.startswith("_") and isinstance(v := getattr(model, n), np.ndarray)
    }


def test_built_spec_compiles_to_the_parsed_model(object_assets):
    for asset in object_assets:
        built = spec_from_tree(visual_tree(asset.mjcf_path))
        assert built is not None, asset.id
        ref = mujoco.MjSpec.from_string(ET.tostring(visual_tree(asset.mjcf_path), "unicode"))
        a = _arrays(_absolute(built, asset.folder).compile())
        b = _arrays(_absolute(ref, asset.folder).compile())
        assert a.keys() == b.keys()
        for name, value in b.items():
            assert np.array_equal(a[name], value), f"{asset.id}: {name}"


def test_anything_else_goes_to_mujocos_parser(object_assets, tmp_path):
    asset = object_assets[0]
    text = asset.mjcf_path.read_text()
    for edit in [
        text.replace('<geom name="visual_0"', '<geom margin="0.01" name="visual_0"'),
        text.replace("<asset>", "<default><geom rgba='1 0 0 1'/></default><asset>"),
        text.replace('angle="radian"', 'angle="radian" autolimits="true"'),
        text.replace("<inertial", "<site name='s'/><inertial"),
    ]:
        path = tmp_path / "object.xml"
        path.write_text(edit)
        assert spec_from_tree(visual_tree(path)) is None
    path.write_text(text[: len(text) // 2])  # not XML: an error naming the file
    with pytest.raises(ValueError, match="object.xml"):
        visual_tree(path)


def test_load_object_spec_falls_back_to_the_parser(object_assets, tmp_path):
    import shutil

    asset = object_assets[1]
    folder = tmp_path / asset.folder.name
    shutil.copytree(asset.folder, folder)
    mjcf = folder / asset.mjcf_path.name
    mjcf.write_text(mjcf.read_text().replace("<geom ", '<geom margin="0" ', 1))
    moved = type(asset).load(folder)
    assert spec_from_tree(visual_tree(moved.mjcf_path)) is None
    model = load_object_spec(moved, visual_only=True).compile()
    assert model.ngeom == len(moved.visual_meshes)
