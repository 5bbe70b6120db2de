"""Training a tiny GLPN: it learns, it is reproducible, it resumes, it starts from --init."""

import pandas as pd
import pytest
import torch
from transformers import GLPNForDepthEstimation

from masslift.estimator.config import with_overrides
from masslift.estimator.depth.checkpoint import load_checkpoint, model_from_checkpoint
from masslift.estimator.depth.config import preset
from masslift.estimator.depth.evaluate import evaluate
from masslift.estimator.depth.model import build_model, glpn_config
from masslift.estimator.depth.train import _Loop, train

# A GLPN small enough for a few dozen steps in seconds on one core.
TINY = {
    "hidden_sizes": (8, 16, 24, 32),
    "depths": (1, 1, 1, 1),
    "num_attention_heads": (1, 1, 1, 1),
    "decoder_hidden_size": 8,
    "image_size_px": 32,
    "batch_size": 4,
    "steps": 6,
    "warmup_steps": 2,
    "lr": 3e-3,
    "checkpoint_every": 2,
    "log_every": 1,
    "eval_batch_size": 8,
}


def tiny(target="metric", **overrides):
    return with_overrides(preset("cpu", target), **{**TINY, **overrides})


@pytest.fixture
def views(synthetic):
    return synthetic(n_objects=8, split="train"), synthetic(n_objects=8, split="test")


def silog_on(model, config, dataset):
    rows, _ = evaluate(model, config, dataset)
    return sum(r["silog_loss"] for r in rows) / len(rows)


@pytest.mark.parametrize("target", ["metric", "normalized"])
def test_a_tiny_run_lowers_silog_on_its_training_views(views, tmp_path, target):
    train_set, test_set = views
    config = tiny(target, steps=40, checkpoint_every=20, log_every=10)
    before = silog_on(build_model(config, seed=1), config, train_set)
    result = train(config, [train_set], test_set, tmp_path / "run", progress=False)
    model = model_from_checkpoint(load_checkpoint(tmp_path / "run" / "final.pt"))
    after = silog_on(model, config, train_set)
    assert result["finished"] and after < 0.6 * before
    report = result["metrics"]
    assert report["target"] == target and report["metrics"]["n_views"] == len(test_set)
    if target == "normalized":  # metres from the true diagonal: labelled as such
        assert "dims given" in report["label"] and "dims given" in report["scale"]
    for name in ("config.json", "metrics.csv", "eval_test.json", "eval_test.md", "checkpoint.pt"):
        assert (tmp_path / "run" / name).is_file()


def test_the_same_seed_gives_the_same_first_loss(views, tmp_path):
    train_set, _ = views
    losses = []
    for seed, name in ((0, "a"), (0, "b"), (1, "c")):
        train(tiny(seed=seed), [train_set], None, tmp_path / name, max_steps=1, progress=False)
        losses.append(pd.read_csv(tmp_path / name / "metrics.csv")["train_silog_loss"][0])
    assert losses[0] == losses[1] != losses[2]


def test_a_killed_run_resumes_to_the_uninterrupted_result(views, tmp_path, monkeypatch):
    train_set, _ = views
    config = tiny()
    train(config, [train_set], None, tmp_path / "whole", progress=False)

    # A run stopped by --max-steps, then one interrupted mid-run (Ctrl-C or SIGTERM).
    part = train(config, [train_set], None, tmp_path / "cut", max_steps=2, progress=False)
    assert not part["finished"] and load_checkpoint(tmp_path / "cut" / "checkpoint.pt")["step"] == 2
    original = _Loop.train_step

    def interrupted(self, step, batch):
        if step == 3:
            raise KeyboardInterrupt
        original(self, step, batch)

    monkeypatch.setattr(_Loop, "train_step", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(config, [train_set], None, tmp_path / "cut", progress=False)
    assert load_checkpoint(tmp_path / "cut" / "checkpoint.pt")["step"] == 3
    monkeypatch.setattr(_Loop, "train_step", original)
    done = train(config, [train_set], None, tmp_path / "cut", progress=False)
    assert done["finished"] and done["steps"] == config.steps

    whole = load_checkpoint(tmp_path / "whole" / "final.pt")["model"]
    cut = load_checkpoint(tmp_path / "cut" / "final.pt")["model"]
    assert all(torch.equal(whole[k], cut[k]) for k in whole)
    steps = pd.read_csv(tmp_path / "cut" / "metrics.csv")["step"].tolist()
    assert steps == list(range(1, config.steps + 1))

    with pytest.raises(ValueError, match=r"differs in \['lr'\]"):
        train(tiny(lr=1e-3), [train_set], None, tmp_path / "cut", progress=False)


def test_init_loads_a_model_saved_with_save_pretrained(views, tmp_path):
    train_set, _ = views
    # The folder's architecture differs from the config's: the run takes the folder's.
    saved_config = glpn_config(tiny(hidden_sizes=(8, 16, 32, 32), decoder_hidden_size=16))
    torch.manual_seed(5)
    GLPNForDepthEstimation(saved_config).save_pretrained(tmp_path / "pretrained")
    pretrained = GLPNForDepthEstimation.from_pretrained(tmp_path / "pretrained")
    reference = dict(pretrained.named_parameters())  # not BatchNorm statistics: training moves them

    config = tiny(init=str(tmp_path / "pretrained"), lr=1e-12, lr_min=0, warmup_steps=0, steps=1)
    result = train(config, [train_set], None, tmp_path / "run", progress=False)
    assert result["config"].hidden_sizes == (8, 16, 32, 32)
    assert result["config"].decoder_hidden_size == 16
    weights = load_checkpoint(tmp_path / "run" / "final.pt")["model"]
    close = [torch.allclose(weights[f"glpn.{k}"], v, atol=1e-6) for k, v in reference.items()]
    assert all(close)  # one step at lr 1e-12 leaves the loaded weights in place
    again = train(config, [train_set], None, tmp_path / "run", progress=False)
    assert again["finished"] and again["config"] == result["config"]  # resumes, not refused
