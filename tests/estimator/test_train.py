import json

import numpy as np
import pandas as pd
import pytest
import torch

from masslift.estimator.checkpoint import load_checkpoint
from masslift.estimator.config import learning_rate, preset, with_overrides
from masslift.estimator.data import build_cache, epoch_batches, make_batch
from masslift.estimator.heads import HeadConfig
from masslift.estimator.loop import Trainer
from masslift.estimator.model import ModelConfig, build_model
from masslift.estimator.preprocess import PreprocessConfig
from masslift.estimator.train import TrainSource, train

VIEWS2 = ("turntable_000", "turntable_180")


def tiny_config(variant: str, **overrides):
    """The cpu preset shrunk to test size (32 px, 64 points, 3 steps per epoch)."""
    small = {
        "batch_size": 4,
        "epochs": 2,
        "eval_batch_size": 8,
        "bn_recalibration_views": 8,
        "calibration_fraction": 0.0,  # every object trains: the step counts below rely on it
        "preprocess.image_size": 32,
        "preprocess.n_points": 64,
        "preprocess.cache_points": 128,
        "preprocess.target_points": 64,
        "model.foldingnet.grid_size": 4,
        "model.foldingnet.hidden": 32,
    }
    return with_overrides(preset("cpu", variant), **{**small, **overrides})


class WithoutSurface(torch.utils.data.Dataset):
    """A dataset without complete clouds (like RGB images with predicted depth)."""

    def __init__(self, base):
        self.base, self.objects, self.split = base, base.objects, base.split

    def __len__(self):
        return len(self.base)

    def __getitem__(self, i):
        item = self.base[i]
        del item["surface_points_m"]
        return item


class Broken(torch.utils.data.Dataset):
    """Views 1 and 3 are damaged: NaN depth on the object, and a missing field."""

    def __init__(self, base):
        self.base, self.objects, self.split = base, base.objects, base.split

    def __len__(self):
        return len(self.base)

    def __getitem__(self, i):
        item = self.base[i]
        if i == 1:
            item["depth_m"][item["mask"]] = np.nan
        if i == 3:
            del item["rgb"]
        return item


def test_learning_rate_schedule_rises_then_falls():
    optim = preset("paper", "densenet").optim
    lrs = [learning_rate(s, 100, optim) for s in range(101)]
    assert lrs[0] == pytest.approx(8e-6) and max(lrs) == pytest.approx(3.5e-5)
    assert int(np.argmax(lrs)) == 50 and lrs[100] == pytest.approx(8e-6)
    assert all(a <= b for a, b in zip(lrs[:50], lrs[1:51], strict=True))


def test_epoch_batches_shard_shuffle_and_interleave():
    plans = [epoch_batches([10, 6], 4, epoch=3, seed=0, rank=r, world=2) for r in range(2)]
    # Same sequence of sources on both ranks, disjoint views of each source.
    assert [s for s, _ in plans[0]] == [s for s, _ in plans[1]]
    for source, n in ((0, 10), (1, 6)):
        seen = [set(torch.cat([i for s, i in plan if s == source]).tolist()) for plan in plans]
        assert not seen[0] & seen[1]
        # A rank's last batch of one view is dropped: at most one view per rank goes unseen.
        assert len(seen[0] | seen[1]) >= n - 2 and len(seen[0]) == len(seen[1])
    assert {s for s, _ in plans[0]} == {0, 1}
    single = epoch_batches([10, 6], 4, epoch=3, seed=0)
    # 10 views = 4 + 4 + 2: a last batch of two is kept, so every view is seen once.
    assert sorted(torch.cat([i for s, i in single if s == 0]).tolist()) == list(range(10))
    order = lambda epoch: torch.cat([i for _, i in epoch_batches([10], 4, epoch, 0)]).tolist()  # noqa: E731
    assert order(1) != order(2) and order(1) == order(1)  # reshuffled every epoch, reproducibly
    with pytest.raises(ValueError, match="divisible"):
        epoch_batches([10], 3, 0, 0, rank=0, world=2)


