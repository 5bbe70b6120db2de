"""bench mass-size: effective densities, dropped annotation rows and outside shares, by hand."""

import csv
import json
import math

import pytest

from masslift.benchmarks.mass_size import (
    SizedObject,
    library_labels,
    read_annotations,
    read_library,
    run_mass_size,
)
from masslift.fileio import atomic_write_json

COLUMNS = ["fullId", "category", "up", "front", "unit", "aligned.dims", "weight", "name"]
BOX_CM = "10\\,20\\,10"  # (right, up, depth) cm: a 0.1 x 0.1 x 0.2 m box, 0.002 m^3
BOX_M3 = 0.002
REAL_BOTTLE_RHO = (150.0, 500.0, 2200.0, 2500.0, 3000.0)  # median 2200
PROC_BOTTLE_RHO = tuple(100.0 * (k + 1) for k in range(21))  # p5 200, median 1100, p95 2000


def _row(i, category, dims=BOX_CM, weight=""):
    return {"fullId": f"wss.r{i}", "category": category, "up": "0\\,0\\,1", "front": "",
            "unit": "0.01", "aligned.dims": dims, "weight": weight, "name": ""}  # fmt: skip


def _write_csv(path, rows, columns=COLUMNS):
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return path


@pytest.fixture
def metadata(tmp_path):
    tokens = ["Bottle,WineBottle", "BeerBottle,_Tag", "_Tag,DrinkBottle", "Bottle", "Bottle"]
    rows = [_row(i, t, weight=str(rho * BOX_M3)) for i, (t, rho) in
            enumerate(zip(tokens, REAL_BOTTLE_RHO, strict=True))]  # fmt: skip
    rows += [
        _row(10, "Bottle"),  # no weight
        _row(11, "Bottle", weight="0"),  # weight not positive
        _row(12, "Bottle", dims="", weight="1"),  # no dims
        _row(13, "Bottle", dims="10\\,0\\,10", weight="1"),  # dims not positive
        _row(14, "Bottle", dims="10\\,70\\,10", weight="1"),  # 0.7 m tall: not graspable
        _row(20, "Chair", weight="5"),  # unmapped
        _row(21, "FoodItem,Plate", weight="1"),  # food on a plate: excluded from plate
        _row(22, "Bowl,Plate", weight="0.4"),  # first category decides: bowl
        _row(23, "Lamp,Bowl,Plate", weight="0.4"),  # undecided: dropped as ambiguous
        _row(24, "Plate,_Tag", dims="20\\,2\\,20", weight="0.8"),  # 0.2 x 0.2 x 0.02 m
    ]
    return _write_csv(tmp_path / "metadata.csv", rows)


def _write_object(folder, category, dims_m, mass_kg):
    # The fields ObjectAsset.load checks; no meshes (the bench reads object.json only).
    record = {"id": folder.name, "source": "procedural", "category": category,
              "material": "glass", "mass_kg": mass_kg, "dims_m": list(dims_m), "friction": 0.5,
              "volume_m3": 1e-4, "com_m": [0, 0, 0],
              "inertia_kgm2": [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-4]], "crush_force_n": 100,
              "visual_meshes": ["visual_0.obj"], "collision_meshes": ["hull_0.obj"],
              "decomposition": "exact-convex-parts"}  # fmt: skip
    atomic_write_json(folder / "object.json", record)


@pytest.fixture
def library(tmp_path):
    root = tmp_path / "before"
    for k, rho in enumerate(PROC_BOTTLE_RHO):
        _write_object(root / f"b{k:02d}", "bottle", (0.1, 0.1, 0.2), rho * BOX_M3)
    _write_object(root / "f0", "fruit", (0.07, 0.07, 0.07), 0.2)
    _write_object(root / "p0", "plate", (0.25, 0.25, 0.02), 0.5)
    return root


def test_effective_density_is_mass_over_box_volume():
    o = SizedObject("x", "bottle", 2.0, (0.1, 0.2, 0.5))
    assert o.box_volume_m3 == pytest.approx(0.01)
    assert o.density_kg_m3 == pytest.approx(200.0)


