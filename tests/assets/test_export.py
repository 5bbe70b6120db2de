"""assets export: procedural objects as meshes plus a mass table, imported back by the folder
importer under the same ids."""

import csv

import numpy as np
import pytest

from masslift.assets.decompose import CoacdParams, DecomposeConfig
from masslift.assets.export import REPORT, TABLE, export_library
from masslift.assets.folder_import import scan_folder
from masslift.assets.mesh_import import ImportSettings, import_object
from masslift.assets.object_asset import load_library
from masslift.assets.procedural import build_procedural
from masslift.fileio import read_json

# A coarse, quick decomposition (the default threshold is 0.05).
FAST = CoacdParams(threshold=0.3, resolution=300, mcts_iterations=20, mcts_nodes=10,
                   mcts_max_depth=2, preprocess_resolution=20)  # fmt: skip


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    root = tmp_path_factory.mktemp("lib")
    for i, category in enumerate(("bottle", "knife")):  # a container and a flat two-part tool
        build_procedural(i, 0, root, category=category, preset="household")
    return root


def test_export_then_import_keeps_ids_masses_labels_and_size(library, tmp_path):
    report = export_library(library, tmp_path / "x")
    assert report == {"objects": str(library), "exported": 2, "skipped": []}
    assert read_json(tmp_path / "x" / REPORT) == report
    with open(tmp_path / "x" / TABLE, newline="") as f:
        rows = list(csv.DictReader(f))
    originals = {a.id: a for a in load_library(library)}
    assert sorted(r["name"] for r in rows) == sorted(originals)
    items, scan = scan_folder(tmp_path / "x" / TABLE)
    assert [i.id for i in items] == sorted(originals) and not scan["skipped_rows"]
    settings = ImportSettings(decompose=DecomposeConfig(FAST, timeout_s=60,
                                                        cache_dir=tmp_path / "c"))  # fmt: skip
    for item in items:
        original = originals[item.id]
        twin = import_object(item, tmp_path / "lib2" / item.id, settings)
        assert twin.source == "folder" and twin.id == original.id
        assert twin.mass_kg == original.mass_kg  # the table's mass, exactly
        assert (twin.category, twin.material) == (original.category, original.material)
        assert twin.crush_force_n == original.crush_force_n
        assert twin.friction == original.friction
        # The same shape: the merged visual meshes span the original's box.
        np.testing.assert_allclose(twin.dims_m, original.dims_m, rtol=0.02, atol=1e-3)


def test_export_skips_objects_it_cannot_read_and_says_why(library, tmp_path):
    broken = tmp_path / "lib"
    for asset in load_library(library):
        target = broken / asset.id
        target.mkdir(parents=True)
        for f in asset.folder.iterdir():
            (target / f.name).write_bytes(f.read_bytes())
    victim = sorted(p for p in broken.iterdir())[0]
    (victim / "visual_0.obj").unlink()
    report = export_library(broken, tmp_path / "x")
    assert report["exported"] == 1 and len(report["skipped"]) == 1
    (skip,) = report["skipped"]
    assert skip["id"] == victim.name and "visual_0.obj" in skip["reason"]
    with pytest.raises(ValueError, match="no objects of categories"):
        export_library(library, tmp_path / "y", categories=["piano"])
    only = export_library(library, tmp_path / "z", categories=["knife"])
    assert only["exported"] == 1
    with pytest.raises(FileNotFoundError, match="not found"):
        export_library(tmp_path / "missing", tmp_path / "w")


def test_reimported_objects_grasp_as_their_procedural_twins(library, tmp_path):
    """The oracle's scripted lift on the same episodes: each re-imported knife and bottle lifts
    where its procedural original does (CoACD hulls, one density, no grasp hints)."""
    from masslift.envs.episodes import episode_plan, scripted_chunk

    export_library(library, tmp_path / "x")
    items, _ = scan_folder(tmp_path / "x" / TABLE)
    settings = ImportSettings(decompose=DecomposeConfig(FAST, timeout_s=60,
                                                        cache_dir=tmp_path / "c"))  # fmt: skip
    twins = [import_object(i, tmp_path / "lib2" / i.id, settings) for i in items]
    originals = load_library(library)
    plan = episode_plan([a.id for a in originals], 4, seed=0)  # both objects, two poses each
    runs = {}
    for name, assets in (("procedural", originals), ("reimported", twins)):
        dirs = [str(a.folder) for a in assets]
        runs[name] = scripted_chunk(dirs, "oracle", plan, {})
    assert len(runs["procedural"]) == len(plan) == 4
    for a, b in zip(runs["procedural"], runs["reimported"], strict=True):
        assert a["object_id"] == b["object_id"] and a["seed"] == b["seed"]
        assert a["success"] and b["success"], (a["object_id"], a["failure_cause"],
                                               b["failure_cause"])  # fmt: skip
