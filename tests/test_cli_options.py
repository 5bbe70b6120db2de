"""Command-line options that no other test passes: each reaches the setting it names.

The handlers' workers are replaced by fakes that record what they were given, so these tests
check the command line's plumbing only (the settings themselves are tested where they act).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from masslift.cli import build_parser, main


def _capture(monkeypatch, module, name, result=None):
    """Replace ``module.name`` by a fake that records its arguments and returns ``result``."""
    seen: dict = {}

    def fake(*args, **kwargs):
        seen["args"], seen["kwargs"] = args, kwargs
        return result(*args, **kwargs) if callable(result) else result

    monkeypatch.setattr(module, name, fake)
    return seen


@pytest.fixture
def torch_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def test_bench_mass_baseline_and_bootstrap_options(monkeypatch, tmp_path, torch_threads):
    from masslift.benchmarks import mass

    seen = _capture(monkeypatch, mass, "run_mass_bench", {"markdown": ""})
    argv = ["bench", "mass", "--data", str(tmp_path), "--out", str(tmp_path / "o"), "--runs",
            str(tmp_path / "run"), "--no-baselines", "--fit-views", "40", "--bootstrap", "300",
            "--threads", "1"]  # fmt: skip
    assert main(argv) == 0
    (cfg,) = seen["args"]
    assert (cfg.baselines, cfg.fit_views, cfg.n_resamples) == (False, 40, 300)


def test_bench_grasp_split_and_controller_options(monkeypatch, tmp_path):
    from masslift.benchmarks import grasp

    seen = _capture(monkeypatch, grasp, "run_grasp_bench", {"markdown": ""})
    argv = ["bench", "grasp", "--objects", str(tmp_path), "--out", str(tmp_path / "o"),
            "--test-fraction", "0.3", "--safety-factor", "2.5", "--friction-guess", "0.6",
            "--lift-accel", "1.5"]  # fmt: skip
    assert main(argv) == 0
    (cfg,) = seen["args"]
    assert cfg.test_fraction == 0.3
    assert cfg.controller.overrides() == {
        "safety_factor": 2.5, "friction_guess": 0.6, "lift_accel_m_s2": 1.5,
    }  # fmt: skip


def test_bench_export_views_and_speed_options(monkeypatch, tmp_path):
    from masslift.benchmarks import export_views, speed

    views = _capture(monkeypatch, export_views, "export_views",
                     {"objects": 0, "source": "x", "csv": "views.csv"})  # fmt: skip
    argv = ["bench", "export-views", "--objects", str(tmp_path), "--out", str(tmp_path / "v"),
            "--test-fraction", "0.25"]  # fmt: skip
    assert main(argv) == 0
    assert views["args"][4] == 0.25
    timed = _capture(monkeypatch, speed, "run_speed_bench", {"markdown": ""})
    argv = ["bench", "speed", "--out", str(tmp_path / "s"), "--env-steps", "50",
            "--train-steps", "2"]  # fmt: skip
    assert main(argv) == 0
    (cfg,) = timed["args"]
    assert (cfg.env_steps, cfg.train_steps) == (50, 2)


def test_bench_datagen_options(monkeypatch, capsys):
    from masslift.datagen import bench

    seen = _capture(monkeypatch, bench, "run_benchmark", {})
    assert main(["bench", "datagen", "--n-objects", "6", "--max-workers", "1"]) == 0
    assert seen["args"] == (None, 6, 1)
    capsys.readouterr()


def test_datagen_view_distance_and_split_options():
    from masslift.datagen.cli import config_from_args

    argv = ["datagen", "--objects", "o", "--out", "d", "--views", "canonical", "--distance",
            "max_dim", "--distance-factor", "2.5", "--test-fraction", "0.2"]  # fmt: skip
    config = config_from_args(build_parser().parse_args(argv))
    assert (config.view_set, config.distance_mode) == ("canonical", "max_dim")
    assert (config.distance_factor, config.test_fraction) == (2.5, 0.2)


def test_assets_build_category_shapenetsem_and_coacd_options(monkeypatch, tmp_path):
    from masslift.assets import shapenetsem
    from masslift.assets.cli import _settings, plan_jobs

    parse = build_parser().parse_args
    args = parse(["assets", "build", "--source", "procedural", "--count", "2", "--category",
                  "mug", "--out", str(tmp_path)])  # fmt: skip
    jobs, _ = plan_jobs(args)
    assert [j.category for j in jobs] == ["mug", "mug"]
    seen = _capture(monkeypatch, shapenetsem, "scan_shapenetsem", ([], {}))
    meta = tmp_path / "meta.csv"
    args = parse(["assets", "build", "--source", "shapenetsem", "--root", str(tmp_path),
                  "--metadata", str(meta), "--limit", "3", "--out", str(tmp_path / "lib"),
                  "--coacd-timeout-s", "9", "--coacd-max-hulls", "7", "--coacd-resolution", "500",
                  "--coacd-preprocess", "off", "--coacd-preprocess-resolution", "30",
                  "--coacd-mcts-iterations", "60", "--coacd-mcts-nodes", "10",
                  "--coacd-mcts-depth", "2", "--coacd-seed", "4"])  # fmt: skip
    plan_jobs(args)
    root, metadata, filt = seen["args"]
    assert (root, metadata, filt.limit) == (tmp_path, meta, 3)
    settings = _settings(args)
    coacd = settings.decompose.coacd
    assert settings.decompose.timeout_s == 9.0
    assert (coacd.max_convex_hull, coacd.resolution, coacd.preprocess_mode) == (7, 500, "off")
    assert (coacd.preprocess_resolution, coacd.mcts_iterations, coacd.mcts_nodes) == (30, 60, 10)
    assert (coacd.mcts_max_depth, coacd.seed) == (2, 4)


def test_rollout_controller_options(monkeypatch, tmp_path, capsys):
    from masslift.envs import rollout

    seen = _capture(monkeypatch, rollout, "run_rollouts", {"records": []})
    argv = ["rollout", "--objects", str(tmp_path), "--json", "--no-progress",
            "--safety-factor", "3", "--lift-accel", "1.0", "--friction-guess", "0.5"]  # fmt: skip
    assert main(argv) == 0
    cfg = seen["args"][0]
    assert (cfg.controller.safety_factor, cfg.controller.lift_accel_m_s2) == (3.0, 1.0)
    assert cfg.controller.friction_guess == 0.5
    capsys.readouterr()


def test_view_options_parse():
    args = build_parser().parse_args(
        ["view", "--objects", "o", "--object-id", "mug_1", "--safety-factor", "3"]
    )
    assert (args.object_id, args.safety_factor) == ("mug_1", 3.0)


def test_rl_train_algorithm_budget_and_split_options(monkeypatch, tmp_path, capsys):
    from masslift.rl import train

    seen = _capture(monkeypatch, train, "train", {"eval": []})
    argv = ["rl", "train", "--objects", str(tmp_path), "--out", str(tmp_path / "run"),
            "--algo", "sac", "--timesteps", "64", "--test-fraction", "0.4",
            "--checkpoint-every", "32", "--bc-epochs", "5"]  # fmt: skip
    assert main(argv) == 0
    (cfg,) = seen["args"]
    assert (cfg.algo, cfg.timesteps, cfg.test_fraction) == ("sac", 64, 0.4)
    assert (cfg.checkpoint_every_steps, cfg.bc_epochs) == (32, 5)
    capsys.readouterr()


def test_depth_device_and_diagonal_options(monkeypatch, tmp_path, capsys, torch_threads):
    from masslift.estimator.depth import predict

    def fake(run, images, out, **kwargs):
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "failures.json").write_text(json.dumps([]))
        return []

    seen = _capture(monkeypatch, predict, "predict_folder", fake)
    argv = ["depth", "predict", "--run", "r", "--images", str(tmp_path), "--out",
            str(tmp_path / "d"), "--bbox-diag-m", "0.3", "--device", "cuda:1", "--threads", "1"]  # fmt: skip
    assert main(argv) == 0
    assert seen["kwargs"]["bbox_diag_m"] == 0.3 and seen["kwargs"]["device"] == "cuda:1"
    for command in ("train", "eval"):
        base = ["depth", command, "--data", "d", "--out", "o"]
        base += ["--run", "r"] if command == "eval" else []
        assert build_parser().parse_args([*base, "--device", "cuda"]).device == "cuda"
    capsys.readouterr()
