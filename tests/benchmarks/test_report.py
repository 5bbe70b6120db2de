"""Report writers: JSON with stable keys, Markdown tables, machine description."""

import json
import math

import numpy as np
import pytest

from masslift.benchmarks.report import (
    format_ci,
    format_number,
    markdown_table,
    write_report,
)
from masslift.core.machine import machine_info, machine_line
from masslift.fileio import to_jsonable


def test_to_jsonable_converts_numpy_and_missing_numbers():
    obj = {"a": np.float32(1.5), "b": np.int64(3), "c": np.array([1.0, np.nan]), 2: (True, None)}
    assert to_jsonable(obj) == {"a": 1.5, "b": 3, "c": [1.0, None], "2": [True, None]}
    assert to_jsonable(math.inf) is None
    with pytest.raises(TypeError, match="cannot serialise"):
        to_jsonable({"x": object()})


@pytest.mark.parametrize(
    "value,text",
    [
        (0.123456, "0.123"),
        (12.3456, "12.3"),
        (1234.5, "1234"),  # never fewer than 0 decimals
        (0.0, "0"),
        (3, "3"),
        (None, "-"),
        (float("nan"), "-"),
        (1.5e-5, "1.50e-05"),
        (True, "yes"),
    ],
)
def test_format_number(value, text):
    assert format_number(value) == text


def test_format_ci():
    assert format_ci(0.5, 0.25, 0.75) == "0.500 [0.250, 0.750]"
    assert format_ci(0.5, None, 0.75) == "0.500"
    assert format_ci(0.5, float("nan"), 0.75) == "0.500"


def test_markdown_table_layout():
    text = markdown_table(["model", "ALDE", "n"], [["a|b", 0.5, 10], ["c", None, 2]])
    assert text.splitlines() == [
        "| model | ALDE | n |",
        "|---|---:|---:|",
        "| a\\|b | 0.500 | 10 |",
        "| c | - | 2 |",
    ]
    with pytest.raises(ValueError, match="row 0 has 1 cells"):
        markdown_table(["x", "y"], [[1]])


def test_machine_info_fields():
    info = machine_info()
    for key in ("cpu", "cpu_count", "cpu_usable", "ram_gib", "os", "python", "versions", "commit"):
        assert key in info
    assert info["versions"]["numpy"] == np.__version__
    assert info["cpu_usable"] >= 1
    # This test runs inside the project's git checkout.
    assert info["commit"] is None or len(info["commit"]) == 40
    line = machine_line(info)
    assert f"numpy {np.__version__}" in line and "cores" in line


def test_write_report_is_stable_and_atomic(tmp_path):
    machine = {"cpu": "test cpu", "cpu_usable": 2, "versions": {}, "commit": None}
    kwargs = dict(
        settings={"seed": 0},
        results={"z": 1.0, "a": [np.float64(np.nan)]},
        markdown="| x |\n|---|\n| 1 |\n",
        wall_s=1.25,
        command=["masslift", "bench", "mass"],
        machine=machine,
    )
    j, m = write_report(tmp_path, "mass", **kwargs)
    payload = json.loads(j.read_text())
    assert list(payload) == sorted(payload)  # keys sorted: stable diffs
    assert payload["results"] == {"a": [None], "z": 1.0}
    assert payload["benchmark"] == "mass" and payload["schema_version"] == 1
    assert payload["run"]["wall_s"] == 1.25 and payload["run"]["machine"]["cpu"] == "test cpu"
    md = m.read_text()
    assert md.startswith("| x |") and "Command: `masslift bench mass`" in md
    assert "Wall time: 1.2 s" in md or "Wall time: 1.3 s" in md
    # Rewriting leaves no temporary files behind.
    write_report(tmp_path, "mass", **kwargs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mass.json", "mass.md"]
    with pytest.raises(ValueError, match="bad report name"):
        write_report(tmp_path, "a/b", **kwargs)
