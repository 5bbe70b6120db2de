import mujoco
import numpy as np
import pytest
import trimesh
from PIL import Image

from masslift.assets.decompose import CoacdParams, DecomposeConfig
from masslift.assets.folder_import import parse_unit, scan_folder
from masslift.assets.materials import MATERIALS, crush_force_n
from masslift.assets.mesh_import import ImportSettings, canonical_rotation, import_object

# Small CoACD settings (a coarse, quick decomposition; the default threshold is 0.05).
FAST = CoacdParams(
    threshold=0.3,
    resolution=300,
    mcts_iterations=20,
    mcts_nodes=10,
    mcts_max_depth=2,
    preprocess_resolution=20,
)


@pytest.fixture
def settings(tmp_path):
    return ImportSettings(decompose=DecomposeConfig(FAST, timeout_s=60, cache_dir=tmp_path / "c"))


def _mug():
    outer = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=16)
    inner = trimesh.creation.cylinder(radius=0.034, height=0.1, sections=16)
    inner.apply_translation((0, 0, 0.008))
    return trimesh.boolean.difference([outer, inner], engine="manifold")


def _write_textured_obj(folder, name, *, texture=True, dissolve="0.25"):
    """A 4 x 2 x 1 cm box in cm units, two materials, one of them textured."""
    box = trimesh.creation.box(extents=(4.0, 2.0, 1.0))
    uv = (box.vertices[:, :2] - box.vertices[:, :2].min(0)) / np.ptp(box.vertices[:, :2], 0)
    lines = [f"mtllib {name}.mtl"]
    lines += [f"v {x} {y} {z}" for x, y, z in box.vertices]
    lines += [f"vt {u} {v}" for u, v in uv]
    f = box.faces + 1
    lines += ["usemtl red"] + [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in f[:6]]
    lines += ["usemtl label"] + [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in f[6:]]
    (folder / f"{name}.obj").write_text("\n".join(lines) + "\n")
    mtl = f"newmtl red\nKd 0.8 0.1 0.1\nd {dissolve}\nNs 500\n\nnewmtl label\nKd 1 1 1\n"
    if texture:
        mtl += f"map_Kd tex/{name}.png\n"
        (folder / "tex").mkdir(exist_ok=True)
        rgb = np.zeros((4, 6, 3), np.uint8)
        rgb[:, :3] = (0, 0, 255)
        Image.fromarray(rgb).save(folder / "tex" / f"{name}.png")
    else:
        mtl += f"map_Kd tex/{name}_gone.png\n"
    (folder / f"{name}.mtl").write_text(mtl)


