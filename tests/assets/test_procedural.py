import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco
import numpy as np
import pytest
import trimesh

from masslift.assets.massprops import check_inertia
from masslift.assets.object_asset import ObjectAsset
from masslift.assets.object_spec import load_object_spec
from masslift.assets.procedural import (
    CATEGORIES,
    HARD_CATEGORIES,
    HOUSEHOLD_CATEGORIES,
    MASS_RANGE_KG,
    PRESETS,
    build_procedural,
    design_mass_kg,
    object_id,
    sample_design,
)
from masslift.assets.procedural_design import (
    collision_hulls,
    design_bounds,
    design_solids,
    solid_mesh,
)

N_OBJECTS = 50
SEED = 7
# Per-category limits (mass kg, largest side m) that a real object of the category respects.
PLAUSIBLE = {
    "box": ((0.005, 5.0), 0.31),
    "can": ((0.008, 1.5), 0.20),
    "bottle": ((0.015, 3.5), 0.36),
    "jar": ((0.03, 2.5), 0.18),
    "mug": ((0.04, 1.5), 0.15),
    "cup": ((0.003, 1.2), 0.16),
    "bowl": ((0.02, 2.5), 0.25),
    "plate": ((0.005, 1.5), 0.27),
    "book": ((0.05, 3.5), 0.31),
    "ball": ((0.005, 1.0), 0.095),
    "block": ((0.005, 2.5), 0.16),
    "tool": ((0.05, 2.0), 0.38),
    "tube": ((0.005, 1.5), 0.36),
    "candle": ((0.005, 2.0), 0.32),
    "vase": ((0.1, 5.0), 0.36),
}


# ---------------------------------------------------------------- independent closed forms


def frustum_volume(h, r0, r1):
    return math.pi / 3 * h * (r0 * r0 + r0 * r1 + r1 * r1)


def closed_form_volume_m3(shape, g):
    """Volume of one part from its design numbers alone (no meshes)."""
    if shape == "revolved":
        lv = g["levels"]
        return sum(
            frustum_volume(z1 - z0, ro0, ro1) - frustum_volume(z1 - z0, ri0, ri1)
            for (z0, ri0, ro0), (z1, ri1, ro1) in zip(lv[:-1], lv[1:], strict=True)
        )
    if shape == "box":
        return float(np.prod(np.subtract(g["hi"], g["lo"])))
    if shape == "sphere":
        return 4 / 3 * math.pi * (g["r_out"] ** 3 - g["r_in"] ** 3)
    if shape == "arc":
        return (
            (g["phi1"] - g["phi0"]) / 2 * (g["r_out"] ** 2 - g["r_in"] ** 2) * 2 * g["half_width"]
        )
    raise AssertionError(shape)


def closed_form_mass_kg(parts):
    return sum(p["density_kg_m3"] * closed_form_volume_m3(p["shape"], p["geometry"]) for p in parts)


HEADLINE_PARTS = {
    "can": ("body",),
    "tube": ("body",),
    "block": ("body",),
    "box": ("bottom", "top", "left", "right", "front", "back"),
    "ball": ("body",),
    "candle": ("body",),
    "mug": ("body", "handle"),
    "book": ("spine", "back_cover", "front_cover", "pages"),
}


def headline_body_volume_m3(category, params):
    """Textbook formula of the body (not contents, caps or labels) from the headline numbers."""
    p = params
    if category == "can":
        R, H, t, te = p["radius_m"], p["height_m"], p["wall_m"], p["end_m"]
        return math.pi * R**2 * H - math.pi * (R - t) ** 2 * (H - 2 * te)
    if category == "tube":
        return math.pi * (p["radius_m"] ** 2 - (p["radius_m"] - p["wall_m"]) ** 2) * p["length_m"]
    if category == "block":
        return float(np.prod(p["size_m"]))
    if category == "box":
        X, Y, Z = p["size_m"]
        t = p["wall_m"]
        return X * Y * Z - (X - 2 * t) * (Y - 2 * t) * (Z - 2 * t)
    if category == "ball":
        return 4 / 3 * math.pi * (p["radius_m"] ** 3 - p["inner_radius_m"] ** 3)
    if category == "candle":
        return frustum_volume(p["height_m"], p["radius_m"], p["taper"] * p["radius_m"])
    if category == "mug":
        R, H, t, tb, h = p["radius_m"], p["height_m"], p["wall_m"], p["bottom_m"], p["handle"]
        cup = math.pi * R**2 * tb + math.pi * (R**2 - (R - t) ** 2) * (H - tb)
        return cup + math.pi / 2 * (h["r_out"] ** 2 - h["r_in"] ** 2) * 2 * h["half_width"]
    if category == "book":
        H, W, T, tc, ov = (p[k] for k in ("height_m", "width_m", "thickness_m", "cover_m",
                                          "overhang_m"))  # fmt: skip
        covers = tc * T * H + 2 * (W - tc) * tc * H
        return covers + (W - tc - ov) * (T - 2 * tc) * (H - 2 * ov)
    raise AssertionError(category)


# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """50 procedural objects over all categories, built once for this module (~10-20 s)."""
    root = tmp_path_factory.mktemp("procedural")
    return [build_procedural(i, SEED, root) for i in range(N_OBJECTS)]


def designs_per_category(n, seed=0):
    rng = np.random.default_rng(seed)
    return {c: [sample_design(c, rng) for _ in range(n)] for c in CATEGORIES}


# ---------------------------------------------------------------- tests


def test_categories():
    assert len(CATEGORIES) >= 12 and len(set(CATEGORIES)) == len(CATEGORIES)
    for required in ("box", "can", "bottle", "jar", "mug", "cup", "bowl", "plate", "book",
                     "ball", "block", "tool", "tube"):  # fmt: skip
        assert required in CATEGORIES


def test_fifty_objects_build_compile_and_carry_their_mass(library):
    assert {a.category for a in library} == set(CATEGORIES)
    for i, a in enumerate(library):
        assert a.id == object_id(SEED, i, a.category) and a.folder.name == a.id
        assert a.source == "procedural" and a.decomposition == "exact-convex-parts"
        model = mujoco.MjModel.from_xml_path(str(a.mjcf_path))
        assert model.body("object").mass[0] == pytest.approx(a.mass_kg, rel=1e-6)
        check_inertia(np.asarray(a.inertia_kgm2), a.id)
        assert MASS_RANGE_KG[0] <= a.mass_kg <= MASS_RANGE_KG[1]
        assert 0.01 <= max(a.dims_m) <= 0.40
        # Object frame: centred on the bounding box.
        lo = np.min([trimesh.load(a.folder / f, process=False).bounds[0]
                     for f in a.visual_meshes], axis=0)  # fmt: skip
        np.testing.assert_allclose(lo, -np.asarray(a.dims_m) / 2, atol=1e-6)
        # Every grasp the generator advertises fits the 9 cm gripper.
        assert a.provenance["params"]["grasp_width_m"] <= 0.09
        # Visual geoms carry neither mass nor contacts; collision geoms are convex meshes.
        for g in range(model.ngeom):
            if model.geom_group[g] == 2:
                assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
        hull = trimesh.load(a.folder / a.collision_meshes[0], process=False)
        assert hull.is_convex


def test_mass_equals_closed_form_for_every_object(library):
    for a in library:
        parts = a.provenance["parts"]
        # The recorded geometry is rounded to 10 digits (assets.writer.round_sig), and thin
        # walls amplify that in outer - inner volumes: 1e-7 bounds it.
        assert a.mass_kg == pytest.approx(closed_form_mass_kg(parts), rel=1e-7), a.id
        # Per part too: the PartRecords are the parts' volume x density.
        for rec, p in zip(a.parts, parts, strict=True):
            assert rec.volume_m3 == pytest.approx(
                closed_form_volume_m3(p["shape"], p["geometry"]), rel=1e-7
            )
            # Each of the three is written at 10 significant digits (assets.writer.round_sig).
            assert rec.mass_kg == pytest.approx(rec.volume_m3 * rec.density_kg_m3, rel=1e-9)


@pytest.mark.parametrize("category", CATEGORIES)
def test_mass_is_volume_times_density_per_category(category):
    rng = np.random.default_rng(100 + CATEGORIES.index(category))
    for _ in range(3):
        design = sample_design(category, rng)
        parts = [{"density_kg_m3": p.density_kg_m3, "shape": p.shape, "geometry": p.geometry}
                 for p in design.parts]  # fmt: skip
        assert design_mass_kg(design) == pytest.approx(closed_form_mass_kg(parts), rel=1e-9)
        if category in HEADLINE_PARTS:
            expected = headline_body_volume_m3(category, design.params)
            body = [p for p in design.parts if p.name in HEADLINE_PARTS[category]]
            assert len(body) == len(HEADLINE_PARTS[category])
            got = sum(closed_form_volume_m3(p.shape, p.geometry) for p in body)
            assert got == pytest.approx(expected, rel=1e-9)


