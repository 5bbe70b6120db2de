"""Domain randomisation at datagen time: seeded draws, bounds, recorded poses, and off = clean."""

import json
import math

import numpy as np
import pytest

from masslift.assets.object_asset import ObjectAsset
from masslift.cli import build_parser
from masslift.datagen.cli import config_from_args
from masslift.datagen.generate import DatagenConfig
from masslift.datagen.randomize import (
    MaterialDraw,
    RandomizeConfig,
    apply_lights,
    apply_materials,
    colour_matrix,
    draw_materials,
    draw_view,
    kelvin_to_rgb,
    light_rgb,
)
from masslift.datagen.reader import RGBDDataset
from masslift.datagen.run import RunOptions, generate_dataset
from masslift.datagen.scene import CAMERA_NAME, build_scene, scene_table_top_z_m
from masslift.datagen.views import TABLE_AZIMUTHS_V1_DEG, object_views, tabletop_views
from masslift.sensor.camera import KinectCamera, RGBDRenderer
from masslift.sensor.geometry import backproject

SERIAL = RunOptions(workers=1, progress=False)
# The Kinect at a quarter of its resolution: the same geometry, 16 times fewer pixels.
SMALL = KinectCamera(width_px=160, height_px=120, fx_px=147.0, fy_px=147.0, cx_px=80.0, cy_px=60.0)
BOX = (("box_a", "box", (0.12, 0.08, 0.2), 700.0),)


def _config(**kw) -> DatagenConfig:
    return DatagenConfig(**{"view_set": "canonical", "camera": SMALL, **kw})


def _tree_bytes(root):
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name not in ("report.json", ".lock")
    }


def _cameras(out, object_id):
    return json.loads((out / "objects" / object_id / "cameras.json").read_text())