@pytest.fixture
def library_folder(tmp_path):
    d = tmp_path / "meshes"
    d.mkdir()
    _mug().export(d / "mug.stl")
    trimesh.creation.box(extents=(10.0, 20.0, 5.0)).export(d / "box_yup.ply")
    _write_textured_obj(d, "tex_box")
    _write_textured_obj(d, "no_tex", texture=False)
    glb = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    glb.visual = trimesh.visual.TextureVisuals(
        material=trimesh.visual.material.PBRMaterial(baseColorFactor=[20, 200, 40, 255])
    )
    glb.export(d / "ball.glb")
    open_box = trimesh.creation.box(extents=(0.06, 0.04, 0.03))
    open_box.update_faces(np.arange(len(open_box.faces) - 2))  # remove the top
    open_box.export(d / "open_box.obj")
    plane = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 1, 2]], process=False)
    plane.export(d / "flat.obj")
    inverted = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    inverted.invert()
    inverted.export(d / "inverted.stl")
    (d / "garbage.obj").write_bytes(b"\x00\xffnot a mesh\x00" * 10)
    (d / "notes.txt").write_text("not a mesh")
    csv = tmp_path / "objects.csv"
    csv.write_text(
        "name,mesh,mass_kg,unit,up,category,material\n"
        "mug,meshes/mug.stl,0.35,,,mug,ceramic\n"
        "box_yup,meshes/box_yup.ply,0.5,cm,y,box,wood_pine\n"
        "tex_box,meshes/tex_box.obj,0.01,cm,,box,\n"
        "no_tex,meshes/no_tex.obj,0.01,cm,,box,\n"
        "ball,meshes/ball.glb,0.11,,,ball,rubber\n"
        "open_box,meshes/open_box.obj,0.05,,,box,cardboard\n"
        "flat,meshes/flat.obj,0.01,,,,\n"
        "inverted,meshes/inverted.stl,0.1,,,,\n"
        "garbage,meshes/garbage.obj,0.1,,,,\n"
        "too_dense,meshes/box_yup.ply,900,cm,,,\n"
        ",meshes/mug.stl,0.3,,,,\n"
        "no_mass,meshes/mug.stl,,,,,\n"
        "nan_mass,meshes/mug.stl,nan,,,,\n"
        "zero_mass,meshes/mug.stl,0,,,,\n"
        "text_mass,meshes/mug.stl,heavy,,,,\n"
        "gone,meshes/gone.obj,0.3,,,,\n"
        "txt,meshes/notes.txt,0.3,,,,\n"
        "mug,meshes/mug.stl,0.3,,,,\n"
        "bad/name,meshes/mug.stl,0.3,,,,\n"
        "furlong,meshes/mug.stl,0.3,furlong,,,\n"
        "sideways,meshes/mug.stl,0.3,,w,,\n"
        "juice,meshes/mug.stl,0.3,,,,water\n"
    )
    return csv


def test_scan_reports_every_bad_row_with_line_and_reason(library_folder):
    items, report = scan_folder(library_folder)
    assert [i.id for i in items] == [
        "mug", "box_yup", "tex_box", "no_tex", "ball", "open_box", "flat", "inverted",
        "garbage", "too_dense",
    ]  # fmt: skip
    assert report["rows_total"] == 22 and report["kept"] == 10
    reasons = {(r["line"], r["name"]): r["reason"] for r in report["skipped_rows"]}
    assert reasons[(12, "")] == "name is empty"
    assert reasons[(13, "no_mass")] == "mass_kg is empty"
    assert "must be a positive number" in reasons[(14, "nan_mass")]
    assert "must be a positive number" in reasons[(15, "zero_mass")]
    assert "'heavy' is not a number" in reasons[(16, "text_mass")]
    assert "gone.obj not found" in reasons[(17, "gone")]
    assert "unsupported format" in reasons[(18, "txt")]
    assert "already used on line 2" in reasons[(19, "mug")]
    assert "may only use letters" in reasons[(20, "bad/name")]
    assert "'furlong'" in reasons[(21, "furlong")]
    assert "up 'w'" in reasons[(22, "sideways")]
    assert "material 'water'" in reasons[(23, "juice")]
    assert report["dropped"] == {
        "bad mass_kg": 4, "bad material": 1, "bad mesh": 2, "bad name": 3, "bad unit": 1,
        "bad up": 1,
    }  # fmt: skip


def test_missing_columns_and_missing_csv_are_clear_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("name,mesh\nx,y.obj\n")
    with pytest.raises(ValueError, match=r"bad.csv: missing column\(s\) mass_kg"):
        scan_folder(bad)
    with pytest.raises(FileNotFoundError, match="nope.csv"):
        scan_folder(tmp_path / "nope.csv")


def _by_id(csv):
    return {i.id: i for i in scan_folder(csv)[0]}


def _check_asset(asset, label_kg):
    assert asset.mass_kg == pytest.approx(label_kg, rel=1e-9)
    model = mujoco.MjModel.from_xml_path(str(asset.mjcf_path))
    assert model.body("object").mass[0] == pytest.approx(label_kg, rel=1e-6)
    # Centred on the bounding box: every written mesh lies inside [-dims/2, dims/2].
    half = np.asarray(asset.dims_m) / 2
    for name in (*asset.visual_meshes, *asset.collision_meshes):
        v = trimesh.load(asset.folder / name, force="mesh", process=False).vertices
        assert np.all(np.abs(v) <= half + 1e-6)
    return model