def test_parts_do_not_overlap():
    """Coaxial revolved parts occupy disjoint radial intervals at every height; boxes are disjoint."""
    for category, designs in designs_per_category(4, seed=5).items():
        for d in designs:
            revolved = [p for p in d.parts if p.shape == "revolved"]
            by_axis = {}
            for p in revolved:
                key = (p.geometry["axis"], p.geometry["origin"])
                by_axis.setdefault(key, []).append(p.geometry["levels"])
            for parts in by_axis.values():
                zs = sorted({lv[0] for levels in parts for lv in levels})
                for za, zb in zip(zs[:-1], zs[1:], strict=True):
                    zm = (za + zb) / 2
                    spans = []
                    for levels in parts:
                        for (z0, ri0, ro0), (z1, ri1, ro1) in zip(
                            levels[:-1], levels[1:], strict=True
                        ):
                            if z0 <= zm <= z1 and z1 > z0:
                                f = (zm - z0) / (z1 - z0)
                                spans.append((ri0 + f * (ri1 - ri0), ro0 + f * (ro1 - ro0)))
                    spans.sort()
                    for (_, hi), (lo, _) in zip(spans[:-1], spans[1:], strict=True):
                        assert lo >= hi - 1e-12, (category, zm, spans)
            boxes = [p.geometry for p in d.parts if p.shape == "box"]
            for i, a in enumerate(boxes):
                for b in boxes[i + 1 :]:
                    overlap = np.minimum(a["hi"], b["hi"]) - np.maximum(a["lo"], b["lo"])
                    assert np.any(overlap <= 1e-12), (category, a, b)
            # A mug handle and a tool head touch the rest only on a plane x = const.
            named = {p.name: p for p in d.parts}
            for left, right in (("body", "handle"), ("handle", "head")):
                if left in named and right in named and category in ("mug", "tool"):
                    gap = (
                        solid_mesh(named[right]).bounds[0][0] - solid_mesh(named[left]).bounds[1][0]
                    )
                    assert gap >= -1e-12, (category, gap)


def test_collision_hulls_convex_and_outer_surface_exact():
    for category, designs in designs_per_category(2, seed=9).items():
        for d in designs:
            hulls = collision_hulls(d)
            assert hulls and all(h.is_convex and h.is_watertight for h in hulls), category
            solids = design_solids(d)
            body = [s for s, p in zip(solids, d.parts, strict=True) if not p.contents]
            hb = np.stack([np.min([h.bounds[0] for h in hulls], 0),
                           np.max([h.bounds[1] for h in hulls], 0)])  # fmt: skip
            np.testing.assert_allclose(hb, design_bounds(body), atol=1e-9, err_msg=category)
            # Hulls cover the body: thickened/merged walls and envelopes only add volume.
            assert sum(h.volume for h in hulls) >= sum(s.mesh.volume for s in body) * (1 - 1e-9)


def test_thin_walls_are_thickened_for_collision_only():
    rng = np.random.default_rng(4)
    cups = [d for d in (sample_design("cup", rng) for _ in range(30)) if d.material == "paper"]
    assert cups
    d = cups[0]
    body = design_solids(d)[0]
    hull_volume = sum(h.volume for h in collision_hulls(d))
    assert d.wall_thickness_m < 0.001 and hull_volume > 2 * body.mesh.volume


def test_filled_containers_have_contents_inside():
    rng = np.random.default_rng(8)
    seen = set()
    for category in ("bottle", "can", "jar", "mug", "cup", "box"):
        for _ in range(12):
            d = sample_design(category, rng)
            contents = [p for p in d.parts if p.contents]
            if not contents:
                assert d.fill_fraction == 0.0
                continue
            seen.add(category)
            assert 0 < d.fill_fraction < 1 and contents[0].material != d.material
            solids = design_solids(d)
            inner = design_bounds([s for s, p in zip(solids, d.parts, strict=True) if p.contents])
            outer = design_bounds(
                [s for s, p in zip(solids, d.parts, strict=True) if not p.contents]
            )
            assert np.all(inner[0] >= outer[0] - 1e-12) and np.all(inner[1] <= outer[1] + 1e-12)
    assert seen == {"bottle", "can", "jar", "mug", "cup", "box"}


def test_deterministic_bytes(tmp_path):
    for index in (2, 4, 9):  # bottle (label, liquid), mug (handle), ball
        a = build_procedural(index, 3, tmp_path / "a")
        b = build_procedural(index, 3, tmp_path / "b")
        names = sorted(p.name for p in a.folder.iterdir())
        assert names == sorted(p.name for p in b.folder.iterdir())
        assert any(n.endswith(".png") for n in names)
        for name in names:
            assert (a.folder / name).read_bytes() == (b.folder / name).read_bytes(), name
    c = build_procedural(2, 4, tmp_path / "c")
    assert c.mass_kg != a.mass_kg or c.dims_m != a.dims_m


