import errno
import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

import masslift.datagen.generate as generate
from masslift.assets.object_asset import ObjectAsset
from masslift.assets.primitives import write_primitive
from masslift.datagen.generate import DatagenConfig
from masslift.datagen.reader import RGBDDataset, read_float_depth, read_png, read_view_png
from masslift.datagen.run import RunOptions, generate_dataset
from masslift.sensor.geometry import backproject

SERIAL = RunOptions(workers=1, progress=False)
CONTRACT = {
    "rgb": (np.uint8, (480, 640, 3)),
    "depth_m": (np.float32, (480, 640)),
    "mask": (np.bool_, (480, 640)),
    "K": (np.float64, (3, 3)),
    "T_obj_cam": (np.float64, (4, 4)),
    "surface_points_m": (np.float32, (2048, 3)),
    "dims_m": (np.float64, (3,)),
}
SCALARS = {"mass_kg": float, "bbox_diag_m": float, "volume_m3": float}
LABELS = ("category", "material", "object_id", "view")


def tree_bytes(root):
    """Every file of a dataset except the run report (timings) and the lock."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name not in ("report.json", ".lock")
    }


def test_dataset_contract_geometry_and_split(library, tmp_path):
    out = tmp_path / "data"
    # Clean depth (the mask and depth checks need it), randomised views: the recorded poses
    # are the rendered ones.
    report = generate_dataset(library, out, DatagenConfig(noise="none"), SERIAL)
    assert (report["objects_done"], report["objects_failed"], report["views_written"]) == (3, 0, 42)
    assert report["views_per_s"] > 0 and report["worker_s"] > 0
    ds = RGBDDataset(out, "all", extras=("depth_norm",))
    assert len(ds) == 42
    assets = {a: ObjectAsset.load(library / a) for a in ("box_a", "cyl_a", "sph_a")}
    for i in range(0, len(ds), 3):
        item = ds[i]
        assert set(item) == set(CONTRACT) | set(SCALARS) | set(LABELS) | {"depth_norm"}
        for key, (dtype, shape) in CONTRACT.items():
            assert item[key].dtype == dtype and item[key].shape == shape, key
        for key, kind in SCALARS.items():
            assert isinstance(item[key], kind)
        asset = assets[item["object_id"]]
        assert item["mass_kg"] == asset.mass_kg and item["category"] == asset.category
        assert item["bbox_diag_m"] == pytest.approx(np.linalg.norm(asset.dims_m))
        depth, mask = item["depth_m"], item["mask"]
        assert ((depth > 0) == mask).all() and mask.sum() > 1000  # opaque objects: equal
        assert (item["rgb"][~mask] == 255).all()
        np.testing.assert_allclose(item["depth_norm"], depth / item["bbox_diag_m"], rtol=1e-6)
        # Back-projected pixels land on the object, in its own frame.
        pts = backproject(depth, item["K"], mask)
        T = item["T_obj_cam"]
        obj = pts @ T[:3, :3].T + T[:3, 3]
        half = np.asarray(asset.dims_m) / 2
        assert (np.abs(obj) <= half + 2e-3).all()
        if asset.category == "box":  # every point lies on a face
            assert np.abs(np.abs(obj) / half).max(axis=1).min() > 0.98
        surface = item["surface_points_m"]
        assert (np.abs(surface) <= half + 1e-6).all()
        if asset.category == "box":  # on the faces, and spread over all six of them
            on_face = np.abs(np.abs(surface) / half).max(axis=1)
            assert on_face.min() > 1 - 1e-4
            axis = np.abs(surface / half).argmax(axis=1)
            sign = np.sign(surface[np.arange(len(surface)), axis])
            assert len(set(zip(axis.tolist(), sign.tolist(), strict=True))) == 6
        # The PNG holds the crop; read_view_png places it in the frame.
        row = ds.views.iloc[i]
        crop = read_png(out / row["depth_path"])
        assert crop.shape[0] * crop.shape[1] < depth.size and crop.dtype == np.uint16
        cameras = json.loads((out / "objects" / row["object_id"] / "cameras.json").read_text())
        frame = read_view_png(out / "objects" / row["object_id"], "depth", row["view"], cameras)
        assert np.abs(frame / 1000.0 - depth).max() <= 0.0005 + 1e-6
    split = json.loads((out / "split.json").read_text())
    assert not set(split["train"]) & set(split["test"])
    assert sorted(split["train"] + split["test"]) == ["box_a", "cyl_a", "sph_a"]
    train, test = RGBDDataset(out, "train"), RGBDDataset(out, "test")
    assert len(train) + len(test) == 42
    assert set(train.objects["object_id"]) == set(split["train"])
    assert set(ds.objects.columns) >= {"object_id", "mass_kg", "dim_x_m", "volume_m3", "split"}
    with pytest.raises(ValueError, match="split"):
        RGBDDataset(out, "val")
    with pytest.raises(FileNotFoundError, match="manifest"):
        RGBDDataset(tmp_path, "all")
    # Float depth: depth_m.npy runs on the depth PNG's pixels; old or damaged files are named.
    folder = out / "objects" / "box_a"
    cams = json.loads((folder / "cameras.json").read_text())
    runs = [cams["views"][v]["depth_values"] for v in sorted(cams["views"])]
    assert sum(b - a for a, b in runs) == len(np.load(folder / "depth_m.npy"))
    view = sorted(cams["views"])[0]
    del cams["views"][view]["depth_values"]
    with pytest.raises(ValueError, match="no depth_values .a dataset of an older format"):
        read_float_depth(folder, view, cams)
    np.save(folder / "depth_m.npy", np.load(folder / "depth_m.npy")[:-1])
    with pytest.raises(ValueError, match="depth_values .* outside|pixels with depth but"):
        last = max(cams["views"], key=lambda v: cams["views"][v].get("depth_values", [0, 0]))
        read_float_depth(folder, last)


def test_a_manifest_without_a_column_is_refused_by_name(tmp_path):
    import pandas as pd

    from masslift.datagen.index import MANIFEST_COLUMNS

    columns = {c: ["x"] for c in MANIFEST_COLUMNS if c not in ("mass_kg", "rgb_path")}
    pd.DataFrame(columns).to_parquet(tmp_path / "manifest.parquet")
    with pytest.raises(
        ValueError, match=r"manifest.parquet: missing columns \['mass_kg', 'rgb_path'\]"
    ):
        RGBDDataset(tmp_path, "all")


def test_resume_skips_finished_and_redoes_damaged_objects(library, tmp_path):
    out = tmp_path / "data"
    generate_dataset(library, out, DatagenConfig(), SERIAL)
    first = tree_bytes(out)
    again = generate_dataset(library, out, DatagenConfig(), SERIAL)
    assert (again["objects_skipped"], again["objects_done"]) == (3, 0)
    # A file damaged after the fact (truncated by a crash, edited) makes its object unfinished.
    rgb = out / "objects" / "cyl_a" / "rgb_top.png"
    rgb.write_bytes(rgb.read_bytes()[:100])
    shutil.rmtree(out / "objects" / "sph_a")
    fixed = generate_dataset(library, out, DatagenConfig(), SERIAL)
    assert (fixed["objects_skipped"], fixed["objects_done"]) == (1, 2)
    assert tree_bytes(out) == first
    # An edited source object (here its mesh) is rendered again.
    mesh = library / "box_a" / "visual_0.obj"
    mesh.write_text(mesh.read_text().replace("v ", "v  ", 1))
    edited = generate_dataset(library, out, DatagenConfig(), SERIAL)
    assert (edited["objects_skipped"], edited["objects_done"]) == (2, 1)
    with pytest.raises(ValueError, match=r"dataset.json.*other options.*noise"):
        generate_dataset(library, out, DatagenConfig(noise="none"), SERIAL)
    # The refused run released its lock: the original options still run.
    assert generate_dataset(library, out, DatagenConfig(), SERIAL)["objects_skipped"] == 3


def test_bad_objects_are_recorded_and_the_run_goes_on(library, tmp_path, textured_factory):
    broken = write_primitive(library / "broken_xml", "box", (0.1, 0.1, 0.1), 500.0)
    (broken.folder / "object.xml").write_text("<mujoco><worldbody><body")
    textured = textured_factory(library / "no_texture")
    (textured / "texture_0.png").unlink()
    write_primitive(library / "huge", "box", (5.0, 5.0, 5.0), 10.0)
    (library / "bad_json").mkdir()
    (library / "bad_json" / "object.json").write_text("{not json")
    out = tmp_path / "data"
    report = generate_dataset(library, out, DatagenConfig(), SERIAL)
    errors = {f["object_id"]: f["error"] for f in report["failures"]}
    assert report["objects_done"] == 3 and report["objects_total"] == 7
    assert set(errors) == {"broken_xml", "no_texture", "huge", "bad_json"}
    assert "object.xml" in errors["broken_xml"]
    assert "texture_0.png" in errors["no_texture"]
    assert "clip range" in errors["huge"]
    assert "bad_json/object.json" in errors["bad_json"] and "invalid JSON" in errors["bad_json"]
    assert sorted(p.name for p in (out / "objects").iterdir()) == ["box_a", "cyl_a", "sph_a"]
    assert json.loads((out / "report.json").read_text())["objects_failed"] == 4
    assert RGBDDataset(out, "all").objects["object_id"].tolist() == ["box_a", "cyl_a", "sph_a"]


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
def test_full_or_read_only_disk_stops_cleanly_and_rerun_finishes(
    library, tmp_path, monkeypatch, code
):
    out = tmp_path / "data"
    real_write = generate._write_file
    calls = {"n": 0}

    def failing_write(path, data):
        calls["n"] += 1
        if calls["n"] > 60:  # the first object (~50 files) is written, the second is not
            raise OSError(code, "simulated disk failure", str(path))
        real_write(path, data)

    monkeypatch.setattr(generate, "_write_file", failing_write)
    with pytest.raises(RuntimeError, match=r"simulated disk failure.*rerun the same command"):
        generate_dataset(library, out, DatagenConfig(), SERIAL)
    visible = [p.name for p in (out / "objects").iterdir() if not p.name.startswith(".")]
    assert visible == ["box_a"] and not list((out / "objects").glob(".*"))
    monkeypatch.setattr(generate, "_write_file", real_write)
    report = generate_dataset(library, out, DatagenConfig(), SERIAL)
    assert (report["objects_skipped"], report["objects_done"]) == (1, 2)
    clean = tmp_path / "clean"
    generate_dataset(library, clean, DatagenConfig(), SERIAL)
    assert tree_bytes(out) == tree_bytes(clean)


def test_unwritable_output_is_a_clear_error(library, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RuntimeError, match="cannot write the dataset"):
        generate_dataset(library, blocker / "data", DatagenConfig(), SERIAL)
    with pytest.raises(FileNotFoundError, match="object library"):
        generate_dataset(tmp_path / "nothing", tmp_path / "data", DatagenConfig(), SERIAL)


def test_a_second_run_on_the_same_folder_is_refused(library, tmp_path):
    import fcntl

    out = tmp_path / "data"
    out.mkdir()
    with open(out / ".lock", "a+b") as held:  # what a running datagen holds
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(RuntimeError, match="another masslift datagen run"):
            generate_dataset(library, out, DatagenConfig(), SERIAL)
    assert not (out / "objects").exists()


def test_noise_is_seeded_and_kept_on_the_object(tmp_path, library_factory):
    lib = library_factory(tmp_path / "objects", (("box_a", "box", (0.12, 0.08, 0.2), 700.0),))
    # Without randomisation: the clean views are then the same views without noise.
    cfg = DatagenConfig(noise="kinect_v1", view_set="turntable", randomize=None)
    a, b = tmp_path / "a", tmp_path / "b"
    generate_dataset(lib, a, cfg, SERIAL)
    generate_dataset(lib, b, cfg, SERIAL)
    assert tree_bytes(a) == tree_bytes(b)
    clean = tmp_path / "clean"
    generate_dataset(lib, clean, replace(cfg, noise="none"), SERIAL)
    noisy_item, clean_item = RGBDDataset(a, "all")[1], RGBDDataset(clean, "all")[1]
    np.testing.assert_array_equal(noisy_item["mask"], clean_item["mask"])
    both = (noisy_item["depth_m"] > 0) & clean_item["mask"]
    assert (noisy_item["depth_m"][~clean_item["mask"]] == 0).all()
    assert 0.8 < both.sum() / clean_item["mask"].sum() < 1.0  # some dropout, mostly kept
    err = noisy_item["depth_m"][both] - clean_item["depth_m"][both]
    assert 0.0005 < np.median(np.abs(err)) < 0.01


def test_tabletop_scene_masks_only_the_object(tmp_path, library_factory):
    lib = library_factory(tmp_path / "objects", (("cyl_a", "cylinder", (0.04, 0.15), 1200.0),))
    out = tmp_path / "data"
    report = generate_dataset(lib, out, DatagenConfig(scene="tabletop", noise="none"), SERIAL)
    assert report["views_written"] == 5
    asset = ObjectAsset.load(lib / "cyl_a")
    from masslift.datagen.scene import build_scene, scene_table_top_z_m

    # The views are placed from the table's height before the object's scene is built.
    scene = build_scene(asset, mode="tabletop")
    assert scene_table_top_z_m("tabletop") == scene.table_top_z_m > 0
    assert scene_table_top_z_m("object") is None
    for item in RGBDDataset(out, "all"):
        mask, depth = item["mask"], item["depth_m"]
        assert 500 < mask.sum() < (depth > 0).sum() / 5  # the table fills most of the view
        pts = backproject(depth, item["K"], mask)
        T = item["T_obj_cam"]
        obj = pts @ T[:3, :3].T + T[:3, 3]
        assert (np.abs(obj) <= np.asarray(asset.dims_m) / 2 + 3e-3).all()


@pytest.mark.parametrize("scene", ["object", "tabletop"])
def test_renderer_warm_up_changes_no_byte_and_keeps_its_gl_context(library, tmp_path, scene):
    config = DatagenConfig(scene=scene, view_set="canonical")
    asset = ObjectAsset.load(library / "box_a")
    cold, warm = generate.RendererPool(), generate.RendererPool()
    try:
        generate.warm_up(warm, config)
        assert warm._renderer is not None  # the probe was drawn
        renderer = warm.get(generate.build_scene(asset, config.camera, scene).model, config.camera)
        generate.render_object(asset, tmp_path / "cold" / "box_a", config, cold)
        generate.render_object(asset, tmp_path / "warm" / "box_a", config, warm)
        assert warm.get(renderer.model, config.camera) is renderer  # one GL context throughout
    finally:
        cold.close()
        warm.close()
    assert tree_bytes(tmp_path / "cold") == tree_bytes(tmp_path / "warm")


def test_an_object_outside_every_view_is_recorded_as_failed(tmp_path, library_factory):
    # The visual mesh 5 m to the side of the object's frame, where the views look.
    lib = library_factory(tmp_path / "objects", (("off", "box", (0.05, 0.05, 0.05), 1000.0),))
    mjcf = lib / "off" / "object.xml"
    mjcf.write_text(
        mjcf.read_text().replace('<geom name="visual_0"', '<geom pos="5 0 0" name="visual_0"')
    )
    report = generate_dataset(lib, tmp_path / "data", DatagenConfig(view_set="canonical"), SERIAL)
    assert report["objects_done"] == 0
    (failure,) = report["failures"]
    assert "the object is not visible in view" in failure["error"]
