"""Protocol runs: the headline, and its refusal when libraries or versions drift."""

from __future__ import annotations

import dataclasses
import json
from types import MappingProxyType

import pytest

import masslift.benchmarks.protocol as protocol
from masslift.benchmarks.protocol import LibraryDef, ProtocolDef, headline, library_sha256


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    """A one-library, one-task protocol pinned to this machine's versions and library."""
    lib = LibraryDef("tiny", "default", 4, 0, sha256="")
    protocol._build_library(lib, tmp_path / "ref", workers=1)
    lib = dataclasses.replace(lib, sha256=library_sha256(tmp_path / "ref"))
    proto = ProtocolDef(
        version="t1", libraries=(lib,), tasks=("lift",), episodes=2, tune_episodes=1, seed=0,
        test_fraction=0.5, pins=MappingProxyType(protocol.current_versions()),
    )  # fmt: skip
    monkeypatch.setattr(protocol, "PROTOCOLS", MappingProxyType({"t1": proto}))
    return proto


def test_an_official_run_reports_one_headline_per_prior(tiny, tmp_path):
    result = protocol.run_protocol("t1", ["noisy:0.3"], [], tmp_path / "run", workers=1,
                                   progress=False)  # fmt: skip
    res = result["results"]
    assert res["official"] and not res["drift"]
    assert list(res["headline"]) == ["oracle", "constant", "fixed:best", "none", "noisy:0.3"]
    oracle = res["headline"]["oracle"]
    assert 0.0 <= oracle["lo"] <= oracle["success"] <= oracle["hi"] <= 1.0
    assert "minus_oracle" not in oracle and "minus_fixed:best" in oracle
    assert "headline success" in result["markdown"]
    stored = json.loads((tmp_path / "run" / "protocol.json").read_text())
    assert stored["results"]["versions"] == protocol.current_versions()
    assert stored["results"]["library_sha256"] == {"tiny": tiny.libraries[0].sha256}


def test_a_changed_library_or_version_refuses_the_headline(tiny, tmp_path, monkeypatch):
    out = tmp_path / "run"
    protocol.run_protocol("t1", [], [], out, workers=1, progress=False)
    meta = sorted((out / "libraries" / "tiny").glob("*/object.json"))[0]
    record = json.loads(meta.read_text())
    record["mass_kg"] *= 2  # someone edited an object: the hash sees it
    meta.write_text(json.dumps(record))
    assert library_sha256(out / "libraries" / "tiny") != tiny.libraries[0].sha256
    # A protocol run rebuilds what its builder did not write (the build keys hold file digests).
    assert protocol.run_protocol("t1", [], [], out, workers=1, progress=False)["results"][
        "official"
    ]
    # A generator that no longer builds the pinned library (here: another pinned hash).
    moved = dataclasses.replace(tiny.libraries[0], sha256="0" * 64)
    monkeypatch.setattr(protocol, "PROTOCOLS", MappingProxyType(
        {"t1": dataclasses.replace(tiny, libraries=(moved,))}))  # fmt: skip
    result = protocol.run_protocol("t1", [], [], out, workers=1, progress=False)
    assert not result["results"]["official"] and result["results"]["headline"] is None
    assert "library 'tiny' hashes to" in result["results"]["drift"][0]
    assert "No headline: this run drifts from protocol t1" in result["markdown"]
    pinned = dict(tiny.pins) | {"mujoco": "9.9.9"}
    problems = protocol.drift(dataclasses.replace(tiny, pins=pinned),
                              {"tiny": tiny.libraries[0].sha256}, protocol.current_versions())  # fmt: skip
    assert problems == [f"mujoco {protocol.current_versions()['mujoco']} (protocol t1 pins 9.9.9)"]


def test_headline_is_the_mean_over_runs_with_paired_gaps():
    runs = [
        {"oracle": {0: 1.0, 1: 1.0}, "fixed:best": {0: 1.0, 1: 0.0}},
        {
            "oracle": {0: 1.0, 1: 1.0, 2: 1.0, 3: 1.0},
            "fixed:best": {0: 0.0, 1: 0.0, 2: 1.0, 3: 1.0},
        },
    ]
    scores = headline(runs, seed=0)
    assert scores["oracle"]["success"] == 1.0 and scores["fixed:best"]["success"] == 0.5
    gap = scores["fixed:best"]["minus_oracle"]
    assert gap["diff"] == -0.5 and gap["lo"] <= -0.5 <= gap["hi"]


def test_cli_protocol_and_objects_do_not_mix(tmp_path, capsys):
    from masslift.cli import main

    rc = main(["bench", "grasp", "--protocol", "v1", "--objects", str(tmp_path), "--out",
               str(tmp_path / "o"), "--no-progress"])  # fmt: skip
    assert rc == 2 and "--protocol fixes the objects" in capsys.readouterr().err


def test_mass_protocol_scores_the_robot_views_of_the_test_objects(tiny, tmp_path):
    from masslift.datagen.reader import RGBDDataset

    result = protocol.run_mass_protocol("t1", [], tmp_path / "m", workers=1, progress=False)
    res = result["results"]
    assert res["official"] and set(res["headline"]) == {
        "median-mass",
        "bbox-density",
        "structured (true labels)",
    }
    assert all(v["alde"] > 0 for v in res["headline"].values())
    data = RGBDDataset(tmp_path / "m" / "data" / "tiny", split="all")
    test = sorted(data.objects.loc[data.objects["split"] == "test", "object_id"])
    from masslift.datagen.split import select_objects

    split = select_objects(tmp_path / "m" / "libraries" / "tiny", None, 0, 0.5)
    assert test == [a.id for a in split.test]  # the grasp benchmark's test objects
    # Frozen views: the +-30 deg turns the protocols were defined with, not datagen's full circle.
    assert set(data.views["view"]) == {"table_m030", "table_m015", "table_p000", "table_p015",
                                       "table_p030"}  # fmt: skip
    assert "headline ALDE" in result["markdown"]


def test_changed_task_settings_refuse_the_headline(tiny, monkeypatch):
    pinned = dataclasses.replace(tiny, task_settings_sha256=protocol.task_settings_sha256())
    hashes = {"tiny": tiny.libraries[0].sha256}
    assert protocol.drift(pinned, hashes, protocol.current_versions()) == []
    # Someone changes a controller or env default: v1's numbers would no longer be v1's.
    monkeypatch.setattr(protocol, "task_settings_sha256", lambda: "0" * 64)
    problems = protocol.drift(pinned, hashes, protocol.current_versions())
    assert problems == ["the tasks' env or controller defaults differ from those protocol t1 "
                        "was defined with"]  # fmt: skip


def test_the_latest_protocol_is_defined_with_the_current_task_settings():
    latest = protocol.PROTOCOLS[protocol.LATEST]
    assert latest.task_settings_sha256 == protocol.task_settings_sha256()
    # v1 is frozen with the controller it was measured with: it now reports drift.
    assert protocol.PROTOCOLS["v1"].task_settings_sha256 != latest.task_settings_sha256
    assert latest.libraries[1].preset == "household"


def test_the_latest_protocol_libraries_build_to_their_pins(tmp_path):
    # The protocol's own builder, from nothing: a pin the code no longer builds fails here.
    latest = protocol.PROTOCOLS[protocol.LATEST]
    built = {}
    for lib in latest.libraries:
        protocol._build_library(lib, tmp_path / lib.name, workers=2)
        built[lib.name] = library_sha256(tmp_path / lib.name)
    assert built == {lib.name: lib.sha256 for lib in latest.libraries}