def test_sample_design_is_pure_and_seeded():
    d1 = sample_design("jar", np.random.default_rng(42))
    d2 = sample_design("jar", np.random.default_rng(42))
    assert d1 == d2
    assert sample_design("jar", np.random.default_rng(43)) != d1


def test_category_argument_and_bad_input(tmp_path):
    explicit = build_procedural(5, 1, tmp_path / "x", category=CATEGORIES[5])
    implicit = build_procedural(5, 1, tmp_path / "y")
    assert explicit.to_json_dict() == implicit.to_json_dict()
    with pytest.raises(ValueError, match="unknown procedural category 'spoon'"):
        build_procedural(0, 0, tmp_path, category="spoon")
    with pytest.raises(ValueError, match="index must be a non-negative integer"):
        build_procedural(-1, 0, tmp_path)
    assert ObjectAsset.load(explicit.folder).mass_kg == explicit.mass_kg


def test_per_category_ranges_and_distribution_table():
    rows = []
    for category, designs in designs_per_category(6, seed=1).items():
        (m_lo, m_hi), side = PLAUSIBLE[category]
        masses, dims = [], []
        for d in designs:
            solids = design_solids(d)
            b = design_bounds(solids)
            masses.append(sum(s.mesh.volume * s.density_kg_m3 for s in solids))
            dims.append(b[1] - b[0])
            assert m_lo <= masses[-1] <= m_hi, (category, masses[-1])
            assert max(dims[-1]) <= side, (category, dims[-1])
            assert d.params["grasp_width_m"] <= 0.09
        dims = np.array(dims) * 100
        rows.append(
            f"{category:7s} {min(masses) * 1e3:8.1f} {np.median(masses) * 1e3:8.1f} "
            f"{max(masses) * 1e3:8.1f}   {dims.max(axis=1).min():5.1f} "
            f"{np.median(dims.max(axis=1)):5.1f} {dims.max():5.1f}"
        )
    print("\ncategory  mass g: min   median      max   largest side cm: min median max")
    print("\n".join(rows))


def test_objects_rest_on_a_plane(library):
    """Collision hulls hold the object up: dropped from 1 cm, it rests on its bottom."""
    for a in library[:15]:
        if a.category in ("ball",):
            continue
        spec = mujoco.MjSpec()
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
        frame = spec.worldbody.add_frame(pos=[0, 0, a.dims_m[2] / 2 + 0.01])
        frame.attach_body(load_object_spec(a).body("object"), "obj/", "")
        model = spec.compile()
        data = mujoco.MjData(model)
        for _ in range(250):
            mujoco.mj_step(model, data)
        z = data.body("obj/object").xpos[2]
        assert z == pytest.approx(a.dims_m[2] / 2, abs=0.004), a.id


# Real objects of the hard preset's own categories: (mass kg, largest side m).
HARD_PLAUSIBLE = {
    "knife": ((0.03, 0.3), 0.34),
    "scissors": ((0.03, 0.25), 0.25),
    "cutting_board": ((0.15, 2.5), 0.39),
    "wrench": ((0.02, 0.4), 0.30),
    "pan": ((0.3, 3.2), 0.40),
    "egg": ((0.04, 0.09), 0.07),
    "fruit": ((0.04, 0.4), 0.10),
}


def test_hard_preset_builds_its_fixed_mix_and_leaves_the_default_alone(tmp_path):
    mix = PRESETS["hard"]
    assert mix == HARD_CATEGORIES and set(HARD_PLAUSIBLE) <= set(mix)
    built = [build_procedural(i, 0, tmp_path / "hard", preset="hard") for i in range(len(mix))]
    assert [a.category for a in built] == list(mix)
    for i, a in enumerate(built):
        assert a.id == object_id(0, i, a.category, "hard") and a.id.startswith("hard_0_")
        assert a.provenance["preset"] == "hard"
        model = mujoco.MjModel.from_xml_path(str(a.mjcf_path))
        assert model.body("object").mass[0] == pytest.approx(a.mass_kg, rel=1e-6)
        # 10-digit geometry, amplified by thin walls (see test_mass_equals_closed_form_...).
        assert a.mass_kg == pytest.approx(closed_form_mass_kg(a.provenance["parts"]), rel=1e-7)
    # The default library's objects are what they were: same ids, same generator stream.
    assert build_procedural(0, 0, tmp_path / "default").id == "proc_0_00000_box"
    with pytest.raises(ValueError, match="unknown procedural preset 'easy'"):
        build_procedural(0, 0, tmp_path, preset="easy")