def _angle_deg(R: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def test_warm_light_is_redder_than_cool_light_and_daylight_is_white():
    temperatures = np.linspace(2000.0, 10000.0, 41)
    rgb = np.array([kelvin_to_rgb(t) for t in temperatures])
    assert np.allclose(rgb.max(axis=1), 1.0) and (rgb >= 0).all()
    red_over_blue = rgb[:, 0] / np.maximum(rgb[:, 2], 1e-9)
    assert (np.diff(red_over_blue) < 0).all()  # the hotter, the bluer
    warm, day = kelvin_to_rgb(2700.0), kelvin_to_rgb(6500.0)
    assert warm[0] == 1.0 and warm[0] > warm[1] > warm[2] and warm[2] < 0.5
    assert (day > 0.95).all()
    # White balance removes the cast by its share: none, half, all of it.
    np.testing.assert_allclose(light_rgb(2700.0, 0.0), warm)
    assert light_rgb(2700.0, 0.5)[2] == pytest.approx(0.5 + 0.5 * warm[2])
    np.testing.assert_allclose(light_rgb(2700.0, 1.0), 1.0)
    with pytest.raises(ValueError, match="outside"):
        kelvin_to_rgb(500.0)


def test_colour_jitter_is_a_shade_of_the_same_colour():
    identity = MaterialDraw(0.0, 1.0, 1.0, 1.0, False)
    np.testing.assert_allclose(colour_matrix(identity), np.eye(3), atol=1e-12)
    # Hue turns about the grey axis (a third of a turn: red to green); grey only gets brighter.
    np.testing.assert_allclose(
        colour_matrix(MaterialDraw(120.0, 1.0, 1.0, 1.0, False)) @ [1, 0, 0], [0, 1, 0], atol=1e-12
    )
    M = colour_matrix(MaterialDraw(5.0, 0.9, 1.1, 1.0, False))
    np.testing.assert_allclose(M @ [0.4, 0.4, 0.4], [0.44, 0.44, 0.44], atol=1e-12)


def test_invalid_ranges_are_refused_by_name():
    with pytest.raises(ValueError, match="light_count"):
        RandomizeConfig(light_count=(0, 2))
    with pytest.raises(ValueError, match="light_temperature_k"):
        RandomizeConfig(light_temperature_k=(6500.0, 2700.0))
    with pytest.raises(ValueError, match="camera_rotation_deg"):
        RandomizeConfig(camera_rotation_deg=-1.0)
    with pytest.raises(ValueError, match="brightness_jitter"):
        RandomizeConfig(brightness_jitter=1.5)


def test_view_draws_repeat_for_a_seed_and_stay_in_their_ranges():
    cfg = RandomizeConfig()
    assert draw_view(cfg, 0, "obj", "top") == draw_view(cfg, 0, "obj", "top")
    others = [draw_view(cfg, 1, "obj", "top"), draw_view(cfg, 0, "obj2", "top"),
              draw_view(cfg, 0, "obj", "bottom")]  # fmt: skip
    assert all(d != draw_view(cfg, 0, "obj", "top") for d in others)
    counts = set()
    for i in range(200):
        d = draw_view(cfg, 0, f"obj_{i}", "front")
        counts.add(len(d.lights))
        assert cfg.light_diffuse[0] <= sum(light.diffuse for light in d.lights) + 1e-12
        assert sum(light.diffuse for light in d.lights) <= cfg.light_diffuse[1] + 1e-12
        assert cfg.light_ambient[0] <= d.ambient <= cfg.light_ambient[1]
        for light in d.lights:
            assert cfg.light_elevation_deg[0] <= light.elevation_deg <= cfg.light_elevation_deg[1]
            assert cfg.light_temperature_k[0] <= light.temperature_k <= cfg.light_temperature_k[1]
        assert np.linalg.norm(d.camera_offset_m) <= cfg.camera_offset_m
        assert 0 <= d.camera_rotation_deg <= cfg.camera_rotation_deg
        assert np.linalg.norm(d.camera_rotation_axis) == pytest.approx(1.0)
    assert counts == {1, 2, 3}


def test_lights_and_materials_are_set_in_the_scene_without_touching_alpha(
    library, textured_factory
):
    cfg = RandomizeConfig()
    plain = ObjectAsset.load(library / "sph_a")
    textured = ObjectAsset.load(textured_factory(library / "tex_box"))
    fixed = build_scene(plain)
    assert [fixed.model.light(i).name for i in range(fixed.model.nlight)] == ["light_0", "light_1"]
    assert len(fixed.light_slots) == 0
    scene = build_scene(plain, light_slots=cfg.light_slots)
    assert len(scene.light_slots) == 3 and not scene.model.light_active.any()
    draw = next(d for i in range(50) if len((d := draw_view(cfg, 0, "x", str(i))).lights) == 2)
    apply_lights(scene, draw)
    assert scene.model.light_active.tolist() == [1, 1, 0]
    np.testing.assert_allclose(
        scene.model.light_diffuse[0], draw.lights[0].diffuse * np.asarray(draw.lights[0].rgb),
        rtol=1e-6,
    )  # fmt: skip
    for asset in (plain, textured):
        scene = build_scene(asset)
        before_rgba, before_tex = scene.model.mat_rgba.copy(), scene.model.tex_data.copy()
        draws = draw_materials(cfg, 0, asset.id, scene)
        assert draws == draw_materials(cfg, 0, asset.id, scene)
        apply_materials(scene, draws)
        after = scene.model.mat_rgba
        np.testing.assert_array_equal(after[:, 3], before_rgba[:, 3])  # alpha: the material's
        if next(iter(draws.values())).textured:  # the texture carries the colour, rgba is white
            np.testing.assert_array_equal(after, before_rgba)
            change = np.abs(scene.model.tex_data.astype(int) - before_tex.astype(int))
            assert 0 < change.max() <= 80
        else:
            assert 0 < np.abs(after - before_rgba).max() < 0.15


def test_a_seed_gives_the_same_bytes_and_another_seed_another_randomisation(
    tmp_path, library_factory, textured_factory
):
    lib = library_factory(tmp_path / "objects", BOX)
    textured_factory(lib / "tex_box")
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        generate_dataset(lib, tmp_path / name, _config(seed=seed, noise="none"), SERIAL)
        runs[name] = _tree_bytes(tmp_path / name)
    assert runs["a"] == runs["b"]
    for object_id in ("box_a", "tex_box"):
        a, c = _cameras(tmp_path / "a", object_id), _cameras(tmp_path / "c", object_id)
        assert a["randomization"] != c["randomization"]
        assert a["views"]["top"]["randomization"] != c["views"]["top"]["randomization"]
        rgb = f"objects/{object_id}/rgb_top.png"
        assert runs["a"][rgb] != runs["c"][rgb]


def test_without_randomisation_the_views_are_those_of_the_plain_scene(tmp_path, library_factory):
    lib = library_factory(tmp_path / "objects", BOX)
    out = tmp_path / "off"
    generate_dataset(lib, out, _config(randomize=None, noise="none"), SERIAL)
    cameras = _cameras(out, "box_a")
    assert "randomization" not in cameras
    assert not any("randomization" in v for v in cameras["views"].values())
    # The reference: the scene and renderer alone, at the nominal poses.
    asset = ObjectAsset.load(lib / "box_a")
    scene = build_scene(asset, SMALL)
    views = object_views(asset.dims_m, "canonical", znear_m=SMALL.znear_m)
    with RGBDRenderer(scene.model, SMALL) as renderer:
        frames = renderer.render_views(scene.data, CAMERA_NAME, [v.T_ref_cam for v in views])
    by_view = {item["view"]: item for item in RGBDDataset(out, "all")}
    for view, frame in zip(views, frames, strict=True):
        item = by_view[view.name]
        np.testing.assert_array_equal(item["rgb"], frame.rgb)
        np.testing.assert_array_equal(item["depth_m"], frame.depth_m)
        np.testing.assert_array_equal(item["mask"], frame.mask)
        np.testing.assert_array_equal(item["T_obj_cam"], view.T_ref_cam)
    # With randomisation the same views look different.
    on = tmp_path / "on"
    generate_dataset(lib, on, _config(noise="none"), SERIAL)
    item = next(i for i in RGBDDataset(on, "all") if i["view"] == "front")
    assert not np.array_equal(item["rgb"], by_view["front"]["rgb"])


@pytest.mark.parametrize("scene_mode", ["object", "tabletop"])
def test_jittered_poses_are_recorded_within_bounds_and_match_the_depth(
    tmp_path, library_factory, scene_mode
):
    # A large jitter, so that a pose recorded without it would miss the surface by centimetres.
    cfg = RandomizeConfig(camera_offset_m=0.05, camera_rotation_deg=5.0)
    lib = library_factory(tmp_path / "objects", BOX)
    out = tmp_path / "data"
    config = _config(scene=scene_mode, noise="none", randomize=cfg)
    generate_dataset(lib, out, config, SERIAL)
    asset = ObjectAsset.load(lib / "box_a")
    half = np.asarray(asset.dims_m) / 2
    cameras = _cameras(out, "box_a")
    T_obj_world = np.linalg.inv(np.asarray(cameras["T_world_obj"]))
    if scene_mode == "tabletop":
        nominal = tabletop_views(scene_table_top_z_m("tabletop", SMALL), asset.dims_m[2])
    else:
        nominal = object_views(asset.dims_m, "canonical", znear_m=SMALL.znear_m)
    nominal = {v.name: T_obj_world @ v.T_ref_cam for v in nominal}
    items = list(RGBDDataset(out, "all"))
    assert {item["view"] for item in items} == set(nominal)
    for item in items:
        T, T_nominal = item["T_obj_cam"], nominal[item["view"]]
        draw = cameras["views"][item["view"]]["randomization"]
        offset = T[:3, 3] - T_nominal[:3, 3]  # object and reference frames share their axes
        np.testing.assert_allclose(offset, draw["camera_offset_m"], atol=1e-12)
        assert 1e-4 < np.linalg.norm(offset) <= cfg.camera_offset_m + 1e-12
        turn = _angle_deg(T_nominal[:3, :3].T @ T[:3, :3])
        assert turn == pytest.approx(draw["camera_rotation_deg"], abs=1e-6)
        assert turn <= cfg.camera_rotation_deg + 1e-6
        # Through the recorded pose, every object pixel lands on a face of the box.
        pts = backproject(item["depth_m"], item["K"], item["mask"])
        obj = pts @ T[:3, :3].T + T[:3, 3]
        to_face = np.abs(np.max(np.abs(obj) - half, axis=1))
        assert len(obj) > 50 and to_face.max() < 2e-3


def test_other_randomisation_settings_render_again(tmp_path, library_factory):
    other = RandomizeConfig(camera_offset_m=0.01)
    fingerprints = {
        DatagenConfig().fingerprint(),
        DatagenConfig(randomize=None).fingerprint(),
        DatagenConfig(randomize=other).fingerprint(),
        DatagenConfig(noise="none").fingerprint(),
        DatagenConfig(scene="tabletop").fingerprint(),
        DatagenConfig(scene="tabletop", table_azimuths_deg=(0.0, 90.0)).fingerprint(),
    }
    assert len(fingerprints) == 6
    # Object views have no turns: the turns do not change their fingerprint. Tabletop
    # datasets record theirs, the mass protocols' +-30 deg included.
    object_only = DatagenConfig(table_azimuths_deg=(0.0, 90.0))
    assert object_only.fingerprint() == DatagenConfig().fingerprint()
    protocol_turns = DatagenConfig(scene="tabletop", table_azimuths_deg=TABLE_AZIMUTHS_V1_DEG)
    assert protocol_turns.to_json_dict()["table_azimuths_deg"] == list(TABLE_AZIMUTHS_V1_DEG)
    assert protocol_turns.fingerprint() != DatagenConfig(scene="tabletop").fingerprint()
    with pytest.raises(ValueError, match="table_azimuths_deg"):
        DatagenConfig(table_azimuths_deg=(0.0, 0.0))
    lib = library_factory(tmp_path / "objects", BOX)
    out = tmp_path / "data"
    assert generate_dataset(lib, out, _config(), SERIAL)["objects_done"] == 1
    assert generate_dataset(lib, out, _config(), SERIAL)["objects_skipped"] == 1
    with pytest.raises(ValueError, match=r"other options \(randomize\)"):
        generate_dataset(lib, out, _config(randomize=other), SERIAL)
    (out / "dataset.json").unlink()  # even then, the finished object does not count as done
    again = generate_dataset(lib, out, _config(randomize=other), SERIAL)
    assert (again["objects_done"], again["objects_skipped"]) == (1, 0)
    views = _cameras(out, "box_a")["views"].values()  # drawn with the new settings
    assert all(np.linalg.norm(v["randomization"]["camera_offset_m"]) <= 0.01 for v in views)


def test_training_sets_are_randomised_and_noisy_unless_switched_off():
    parser = build_parser()
    base = ["datagen", "--objects", "o", "--out", "d"]
    default = config_from_args(parser.parse_args(base))
    assert default.randomize == RandomizeConfig() and default.noise == "kinect_v1"
    assert default == DatagenConfig()
    clean = config_from_args(parser.parse_args([*base, "--no-randomize", "--noise", "none"]))
    assert clean.randomize is None and clean.noise == "none"