def test_annotation_rows_kept_and_dropped(metadata):
    objects, counts = read_annotations(metadata)
    bottles = [o for o in objects if o.category == "bottle"]
    assert [o.density_kg_m3 for o in bottles] == pytest.approx(REAL_BOTTLE_RHO)
    assert bottles[0].dims_m == pytest.approx((0.1, 0.1, 0.2))  # cm, (right, up, depth)
    assert counts["bottle"] == {"matched": 10, "kept": 5, "no weight": 1,
                                "weight not positive": 1, "no dims": 1, "dims not positive": 1,
                                "largest side > 0.6 m": 1}  # fmt: skip
    assert counts["bowl"] == {"matched": 1, "kept": 1}
    assert counts["plate"] == {"matched": 1, "kept": 1}  # the FoodItem plate is not a plate
    assert counts["ambiguous"] == {"dropped": 1}
    plate = next(o for o in objects if o.category == "plate")
    assert plate.density_kg_m3 == pytest.approx(0.8 / (0.2 * 0.2 * 0.02))


def test_outside_shares_and_outputs(metadata, library, tmp_path):
    out = tmp_path / "out"
    result = run_mass_size([library], metadata, out, command=["masslift", "test"])
    bottle = result["results"]["categories"]["bottle"]
    assert bottle["shapenetsem"]["n"] == 5
    assert bottle["shapenetsem"]["median"] == pytest.approx(2200.0)
    proc = bottle["libraries"]["before"]
    assert proc["n"] == 21
    assert (proc["p10"], proc["median"], proc["p90"]) == pytest.approx((300.0, 1100.0, 1900.0))
    vs = proc["vs_real"]
    assert (vs["proc_p5"], vs["proc_p95"]) == pytest.approx((200.0, 2000.0))
    assert vs["real_below"] == pytest.approx(1 / 5)  # 150
    assert vs["real_above"] == pytest.approx(3 / 5)  # 2200, 2500, 3000
    assert vs["ln_ratio_median"] == pytest.approx(math.log(2200.0 / 1100.0))
    assert vs["real_box_inside"] == 1.0  # every box is 2 L
    assert proc["box_l_median"] == pytest.approx(2.0)
    assert result["results"]["categories"]["vase"]["libraries"]["before"]["vs_real"] is None
    assert result["results"]["unmapped_procedural"] == {"before": {"fruit": 1}}
    stored = json.loads((out / "mass_size.json").read_text())
    assert stored["benchmark"] == "mass_size"
    assert stored["results"]["annotations"]["bottle"]["kept"] == 5
    assert (out / "mass_size.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| bottle | shapenetsem | 5 | 2.00 | 2200 |" in (out / "mass_size.md").read_text()


def test_libraries_are_labelled_by_folder(library, tmp_path):
    assert {o.category for o in read_library(library)} == {"bottle", "fruit", "plate"}
    assert library_labels([tmp_path / "before", tmp_path / "after"]) == ["before", "after"]
    clash = [tmp_path / "a" / "objects", tmp_path / "b" / "objects"]
    assert library_labels(clash) == [str(p) for p in clash]


def test_bad_inputs_name_the_file_or_column(metadata, library, tmp_path):
    missing = tmp_path / "nowhere.csv"
    with pytest.raises(FileNotFoundError, match="nowhere.csv"):
        run_mass_size([library], missing, tmp_path / "out")
    no_weight = _write_csv(tmp_path / "noweight.csv", [_row(0, "Bottle")],
                           [c for c in COLUMNS if c != "weight"])  # fmt: skip
    with pytest.raises(ValueError, match=r"noweight\.csv.*weight"):
        run_mass_size([library], no_weight, tmp_path / "out")
    with pytest.raises(FileNotFoundError, match="no_library"):
        run_mass_size([tmp_path / "no_library"], metadata, tmp_path / "out")