@pytest.mark.parametrize("category", sorted(HARD_PLAUSIBLE))
def test_hard_categories_have_real_masses_and_sizes(category):
    (m_lo, m_hi), side = HARD_PLAUSIBLE[category]
    rng = np.random.default_rng(5)
    for _ in range(8):
        design = sample_design(category, rng)
        parts = [{"density_kg_m3": p.density_kg_m3, "shape": p.shape, "geometry": p.geometry}
                 for p in design.parts]  # fmt: skip
        mass = closed_form_mass_kg(parts)
        assert design_mass_kg(design) == pytest.approx(mass, rel=1e-9)
        b = design_bounds(design_solids(design))
        assert m_lo <= mass <= m_hi and max(b[1] - b[0]) <= side, (category, mass, b)
        assert b[0][2] == pytest.approx(0.0, abs=1e-9)  # lying on the table


def test_produce_and_eggs_carry_measured_crush_forces():
    rng = np.random.default_rng(0)
    eggs = [sample_design("egg", rng).crush_force_n for _ in range(20)]
    assert 30.0 <= min(eggs) and max(eggs) <= 45.0
    fruit = [sample_design("fruit", rng) for _ in range(40)]
    for d in fruit:
        lo, hi = {"tomato": (15, 30), "apple": (40, 80), "orange": (50, 90)}[d.params["kind"]]
        assert lo <= d.crush_force_n <= hi and d.material == d.params["kind"]
    assert {d.params["kind"] for d in fruit} == {"tomato", "apple", "orange"}


def test_household_preset_adds_soft_fruit_and_jugs_to_the_hard_mix(tmp_path):
    mix = PRESETS["household"]
    assert mix == HOUSEHOLD_CATEGORIES and mix[: len(HARD_CATEGORIES)] == HARD_CATEGORIES
    assert mix[len(HARD_CATEGORIES) :] == ("soft_fruit", "jug")
    for i in (len(mix) - 2, len(mix) - 1):
        a = build_procedural(i, 0, tmp_path, preset="household")
        assert a.id == object_id(0, i, a.category, "household") and a.category == mix[i]
        model = mujoco.MjModel.from_xml_path(str(a.mjcf_path))
        assert model.body("object").mass[0] == pytest.approx(a.mass_kg, rel=1e-6)


def test_soft_fruit_bruise_below_and_full_jugs_need_more_than_a_common_grip():
    rng = np.random.default_rng(0)
    fruit = [sample_design("soft_fruit", rng) for _ in range(30)]
    for d in fruit:
        lo, hi = {"peach": (8.9, 13.3), "nectarine": (8.9, 13.3), "pear": (8.9, 17.8)}[
            d.params["kind"]
        ]
        assert lo <= d.crush_force_n <= hi and d.material == d.params["kind"]
        assert 0.05 <= design_mass_kg(d) <= 0.4
    jugs = [sample_design("jug", rng) for _ in range(30)]
    for d in jugs:
        mass = design_mass_kg(d)
        hold_n = mass * 9.81 / (2 * d.friction)  # the friction bound of a two-pad grasp
        assert 0.8 <= mass <= 4.5 and d.fill_fraction >= 0.85
        # Sealed and full, it takes the oracle controller's squeeze (s = 2, mu_hat = 0.4).
        assert hold_n > 10.0 and d.crush_force_n > 2 * mass * (9.81 + 0.5) / (2 * 0.4)
    # No force between the two holds both: the heaviest jug needs more than any fruit takes.
    heavy = max(design_mass_kg(d) * 9.81 / (2 * d.friction) for d in jugs)
    assert heavy > max(d.crush_force_n for d in fruit)


def test_a_mass_range_restricts_the_library_from_the_same_stream(tmp_path):
    household = [
        build_procedural(i, 2, tmp_path / "h", mass_range_kg=(0.02, 1.2)) for i in range(15)
    ]
    assert all(0.02 <= a.mass_kg <= 1.2 for a in household)
    assert household[0].provenance["mass_range_kg"] == [0.02, 1.2]
    again = build_procedural(4, 2, tmp_path / "again", mass_range_kg=(0.02, 1.2))
    assert again.to_json_dict() == household[4].to_json_dict()  # deterministic
    for bad in ((0.001, 1.0), (1.0, 0.5), (0.1, 9.0)):
        with pytest.raises(ValueError, match="mass_range_kg"):
            build_procedural(0, 0, tmp_path / "bad", mass_range_kg=bad)
