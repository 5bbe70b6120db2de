"""bench frontier: finished runs read as (encoder, size, minutes, ALDE [CI]) points."""

import csv
import json

import numpy as np
import pytest

from masslift.benchmarks.frontier import best_within, object_errors, run_frontier
from masslift.estimator.config import PRESET_TRAIN_MINUTES


def test_object_errors_average_views_per_object(tmp_path):
    path = tmp_path / "predictions_test.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["object_id", "view", "mass_kg", "pred_mass_kg"])
        w.writerows([["a", "v0", 1.0, np.e], ["a", "v1", 1.0, 1.0], ["b", "v0", 2.0, 1.0]])
    errors = object_errors(path)
    assert errors == pytest.approx({"a": 0.5, "b": np.log(2)})
    path.write_text("object_id,mass_kg,pred_mass_kg\na,1,x\n")
    with pytest.raises(ValueError, match="predictions_test.csv: unreadable row"):
        object_errors(path)


def test_best_within_a_budget_takes_the_lowest_alde_that_fits():
    points = [
        {"run": "slow", "train_min": 30.0, "alde": 0.40},
        {"run": "fast", "train_min": 4.0, "alde": 0.60},
        {"run": "mid", "train_min": 9.5, "alde": 0.55},
        {"run": "untimed", "train_min": None, "alde": 0.10},
    ]
    assert best_within(points, PRESET_TRAIN_MINUTES["cpu"])["run"] == "mid"
    assert best_within(points, PRESET_TRAIN_MINUTES["standard"])["run"] == "slow"
    assert best_within(points, 1.0) is None


@pytest.fixture(scope="module")
def two_runs(tiny_dataset, tmp_path_factory):
    """Two real runs on the tiny dataset: MobileNetV3-Small at 64 px for 2 and 4 steps."""
    import torch

    from masslift.estimator.config import preset, with_overrides
    from masslift.estimator.datasets import open_dataset
    from masslift.estimator.train import TrainSource, train

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("frontier")
    runs = []
    for steps in (2, 4):
        config = with_overrides(
            preset("cpu", "densenet+pointnet"),
            **{
                "model.rgb.arch": "mobilenet_v3_small",
                "preprocess.image_size": 64,
                "preprocess.n_points": 64,
                "preprocess.cache_points": 128,
                "preprocess.target_points": 128,
                "batch_size": 4,
                "optim.lr_max": 1e-4,
                "epochs": 4,
                "max_steps": steps,
                "bn_recalibration_views": 4,
                "calibration_fraction": 0.0,
            },
        )
        train_set = open_dataset(tiny_dataset, "train")
        test_set = open_dataset(tiny_dataset, "test")
        train(config, [TrainSource(train_set)], test_set, root / f"s{steps}", progress=False)
        runs.append(root / f"s{steps}")
    return runs


def test_frontier_reads_runs_and_names_the_best_within_each_budget(two_runs, tmp_path):
    result = run_frontier(two_runs, tmp_path / "out", seed=0)
    points = result["results"]["points"]
    assert [(p["arch"], p["image_px"], p["n_points"], p["steps"]) for p in points] == [
        ("mobilenet_v3_small", 64, 64, 2),
        ("mobilenet_v3_small", 64, 64, 4),
    ]
    for p in points:
        lo, hi = p["alde_ci"]
        assert lo <= p["alde"] <= hi and 0 < p["train_min"] < PRESET_TRAIN_MINUTES["cpu"]
    best = min(points, key=lambda p: p["alde"])["run"]
    assert result["results"]["best_within"] == {"cpu": best, "standard": best}
    assert (tmp_path / "out" / "frontier.png").stat().st_size > 1000
    stored = json.loads((tmp_path / "out" / "frontier.json").read_text())
    assert stored["results"]["points"] == points
    assert "mobilenet_v3_small" in result["markdown"]


def test_frontier_refuses_runs_on_other_test_objects(two_runs, tmp_path):
    moved = tmp_path / "moved"
    moved.mkdir()
    for name in ("final.pt", "config.json"):
        (moved / name).write_bytes((two_runs[0] / name).read_bytes())
    rows = (two_runs[0] / "predictions_test.csv").read_text().splitlines()
    header, body = rows[0], [r.replace("p", "q", 1) for r in rows[1:]]  # other object ids
    (moved / "predictions_test.csv").write_text("\n".join([header, *body]) + "\n")
    with pytest.raises(ValueError, match="tested on other objects"):
        run_frontier([two_runs[0], moved], tmp_path / "out")
    with pytest.raises(ValueError, match="at least two"):
        run_frontier([two_runs[0]], tmp_path / "out")
    with pytest.raises((ValueError, FileNotFoundError)):
        run_frontier([tmp_path / "none", two_runs[0]], tmp_path / "out")
