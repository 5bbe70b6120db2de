"""Mass from RGB alone: a mass estimator whose clouds come from a depth run (``--depth-source
predicted:RUN``), in training, in ``eval``, in ``MassEstimator`` and in the env's prior."""

import json

import numpy as np
import pytest
from PIL import Image

from masslift.cli import main
from masslift.datagen.reader import RGBDDataset
from masslift.envs.priors import PriorContext
from masslift.envs.view_priors import EstimatorPrior
from masslift.estimator.checkpoint import load_checkpoint
from masslift.estimator.depth.source import (
    PredictedDepthViews,
    check_depth_source,
    metric_predictor,
)
from masslift.estimator.inference import MassEstimator
from masslift.sensor.camera import RGBDFrame

DEPTH_TINY = [
    *("--set", "hidden_sizes=[8, 16, 24, 32]", "--set", "depths=[1, 1, 1, 1]"),
    *("--set", "num_attention_heads=[1, 1, 1, 1]", "--set", "decoder_hidden_size=8"),
    *("--set", "image_size_px=32", "--set", "batch_size=4", "--set", "steps=3"),
    *("--set", "warmup_steps=1", "--threads", "1", "--no-progress"),
]
MASS_SMALL = [
    *("--model", "densenet+pointnet", "--epochs", "1", "--image-size", "32"),
    *("--n-points", "64", "--batch-size", "4", "--threads", "1", "--no-progress"),
    *("--set", "calibration_fraction=0"),
]


@pytest.fixture(scope="module")
def depth_runs(datagen_dataset, tmp_path_factory):
    """A metric and a normalized depth run of a few steps."""
    root = tmp_path_factory.mktemp("depth_runs")
    data = ["--data", str(datagen_dataset)]
    assert main(["depth", "train", *data, "--out", str(root / "metric"), *DEPTH_TINY]) == 0
    normalized = ["--normalize", "--out", str(root / "normalized")]
    assert main(["depth", "train", *data, *normalized, *DEPTH_TINY]) == 0
    return root / "metric", root / "normalized"


def test_depth_source_values_are_checked():
    assert check_depth_source("true") == "true"
    assert check_depth_source("predicted:runs/d") == "predicted:runs/d"
    for bad in ("predicted:", "sensor", "predicted"):
        with pytest.raises(ValueError, match="expected 'true' or 'predicted:RUN'"):
            check_depth_source(bad)


def test_a_normalized_depth_run_is_refused_no_dims_leak(depth_runs):
    with pytest.raises(ValueError, match="needs the object's true dimensions"):
        metric_predictor(f"predicted:{depth_runs[1]}")


def test_predicted_views_never_read_the_sensor_depth(datagen_dataset, depth_runs):
    views = RGBDDataset(datagen_dataset, "train")
    predicted = PredictedDepthViews(views, metric_predictor(f"predicted:{depth_runs[0]}"))
    item, truth = predicted[0], views[0]
    assert len(predicted) == len(views) and predicted.objects is views.objects
    assert item["depth_m"].shape == truth["depth_m"].shape
    assert np.all(item["depth_m"][~item["mask"]] == 0) and np.all(item["depth_m"][item["mask"]] > 0)
    assert not np.array_equal(item["depth_m"], truth["depth_m"])