def test_watertight_non_convex_mug_uses_coacd_and_exact_mass(library_folder, tmp_path, settings):
    asset = import_object(_by_id(library_folder)["mug"], tmp_path / "out" / "mug", settings)
    _check_asset(asset, 0.35)
    assert asset.decomposition == "coacd" and len(asset.collision_meshes) > 1
    assert asset.material == "ceramic" and asset.source == "folder"
    assert asset.provenance["mass_model"] == "uniform density over the watertight mesh"
    np.testing.assert_allclose(asset.dims_m, (0.08, 0.08, 0.1), atol=1e-3)
    # Density over the real (hollow) mug volume, not over its hulls.
    mug = _mug()
    assert asset.provenance["density_kg_m3"] == pytest.approx(0.35 / mug.volume, rel=1e-6)


def test_unit_and_up_axis_are_applied(library_folder, tmp_path, settings):
    asset = import_object(_by_id(library_folder)["box_yup"], tmp_path / "out" / "b", settings)
    model = _check_asset(asset, 0.5)
    # 10 x 20 x 5 cm, mesh +Y up: the 20 cm side becomes the height.
    np.testing.assert_allclose(asset.dims_m, (0.1, 0.05, 0.2), atol=1e-9)
    assert asset.decomposition == "exact-convex-parts" and len(asset.collision_meshes) == 1
    assert model.ngeom == 2


def test_obj_materials_and_texture_are_carried(library_folder, tmp_path, settings):
    asset = import_object(_by_id(library_folder)["tex_box"], tmp_path / "out" / "t", settings)
    _check_asset(asset, 0.01)
    np.testing.assert_allclose(asset.dims_m, (0.04, 0.02, 0.01), atol=1e-9)
    spec = mujoco.MjSpec.from_file(str(asset.mjcf_path))
    rgbas = sorted(tuple(np.round(m.rgba, 3)) for m in spec.materials)
    # The folder importer reads `d` as the standard opacity (no ShapeNetSem inversion).
    assert (0.8, 0.1, 0.1, 0.25) in rgbas and (1.0, 1.0, 1.0, 1.0) in rgbas
    assert len(spec.textures) == 1
    png = np.asarray(Image.open(asset.folder / spec.textures[0].file))
    assert png.shape == (4, 6, 3) and tuple(png[0, 0]) == (0, 0, 255)
    assert asset.provenance["textured_surfaces"] == 1


def test_glb_colour_and_other_formats(library_folder, tmp_path, settings):
    asset = import_object(_by_id(library_folder)["ball"], tmp_path / "out" / "ball", settings)
    _check_asset(asset, 0.11)
    spec = mujoco.MjSpec.from_file(str(asset.mjcf_path))
    np.testing.assert_allclose(
        spec.materials[0].rgba, (20 / 255, 200 / 255, 40 / 255, 1), atol=1e-6
    )
    assert asset.friction == MATERIALS["rubber"].friction
    assert asset.crush_force_n == crush_force_n("rubber", "ball")


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("no_tex", r"texture file 'tex/no_tex_gone.png' of material 'label'.*not found"),
        ("open_box", r"'open_box': mesh is not watertight.*--open-meshes hulls"),
        ("flat", r"'flat': mesh is flat or degenerate"),
        ("inverted", r"'inverted': mesh volume is -.* m\^3 \(inverted faces"),
        ("garbage", r"'garbage': mesh .*garbage.obj has no triangles"),
        ("too_dense", r"'too_dense': .*density .* outside .*wrong unit or mass label"),
    ],
)
def test_bad_meshes_are_rejected_naming_object_and_reason(
    library_folder, tmp_path, settings, name, match
):
    with pytest.raises(ValueError, match=match):
        import_object(_by_id(library_folder)[name], tmp_path / "out" / name, settings)
    assert not (tmp_path / "out" / name).exists()  # nothing half-written