def test_resumed_run_equals_uninterrupted_run(synthetic, tmp_path, monkeypatch):
    data = synthetic(n_objects=8, views=VIEWS2, split="train")
    test = synthetic(n_objects=8, views=VIEWS2, split="test")
    config = tiny_config("densenet+pointnet", checkpoint_every_steps=2)
    full = train(config, [TrainSource(data)], test, tmp_path / "a", progress=False)
    assert full["steps"] == 6 and full["metrics"]["n"] == len(test)

    original_save = Trainer.save

    def interrupted(self, name, step, *args, **kwargs):
        original_save(self, name, step, *args, **kwargs)
        if step == 4:
            raise KeyboardInterrupt  # killed right after the step-4 checkpoint

    monkeypatch.setattr(Trainer, "save", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(config, [TrainSource(data)], test, tmp_path / "b", progress=False)
    assert load_checkpoint(tmp_path / "b" / "checkpoint.pt")["step"] == 4
    monkeypatch.setattr(Trainer, "save", original_save)
    resumed = train(config, [TrainSource(data)], test, tmp_path / "b", progress=False)

    a = load_checkpoint(tmp_path / "a" / "final.pt")
    b = load_checkpoint(tmp_path / "b" / "final.pt")
    assert a["model"].keys() == b["model"].keys()
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"]), (
        "same seed, same weights"
    )
    assert resumed["metrics"] == full["metrics"]
    csv_a = pd.read_csv(tmp_path / "a" / "metrics.csv")
    csv_b = pd.read_csv(tmp_path / "b" / "metrics.csv")
    assert list(csv_a["step"]) == [3, 6] and list(csv_b["step"]) == [3, 6]
    np.testing.assert_allclose(csv_a["train_loss"].iloc[:1], csv_b["train_loss"].iloc[:1])
    # The training clock continues across the resume: the second epoch ended after the
    # interrupted process's step-4 checkpoint, so it carries that process's seconds too.
    assert csv_b["elapsed_s"].is_monotonic_increasing
    assert b["elapsed_s"] >= csv_b["elapsed_s"].iloc[-1] > 0
    for name in ("config.json", "eval_test.json", "eval_test.md", "predictions_test.csv"):
        assert (tmp_path / "b" / name).is_file()
    assert any((tmp_path / "b" / "tb").iterdir())
    report = json.loads((tmp_path / "a" / "eval_test.json").read_text())
    assert set(report) == {"densenet+pointnet", "constant (train median)"}

    with pytest.raises(ValueError, match="different configuration.*epochs"):
        train(
            with_overrides(config, epochs=3),
            [TrainSource(data)],
            test,
            tmp_path / "a",
            progress=False,
        )


def test_two_sources_reconstruction_and_skipped_views(synthetic, tmp_path):
    data = synthetic(n_objects=8, views=VIEWS2, split="train")
    config = tiny_config("densenet+pointnet+foldingnet", epochs=1)
    sources = [
        TrainSource(Broken(data), True, "complete"),
        TrainSource(WithoutSurface(data), False, "partial"),
    ]
    result = train(config, sources, None, tmp_path, progress=False)
    # 10 usable + 12 views in batches of 4: 3 + 3 steps.
    assert result["metrics"] is None and result["steps"] == 6
    skipped = json.loads((tmp_path / "skipped.json").read_text())
    assert [s["index"] for s in skipped["complete"]] == [1, 3] and skipped["partial"] == []
    assert "NaN" in skipped["complete"][0]["error"] and "rgb" in skipped["complete"][1]["error"]
    row = pd.read_csv(tmp_path / "metrics.csv").iloc[0]
    assert np.isfinite(row["train_chamfer"]) and row["train_loss"] > row["train_alde"] - 10
    final = load_checkpoint(tmp_path / "final.pt")
    assert final["config"].model.heads.density.c == 0.0  # refitted to the data (cpu preset)


def test_reconstruction_target_is_in_the_input_cloud_frame(synthetic):
    data = synthetic(n_objects=2, views=VIEWS2)
    p = PreprocessConfig(
        image_size=32, n_points=4096, cache_points=4096, target_points=2048, point_scale_m=0.5
    )
    cache = build_cache(data, p, seed=0, with_surface=True)
    batch = make_batch(cache, torch.arange(2), p, need_points=True, need_surface=True)
    for b in range(2):
        visible, surface = batch.points[b][: int(cache.counts[b])], batch.surface[b]
        # Every visible point lies on the complete surface (same frame, same scale).
        d = torch.cdist(visible, surface).min(dim=1).values * p.point_scale_m
        assert float(d.median()) < 0.01


@pytest.mark.slow  # ~20-40 s: DenseNet-121 trained for 60 steps
def test_model_overfits_16_samples(synthetic):
    """The optimisation works: 60 Adam steps drive ALDE on 16 views below 0.05.

    Measured with BatchNorm on the batch's own statistics and no Dropout (the quantity being
    optimised): running averages over a single 16-view batch at 32 px are a different test.
    """
    data = synthetic(n_objects=8, views=VIEWS2)
    p = PreprocessConfig(
        image_size=32,
        crop="mask",
        n_points=256,
        cache_points=512,
        target_points=512,
        point_scale_m=0.25,
    )
    cache = build_cache(data, p, seed=0, with_surface=False)
    assert len(cache) == 16
    from masslift.estimator.density_fit import fit_density_activation, object_densities

    densities = object_densities(data.objects)
    heads = HeadConfig(
        density=fit_density_activation(densities),
        dropout=0.0,
        volume_unit_m3=1e-3,
        volume_activation="softplus",
    )
    model = build_model(ModelConfig(variant="densenet+pointnet", heads=heads), seed=0)
    model.heads.init_outputs(float(np.median(densities)), float(cache.mass_kg.median()))
    batch = make_batch(cache, torch.arange(16), p, need_points=True, need_surface=False)
    optimizer = torch.optim.Adam(model.parameters())
    model.train()
    steps = 60
    for step in range(steps):
        for group in optimizer.param_groups:
            group["lr"] = 2e-3 * min(1.0, (step + 1) / 10) * max(0.02, 1 - step / steps)
        _, loss = model(batch.images, batch.points, batch.mass_kg)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        pred, loss = model(batch.images, batch.points, batch.mass_kg)
    assert float(loss) < 0.05, f"ALDE {float(loss):.3f} after {steps} steps"