def test_train_and_eval_on_predicted_depth_and_an_rgb_only_set(
    datagen_dataset, depth_runs, tmp_path, capsys
):
    metric = depth_runs[0]
    # An RGB-only folder: the training views' RGB on white, their masses, no depth.
    folder = tmp_path / "rgb_only"
    folder.mkdir()
    views = RGBDDataset(datagen_dataset, "train")
    rows = ["image,mask,mass_kg"]
    for i in range(4):
        item = views[i]
        Image.fromarray(item["rgb"]).save(folder / f"v{i}.png")
        Image.fromarray(item["mask"].astype(np.uint8) * 255).save(folder / f"v{i}_mask.png")
        rows.append(f"v{i}.png,v{i}_mask.png,{item['mass_kg']}")
    (folder / "labels.csv").write_text("\n".join(rows) + "\n")

    base = ["train", "--data", str(datagen_dataset), "--data-rgb", str(folder), *MASS_SMALL]
    assert main([*base, "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "--data-rgb" in err and "--depth-source predicted:RUN" in err

    run = tmp_path / "run"
    source = f"predicted:{metric}"
    assert main([*base, "--depth-source", source, "--out", str(run)]) == 0
    config = load_checkpoint(run / "final.pt")["config"]
    assert config.depth_source == f"predicted:{metric.resolve()}"
    skipped = json.loads((run / "skipped.json").read_text())
    assert set(skipped) >= {"data", "data-rgb"} and not skipped["data-rgb"]

    # The estimator predicts from RGB alone: the depth argument is not read.
    est = MassEstimator.from_checkpoint(run / "final.pt")
    item = RGBDDataset(datagen_dataset, "test")[0]
    a = est.predict(item["rgb"], None, item["K"], item["mask"])
    b = est.predict(item["rgb"], np.full_like(item["depth_m"], 7.0), item["K"], item["mask"])
    assert a == b and np.isfinite(a.mass_kg)

    # A true-depth run scored on predicted depth gets its own report next to its own.
    true_run = tmp_path / "true_run"
    assert main(["train", "--data", str(datagen_dataset), *MASS_SMALL, "--out", str(true_run)]) == 0
    capsys.readouterr()
    args = ["eval", "--run", str(true_run), "--data", str(datagen_dataset)]
    assert main([*args, "--depth-source", source]) == 0
    assert (true_run / "eval_test_depth-predicted.json").is_file()
    assert (true_run / "eval_test.json").is_file()


class _NoDims:
    """An asset whose every attribute but its name raises: a prior that reads the object's
    dimensions, mass or anything else of its record fails."""

    id = "trap"

    def __getattr__(self, name):
        raise AssertionError(f"the RGB-only prior read the asset's {name!r}")


def test_the_rgb_only_env_prior_never_touches_the_assets_dims(
    datagen_dataset, depth_runs, tmp_path
):
    run = tmp_path / "run"
    args = ["train", "--data", str(datagen_dataset), *MASS_SMALL, "--out", str(run)]
    assert main([*args, "--depth-source", f"predicted:{depth_runs[0]}"]) == 0
    item = RGBDDataset(datagen_dataset, "test")[0]
    h, w = item["mask"].shape
    frame = RGBDFrame(
        crop_rgb=item["rgb"],
        crop_depth_m=np.zeros((h, w), np.float32),  # no depth camera
        crop_mask=item["mask"],
        roi=(slice(0, h), slice(0, w)),
        shape_hw=(h, w),
        K=item["K"],
        T_world_cam=np.eye(4),
    )
    ctx = PriorContext(
        asset=_NoDims(), np_random=np.random.default_rng(0), observe=lambda view=0: frame
    )
    estimate = EstimatorPrior(run).estimate(ctx)
    expected = MassEstimator.from_checkpoint(run / "final.pt").predict(
        item["rgb"], None, item["K"], item["mask"]
    )
    assert estimate.mass_kg == pytest.approx(expected.mass_kg)


def test_bench_mass_scores_a_true_depth_run_on_predicted_depth_too(
    datagen_dataset, depth_runs, tmp_path
):
    run, rgb_run = tmp_path / "run", tmp_path / "rgb_run"
    assert main(["train", "--data", str(datagen_dataset), *MASS_SMALL, "--out", str(run)]) == 0
    rgb_args = [*MASS_SMALL, "--model", "densenet", "--out", str(rgb_run)]
    assert main(["train", "--data", str(datagen_dataset), *rgb_args]) == 0
    out = tmp_path / "bench"
    args = ["bench", "mass", "--data", str(datagen_dataset), "--out", str(out)]
    runs = ["--runs", str(run), str(rgb_run), "--predicted-depth", str(depth_runs[0])]
    assert main([*args, *runs, "--no-progress"]) == 0
    summary = json.loads((out / "mass.json").read_text())["results"]["summary"]
    pn = "mobilenet_v3_small+pointnet"  # the cpu preset's densenet+pointnet, named by its encoder
    assert {pn, f"{pn} (predicted depth)", "densenet"} <= set(summary)
    assert "densenet (predicted depth)" not in summary  # it reads no depth: no second row
    assert summary[pn] != summary[f"{pn} (predicted depth)"]


def test_bench_infer_times_depth_and_mass_from_rgb(depth_runs, capsys):
    args = ["bench", "infer", "--repeats", "2", "--threads", "1"]
    assert main([*args, "--depth-source", f"predicted:{depth_runs[0]}"]) == 0
    out = capsys.readouterr().out
    assert "depth predicted from the RGB" in out and "batch 1: median" in out