def test_open_mesh_with_hull_policy_spreads_mass_over_pieces(library_folder, tmp_path):
    settings = ImportSettings(
        decompose=DecomposeConfig(FAST, timeout_s=60, cache_dir=tmp_path / "c"),
        open_meshes="hulls",
    )
    asset = import_object(_by_id(library_folder)["open_box"], tmp_path / "out" / "o", settings)
    _check_asset(asset, 0.05)
    assert asset.provenance["watertight"] is False
    assert "convex collision pieces" in asset.provenance["mass_model"]
    assert sum(p.volume_m3 for p in asset.parts) == pytest.approx(asset.volume_m3)
    assert len(asset.parts) == len(asset.collision_meshes)


def test_import_is_deterministic(library_folder, tmp_path, settings):
    item = _by_id(library_folder)["mug"]
    a = import_object(item, tmp_path / "a" / "mug", settings)
    b = import_object(item, tmp_path / "b" / "mug", settings)  # second one from the cache
    for name in ("object.json", "object.xml", *a.visual_meshes, *a.collision_meshes):
        assert (a.folder / name).read_bytes() == (b.folder / name).read_bytes()


def test_canonical_rotation_and_units():
    r = canonical_rotation((0, 1, 0), (0, 0, 1))
    np.testing.assert_allclose(r @ (0, 1, 0), (0, 0, 1), atol=1e-12)
    np.testing.assert_allclose(r @ (0, 0, 1), (0, -1, 0), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="parallel"):
        canonical_rotation((0, 0, 1), (0, 0, 2))
    assert parse_unit("mm") == 0.001 and parse_unit("0.0254") == 0.0254 and parse_unit("") == 1.0
    with pytest.raises(ValueError, match="positive"):
        parse_unit("-2")


def test_measured_crush_force_and_friction_columns(tmp_path, settings):
    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.05, 0.05, 0.05)).export(tmp_path / "meshes" / "cube.stl")
    csv = tmp_path / "objects.csv"
    csv.write_text(
        "name,mesh,mass_kg,material,crush_force_n,friction\n"
        "measured,meshes/cube.stl,0.1,cardboard,7.5,0.9\n"
        "modelled,meshes/cube.stl,0.1,cardboard,,\n"
        "text_crush,meshes/cube.stl,0.1,,strong,\n"
        "zero_crush,meshes/cube.stl,0.1,,0,\n"
        "nan_friction,meshes/cube.stl,0.1,,,nan\n"
        "ice_friction,meshes/cube.stl,0.1,,,-0.1\n"
        "glue_friction,meshes/cube.stl,0.1,,,5\n"
    )
    items, report = scan_folder(csv)
    assert [i.id for i in items] == ["measured", "modelled"]
    reasons = {r["name"]: r["reason"] for r in report["skipped_rows"]}
    assert reasons["text_crush"] == "crush_force_n 'strong' is not a number"
    assert "crush_force_n '0' must be a number in (0," in reasons["zero_crush"]
    assert "friction 'nan' must be a number in (0, 2]" in reasons["nan_friction"]
    assert "friction '-0.1'" in reasons["ice_friction"]
    assert "friction '5'" in reasons["glue_friction"]
    assert report["dropped"] == {"bad crush_force_n": 2, "bad friction": 3}
    measured = import_object(items[0], tmp_path / "out" / "measured", settings)
    assert measured.crush_force_n == 7.5 and measured.friction == 0.9
    modelled = import_object(items[1], tmp_path / "out" / "modelled", settings)
    assert modelled.crush_force_n == pytest.approx(crush_force_n("cardboard", "uncategorized"))
    assert modelled.friction == MATERIALS["cardboard"].friction


