import mujoco
import numpy as np
import pytest
import trimesh

from masslift.assets.massprops import SolidPart, check_inertia, mass_properties
from masslift.assets.object_asset import ObjectAsset, load_library
from masslift.assets.object_spec import COLLISION_GROUP, load_object_spec
from masslift.assets.primitives import closed_form_volume_m3, write_primitive


@pytest.mark.parametrize(
    ("shape", "size"), [("box", (0.1, 0.05, 0.2)), ("cylinder", (0.03, 0.12)), ("sphere", (0.04,))]
)
def test_primitive_mass_matches_closed_form_and_compiles(tmp_path, shape, size):
    asset = write_primitive(tmp_path / shape, shape, size, 700.0)
    # Meshed cylinders/spheres under-approximate the true solid slightly.
    tol = {"box": 1e-9, "cylinder": 5e-3, "sphere": 2e-2}[shape]
    assert asset.mass_kg == pytest.approx(700.0 * closed_form_volume_m3(shape, size), rel=tol)
    model = mujoco.MjModel.from_xml_path(str(asset.mjcf_path))
    assert model.body("object").mass[0] == pytest.approx(asset.mass_kg, rel=1e-6)
    check_inertia(np.asarray(asset.inertia_kgm2), shape)
    # Visual geoms carry neither mass nor collisions.
    for g in range(model.ngeom):
        if model.geom_group[g] == 2:
            assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0


def test_box_inertia_closed_form(tmp_path):
    x, y, z = 0.1, 0.05, 0.2
    asset = write_primitive(tmp_path / "b", "box", (x, y, z), 1000.0)
    m = asset.mass_kg
    expected = np.diag([m * (y**2 + z**2), m * (x**2 + z**2), m * (x**2 + y**2)]) / 12
    np.testing.assert_allclose(asset.inertia_kgm2, expected, rtol=1e-9, atol=1e-15)


def test_parallel_axis_two_parts():
    a = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b.apply_translation((0.1, 0, 0))
    props = mass_properties([SolidPart("a", a, "x", 1000.0), SolidPart("b", b, "y", 3000.0)])
    assert props.mass_kg == pytest.approx(4.0)
    np.testing.assert_allclose(props.com_m, [0.075, 0, 0], atol=1e-12)
    single = 1.0 * (0.01 + 0.01) / 12
    iyy = 4 * single + 1.0 * 0.075**2 + 3.0 * 0.025**2
    assert props.inertia_kgm2[1, 1] == pytest.approx(iyy)


def test_open_mesh_is_rejected_with_its_name():
    mesh = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    mesh.update_faces(np.arange(len(mesh.faces) - 1))
    with pytest.raises(ValueError, match="lid.*not watertight"):
        mass_properties([SolidPart("lid", mesh, "steel", 7850.0)])


def test_writer_is_deterministic(tmp_path):
    a = write_primitive(tmp_path / "a" / "obj", "cylinder", (0.03, 0.1), 950.0)
    b = write_primitive(tmp_path / "b" / "obj", "cylinder", (0.03, 0.1), 950.0)
    for name in ("object.json", "object.xml", *a.visual_meshes, *a.collision_meshes):
        assert (a.folder / name).read_bytes() == (b.folder / name).read_bytes()


def test_attach_into_scene_keeps_mass(tmp_path):
    asset = write_primitive(tmp_path / "box", "box", (0.05, 0.05, 0.05), 2000.0)
    scene = mujoco.MjSpec()
    frame = scene.worldbody.add_frame(pos=[0, 0, 0.5])
    frame.attach_body(load_object_spec(asset).body("object"), "obj/", "")
    model = scene.compile()
    assert model.body("obj/object").mass[0] == pytest.approx(asset.mass_kg, rel=1e-6)


def test_visual_only_spec_drops_collision_geoms_and_hulls_but_keeps_mass(tmp_path):
    asset = write_primitive(tmp_path / "cyl", "cylinder", (0.03, 0.1), 950.0)
    full = load_object_spec(asset).compile()
    visual = load_object_spec(asset, visual_only=True).compile()
    groups = lambda m: sorted(int(g) for g in m.geom_group)  # noqa: E731
    assert COLLISION_GROUP in groups(full) and COLLISION_GROUP not in groups(visual)
    assert groups(visual) == [g for g in groups(full) if g != COLLISION_GROUP]
    assert visual.nmesh == len(asset.visual_meshes) < full.nmesh
    assert visual.body("object").mass[0] == pytest.approx(asset.mass_kg, rel=1e-6)


def test_load_errors_name_file_and_field(tmp_path):
    asset = write_primitive(tmp_path / "box", "box", (0.05, 0.05, 0.05), 2000.0)
    d = asset.to_json_dict()
    d["mass_kg"] = -1.0
    with pytest.raises(ValueError, match=r"object.json.*mass_kg"):
        ObjectAsset.from_json_dict(d, root=asset.folder / "object.json")
    del d["dims_m"]
    with pytest.raises(ValueError, match="missing field.*dims_m"):
        ObjectAsset.from_json_dict(d)
    assert [a.id for a in load_library(tmp_path)] == ["box"]
    with pytest.raises(FileNotFoundError, match="no objects"):
        load_library(tmp_path / "box")


def test_round_sig_rounds_to_digits_of_a_scale_and_is_idempotent():
    from decimal import Decimal

    from masslift.assets.writer import round_floats, round_sig

    assert round_sig(6.354795914726766e-06) == round_sig(6.354795914726736e-06) == 6.354795915e-06
    assert round_sig(0.1 + 0.2) == 0.3
    # On a scale: noise around zero becomes a plain 0.0 (never -0.0).
    zero = round_sig(-1.6467284367242333e-22, scale=9.5e-4)
    assert zero == 0.0 and str(zero) == "0.0"
    assert round_sig(2.9028969166697156e-05, scale=9.5e-4) == 2.90289692e-05
    for x in (1.0 / 3.0, -7.25e-13, 123456.789012345, 5e-3):
        once = round_sig(x)
        assert round_sig(once) == once and len(Decimal(repr(once)).as_tuple().digits) <= 10
    assert round_floats({"a": [0.1 + 0.2, 3], "b": (True, "x")}) == {
        "a": [0.3, 3],
        "b": (True, "x"),
    }


def test_object_files_carry_rounded_floats(tmp_path):
    import json

    from masslift.assets.procedural import build_procedural
    from masslift.assets.writer import round_floats

    asset = build_procedural(0, 0, tmp_path, None, "household", None)
    record = json.loads((asset.folder / "object.json").read_text())
    assert round_floats(record) == record
    inertial = mujoco.MjSpec.from_file(str(asset.mjcf_path)).body("object")
    assert list(inertial.fullinertia) == [
        *np.diag(asset.inertia_kgm2),
        *(asset.inertia_kgm2[0][1], asset.inertia_kgm2[0][2], asset.inertia_kgm2[1][2]),
    ]
