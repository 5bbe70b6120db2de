"""The OBJ -> MSH reader of render scenes gives MuJoCo the same meshes as its own OBJ reader."""

import mujoco
import numpy as np
import pytest

from masslift.assets.obj_msh import obj_to_msh
from masslift.assets.object_asset import ObjectAsset
from masslift.assets.object_spec import load_object_spec


def _compiled(spec: mujoco.MjSpec) -> mujoco.MjModel:
    return spec.compile()


def _model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    names = [n for n in dir(model) if n.startswith(("mesh_", "tex_", "geom_", "mat_", "body_"))]
    # Path addresses differ (a virtual file name against the OBJ's path); nothing else may.
    return {
        n: np.array(getattr(model, n))
        for n in names
        if "pathadr" not in n and isinstance(getattr(model, n), np.ndarray)
    }


def _obj_path_spec(asset: ObjectAsset) -> mujoco.MjSpec:
    """The visual-only spec with MuJoCo reading the OBJ files itself."""
    spec = load_object_spec(asset, visual_only=True)
    folder = asset.folder.resolve()
    for mesh in spec.meshes:
        if mesh.file.endswith(".msh"):
            mesh.file = str(folder / f"{mesh.name}.obj")
    spec.assets = {}
    return spec


def test_render_specs_read_every_visual_mesh_as_msh(object_assets):
    for asset in object_assets:
        spec = load_object_spec(asset, visual_only=True)
        assert spec.meshes and all(m.file.endswith(".msh") for m in spec.meshes), asset.id
        assert set(spec.assets) == {m.file for m in spec.meshes}


def test_msh_meshes_compile_to_the_model_of_the_obj_files(object_assets):
    for asset in object_assets:
        fast = _model_arrays(_compiled(load_object_spec(asset, visual_only=True)))
        ref = _model_arrays(_compiled(_obj_path_spec(asset)))
        assert fast.keys() == ref.keys()
        for name, value in ref.items():
            assert np.array_equal(fast[name], value), f"{asset.id}: {name}"


def test_obj_to_msh_layout():
    obj = (b"# a tetrahedron\nv 0.5 -1.25 2\nv 1 0 0\nv 0 1 0\nv 0 0 1\n\n"
           b"vt 0 0.25\nvt 1 0\nvt 0 1\nvt 1 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")  # fmt: skip
    msh = obj_to_msh(obj)
    header = np.frombuffer(msh[:16], "<i4")
    assert header.tolist() == [4, 0, 4, 2]
    vert = np.frombuffer(msh[16:64], "<f4").reshape(4, 3)
    tex = np.frombuffer(msh[64:96], "<f4").reshape(4, 2)
    face = np.frombuffer(msh[96:], "<i4").reshape(2, 3)
    assert vert[0].tolist() == [0.5, -1.25, 2.0]
    assert tex[:, 1].tolist() == [0.75, 1.0, 0.0, 0.0]  # v flipped, as MuJoCo reads OBJ
    assert face.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert obj_to_msh(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3") is not None  # no last newline


V4 = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"  # a tetrahedron's vertices
UV4 = b"vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n"


def test_the_rejection_cases_are_valid_apart_from_their_flaw():
    assert obj_to_msh(V4 + b"f 1 2 3\n") is not None
    assert obj_to_msh(V4 + UV4 + b"f 1/1 2/2 3/3\n") is not None


@pytest.mark.parametrize(
    "obj",
    [
        V4 + b"f 1 2 3 4\n",  # a quad
        V4 + b"vn 0 0 1\nf 1//1 2//1 3//1\n",  # normals
        V4.replace(b"v 1 0 0", b"v 1e-3 0 0") + b"f 1 2 3\n",  # an exponent
        V4.replace(b"v 1 0 0", b"v 1 0 0 1") + b"f 1 2 3\n",  # a fourth coordinate
        V4 + UV4 + b"f 1/2 2/1 3/3\n",  # its own texture index
        V4 + b"f -3 -2 -1\n",  # relative indices
        V4 + b"f 1 2 5\n",  # out of range
        V4 + b"vt 0 0\nf 1 2 3\n",  # texture coordinates unlike the vertices in number
        V4 + UV4 + b"f 1/1 2/2 3/3\nf 1 2 4\n",  # faces with and without texture indices
        b"o part\n" + V4 + b"f 1 2 3\n",  # a named object
        V4.replace(b"v 0 1 0", b"v 0 1 0.12345678901234567") + b"f 1 2 3\n",  # 18 digits
        V4.replace(b"v 1 0 0", b"v 1 0 x") + b"f 1 2 3\n",  # not a number
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",  # 3 vertices: MuJoCo 3 refuses it as MSH
        V4,  # no faces
        b"",
    ],
)
def test_obj_to_msh_leaves_anything_else_to_mujoco(obj):
    assert obj_to_msh(obj) is None
