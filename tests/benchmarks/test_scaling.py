"""bench scaling: the base run and the axes through it."""

import pytest

from masslift.benchmarks.scaling import axes_through_base, run_scaling, train_seconds


def _p(run, objects, steps, px, alde=1.0):
    return {"run": run, "train_objects": objects, "steps": steps, "image_px": px, "alde": alde}


def test_axes_go_through_the_base_run():
    points = [
        _p("base", 400, 390, 64),
        _p("o100", 100, 390, 64),
        _p("o1600", 1600, 390, 64),
        _p("s1200", 400, 1200, 64),
        _p("px96", 400, 390, 96),
        _p("mixed", 100, 1200, 96),  # differs in three axes: on no line
    ]
    base, lines = axes_through_base(points)
    assert base["run"] == "base"
    assert [p["run"] for p in lines["train_objects"]] == ["o100", "base", "o1600"]
    assert [p["run"] for p in lines["steps"]] == ["base", "s1200"]
    assert [p["run"] for p in lines["image_px"]] == ["base", "px96"]


def test_scaling_refuses_unfinished_runs(tmp_path):
    with pytest.raises((ValueError, FileNotFoundError)):
        run_scaling([tmp_path / "a", tmp_path / "b"], tmp_path / "out")
    with pytest.raises(ValueError, match="at least two"):
        run_scaling([tmp_path / "a"], tmp_path / "out")


def test_training_time_is_the_last_epochs_clock():
    assert train_seconds([{"elapsed_s": 10.0}, {"elapsed_s": 25.0}]) == 25.0
    assert train_seconds([]) is None
