"""`bench mass` end to end on a tiny rendered dataset (plumbing, not model quality)."""

import json

import numpy as np
import pandas as pd
import pytest

from masslift.benchmarks.mass import (
    MassBenchConfig,
    _Predictor,
    _run_batch,
    mass_markdown,
    run_mass_bench,
)

# The rows are named after the model: the cpu preset's densenet+pointnet reads MobileNetV3.
CPU_LABEL = "mobilenet_v3_small+pointnet"


def test_bench_mass_outputs(tiny_dataset, tiny_checkpoint, tmp_path):
    from masslift.datagen.reader import RGBDDataset
    from masslift.estimator.inference import MassEstimator

    out = tmp_path / "mass"
    cfg = MassBenchConfig(
        data=tiny_dataset, out=out, runs=(tiny_checkpoint.parent,), fit_views=12,
        n_resamples=50, progress=False,
    )  # fmt: skip
    result = run_mass_bench(cfg)
    names = [CPU_LABEL, "median-mass", "bbox-density", "structured (true labels)"]
    assert list(result["results"]["summary"]) == names
    for f in ("mass.json", "mass.md", "predictions.csv", "pred_vs_true.png", "cumulative_alde.png"):
        assert (out / f).is_file(), f
    # The report renders from the stored data alone (what the demo reprints).
    stored = json.loads((out / "mass.json").read_text())
    assert mass_markdown(stored["results"], stored["settings"]) == result["markdown"]
    test = RGBDDataset(tiny_dataset, split="test")
    table = pd.read_csv(out / "predictions.csv")
    assert len(table) == len(test)
    # The estimator row is exactly what the inference API predicts, view by view.
    est = MassEstimator.from_checkpoint(tiny_checkpoint)
    item = test[0]
    direct = est.predict(item["rgb"], item["depth_m"], item["K"], item["mask"]).mass_kg
    assert table[f"pred_{CPU_LABEL}"][0] == pytest.approx(direct, rel=1e-5)
    # The median baseline predicts the (geometric) median of the training objects' masses.
    train_mass = RGBDDataset(tiny_dataset, split="train").objects["mass_kg"].to_numpy()
    assert np.allclose(table["pred_median-mass"], np.exp(np.median(np.log(train_mass))), rtol=1e-5)
    payload = json.loads((out / "mass.json").read_text())
    s = payload["results"]["summary"]["median-mass"]
    assert s["n"] == len(test) and s["n_objects"] == test.objects.shape[0]
    assert payload["settings"]["n_test_views"] == len(test)
    assert "median-mass ALDE (q)" in (out / "mass.md").read_text()


def test_run_batch_isolates_failing_views():
    def predict(items, indices):
        if any(it["bad"] for it in items):
            raise ValueError("empty mask")
        return np.array([it["m"] for it in items])

    p = _Predictor("fake", "baseline", predict, "test")
    items = [{"object_id": "o", "view": f"v{i}", "bad": i == 1, "m": 1.0 + i} for i in range(3)]
    _run_batch(p, [10, 11, 12], items)
    assert p.masses == {10: 1.0, 12: 3.0}
    assert p.failures == [{"object_id": "o", "view": "v1", "error": "empty mask"}]


def test_bench_mass_cli_rejects_missing_dataset(tmp_path, capsys):
    from masslift.cli import main

    rc = main(["bench", "mass", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "o"),
               "--no-progress"])  # fmt: skip
    assert rc == 2
    assert "nope" in capsys.readouterr().err


def test_views_a_predictor_fails_on_leave_every_row(tiny_dataset, tmp_path, monkeypatch):
    from masslift.benchmarks.baselines import BoxDensityBaseline
    from masslift.datagen.reader import RGBDDataset

    test = RGBDDataset(tiny_dataset, split="test")
    bad = test[0]["depth_m"].tobytes()
    # Symmetric primitives can look identical from opposite sides: count every such view.
    n_bad = sum(test[i]["depth_m"].tobytes() == bad for i in range(len(test)))
    real_predict = BoxDensityBaseline.predict

    def flaky(self, depth_m, K, mask):
        if depth_m.tobytes() == bad:
            raise ValueError("only 3 object pixels")
        return real_predict(self, depth_m, K, mask)

    monkeypatch.setattr(BoxDensityBaseline, "predict", flaky)
    cfg = MassBenchConfig(
        data=tiny_dataset, out=tmp_path, fit_views=12, n_resamples=20, progress=False
    )
    res = run_mass_bench(cfg)["results"]
    assert res["n_excluded_views"] == n_bad and res["n_common_views"] == len(test) - n_bad
    # The median baseline handled the view, but its row leaves it out too: same views in every row.
    assert {s["n"] for s in res["summary"].values()} == {len(test) - n_bad}
    assert res["predictors"]["bbox-density"]["failures"][0]["error"] == "only 3 object pixels"
    md = (tmp_path / "mass.md").read_text()
    assert f"{n_bad} of {len(test)} test views are left out of every row" in md


def test_bench_mass_reports_uncertainty_predicted_labels_and_transfer(
    tiny_dataset, tiny_checkpoint, tmp_path
):
    import torch

    from masslift.datagen.reader import RGBDDataset
    from masslift.estimator.checkpoint import save_checkpoint
    from masslift.estimator.config import preset, with_overrides
    from masslift.estimator.model import build_model

    test_category = RGBDDataset(tiny_dataset, split="test").objects["category"].iloc[0]
    torch.set_num_threads(2)
    config = with_overrides(
        preset("cpu", "densenet+pointnet"),
        exclude_categories=(test_category,),
        **{
            "preprocess.image_size": 32,
            "preprocess.n_points": 128,
            "model.geometry": True,
            "model.label_weight": 0.5,
            "model.categories": ("box", "cylinder"),
            "model.materials": ("custom",),
            "model.heads.uncertainty": "laplace",
        },
    )
    path = tmp_path / "run" / "final.pt"
    save_checkpoint(path, build_model(config.model, seed=0, load_weights=False), config, 0, 0)
    cfg = MassBenchConfig(
        data=tiny_dataset, out=tmp_path / "m", runs=(path.parent, tiny_checkpoint.parent),
        fit_views=12, n_resamples=20, progress=False,
    )  # fmt: skip
    res = run_mass_bench(cfg)["results"]
    # A run that trained on every category has no held-out column to fill.
    assert f"{CPU_LABEL} (run)" in res["summary"]
    assert f"{CPU_LABEL} (run)" not in res["transfer"]
    name = CPU_LABEL
    assert f"structured (labels of {name})" in res["summary"]
    u = res["uncertainty"][name]
    assert 0 <= u["coverage_50"] <= u["coverage_90"] <= 1 and np.isfinite(u["nll"])
    assert len(u["reliability"][0]) == len(u["reliability"][1])
    assert res["transfer"]["excluded_categories"] == [test_category]
    # Every test view is of the excluded category: all "unseen", none "seen".
    assert res["transfer"][name]["seen"] is None
    assert res["transfer"][name]["unseen"]["n"] == res["n_common_views"]
    md = (tmp_path / "m" / "mass.md").read_text()
    assert "coverage 90%" in md and "Transfer: categories no run trained on" in md
    assert (tmp_path / "m" / "reliability.png").is_file()
    table = pd.read_csv(tmp_path / "m" / "predictions.csv")
    assert (table[f"sigma_{name}"] > 0).all()