def test_open_pieces_are_closed_before_their_volume_is_taken():
    from masslift.assets.mesh_import import _closed_pieces

    box = trimesh.creation.box(extents=(0.04, 0.03, 0.02))
    open_piece = box.copy()
    open_piece.update_faces(np.arange(len(box.faces) - 2))  # a dropped face, as in CoACD output
    assert not open_piece.is_watertight
    sliver = trimesh.Trimesh([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]], [[0, 1, 2]], process=False)
    pieces = _closed_pieces([open_piece, sliver, box], "object 'scan'")
    assert len(pieces) == 2 and all(p.is_watertight for p in pieces)
    assert pieces[0].volume == pytest.approx(box.volume)
    with pytest.raises(ValueError, match="'scan': no collision piece .* encloses a volume"):
        _closed_pieces([sliver], "object 'scan'")


def _seam_split_scan(folder, name, mesh, seam_axis=0):
    """``mesh`` written like a textured scan: open (the top faces removed), split into two
    materials along a seam whose vertices are duplicated, with texture coordinates."""
    mesh = mesh.copy()
    keep = mesh.face_normals[:, 2] < 0.9  # drop the upward faces: an open scan
    mesh.update_faces(keep)
    mesh.remove_unreferenced_vertices()
    centre = mesh.triangles_center[:, seam_axis] > 0
    lines = [f"mtllib {name}.mtl"]
    offset = 1
    for side, material in ((centre, "a"), (~centre, "b")):
        part = mesh.submesh([np.flatnonzero(side)], append=True)
        lo, hi = part.vertices.min(0), part.vertices.max(0)
        uv = (part.vertices[:, :2] - lo[:2]) / np.maximum(hi[:2] - lo[:2], 1e-9)
        lines += [f"v {x} {y} {z}" for x, y, z in part.vertices]
        lines += [f"vt {u} {v}" for u, v in uv]
        lines += [f"usemtl {material}"]
        f = part.faces + offset
        lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in f]
        offset += len(part.vertices)
    (folder / f"{name}.obj").write_text("\n".join(lines) + "\n")
    (folder / "tex").mkdir(exist_ok=True)
    Image.fromarray(np.full((4, 4, 3), 200, np.uint8)).save(folder / "tex" / f"{name}.png")
    (folder / f"{name}.mtl").write_text(
        f"newmtl a\nKd 0.7 0.7 0.7\nmap_Kd tex/{name}.png\n\nnewmtl b\nKd 0.2 0.3 0.8\n"
    )


def test_open_seam_split_scans_import_with_the_hull_policy(tmp_path):
    # A can and a thin knife-like bar (1.5 cm tall), open and split at a seam like real scans:
    # the fallback must not fail the way the path it replaces does (undefined volume).
    settings = ImportSettings(
        decompose=DecomposeConfig(FAST, timeout_s=120, cache_dir=tmp_path / "c"),
        open_meshes="hulls",
    )
    d = tmp_path / "scans"
    d.mkdir()
    _seam_split_scan(d, "can", trimesh.creation.cylinder(radius=0.033, height=0.12, sections=24))
    bar = trimesh.creation.box(extents=(0.20, 0.025, 0.015))
    _seam_split_scan(d, "knife", bar.subdivide().subdivide())
    csv = tmp_path / "scans.csv"
    csv.write_text(
        "name,mesh,mass_kg,material\nscan_can,scans/can.obj,0.39,steel\n"
        "scan_knife,scans/knife.obj,0.08,steel\n"
    )
    items, report = scan_folder(csv)
    assert report["kept"] == 2
    for item, dims in zip(items, ((0.066, 0.066, 0.12), (0.20, 0.025, 0.015)), strict=True):
        asset = import_object(item, tmp_path / "out" / item.id, settings)
        _check_asset(asset, item.mass_kg)
        assert asset.provenance["watertight"] is False
        np.testing.assert_allclose(sorted(asset.dims_m), sorted(dims), atol=0.004)