def test_step_budget_stops_training_early(synthetic, tmp_path):
    data = synthetic(n_objects=8, views=VIEWS2, split="train")
    config = tiny_config("densenet", epochs=5, max_steps=4, bn_recalibration_views=0)
    result = train(config, [TrainSource(data)], None, tmp_path, progress=False)
    assert result["steps"] == 4
    rows = pd.read_csv(tmp_path / "metrics.csv")
    assert list(rows["step"]) == [3, 4] and list(rows["epoch"]) == [1, 2]
    # The loop trains in train mode (the seed code's eval() froze BatchNorm): 4 batches seen.
    weights = load_checkpoint(tmp_path / "final.pt")["model"]
    assert int(weights["heads.density.1.num_batches_tracked"]) == 4
    assert float(weights["heads.density.1.running_mean"].abs().sum()) > 0
    # Re-running a finished run trains nothing more.
    assert train(config, [TrainSource(data)], None, tmp_path, progress=False)["steps"] == 4


def test_sources_with_the_same_targets_share_batches(synthetic):
    from masslift.estimator.train import pool_sources

    config = tiny_config("densenet+pointnet")
    p = config.preprocess
    a = build_cache(synthetic(n_objects=4, views=VIEWS2, split="train"), p, 0, True)
    b = build_cache(synthetic(n_objects=6, views=VIEWS2, split="train", seed=1), p, 0, True)
    c = build_cache(synthetic(n_objects=4, views=VIEWS2, split="train", seed=2), p, 0, False)
    pooled = pool_sources([a, b, c])
    # One cache per kind of target: BatchNorm then sees both renders in every batch, the
    # statistics inference uses.
    assert [len(x) for x in pooled] == [len(a) + len(b), len(c)]
    merged = pooled[0]
    assert merged.points_m.shape[1] == max(a.points_m.shape[1], b.points_m.shape[1])
    assert merged.labels["object_id"] == a.labels["object_id"] + b.labels["object_id"]
    torch.testing.assert_close(merged.points_m[len(a) :, : b.points_m.shape[1]], b.points_m)
    assert merged.surface_m is not None and pooled[1].surface_m is None


@pytest.mark.parametrize("variant", ["densenet", "densenet+pointnet", "densenet+dgcnn"])
def test_the_standard_preset_is_the_densenet_cpu_recipe_trained_six_times_longer(variant):
    from dataclasses import replace

    from masslift.estimator.config import CPU_FRONTIER, STANDARD_STEP_FACTOR

    cpu, standard = preset("cpu", variant), preset("standard", variant)
    densenet_cpu = with_overrides(
        cpu, **{"model.rgb.arch": "densenet121", "preprocess.image_size": 64}
    )
    if variant in CPU_FRONTIER:  # the cpu preset took the frontier's recipe; standard did not
        densenet_cpu = with_overrides(densenet_cpu, max_steps=720, epochs=8,
                                      **{"preprocess.n_points": 512})  # fmt: skip
    assert STANDARD_STEP_FACTOR == 6 and standard.preset == "standard"
    assert standard.model.rgb.arch == "densenet121"
    assert standard.max_steps == 6 * densenet_cpu.max_steps
    assert standard.epochs == 6 * densenet_cpu.epochs
    assert (
        replace(standard, max_steps=densenet_cpu.max_steps, epochs=densenet_cpu.epochs,
                preset="cpu") == densenet_cpu
    )  # fmt: skip
    with pytest.raises(ValueError, match="expected one of"):
        preset("huge", variant)


def test_the_cpu_preset_takes_the_frontier_recipe():
    from masslift.estimator.config import CPU_FRONTIER, PRESET_TRAIN_MINUTES

    recipe = CPU_FRONTIER["densenet+pointnet"]
    cpu = preset("cpu", "densenet+pointnet")
    assert (cpu.model.rgb.arch, cpu.preprocess.image_size, cpu.preprocess.n_points) == (
        "mobilenet_v3_small", 96, 256)  # fmt: skip
    assert (cpu.max_steps, cpu.epochs) == (recipe.max_steps, recipe.epochs)
    assert cpu.model.label == "mobilenet_v3_small+pointnet" and cpu.preset == "cpu"
    # 209 steps an epoch on the 1,840-object set: the epochs hold the steps.
    assert recipe.epochs * 209 >= recipe.max_steps
    assert PRESET_TRAIN_MINUTES == {"cpu": 10.0, "standard": 60.0}
    # Variants the frontier has not measured keep DenseNet-121 at 64 px.
    for variant in ("densenet", "densenet+dgcnn"):
        other = preset("cpu", variant)
        assert (other.model.rgb.arch, other.preprocess.image_size) == ("densenet121", 64)
