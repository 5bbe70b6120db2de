"""The CLI on a real (tiny) dataset written by ``masslift datagen``, and DDP through torchrun."""

import json
import os
import subprocess
import sys

import pytest

from masslift.cli import build_parser, main
from masslift.datagen.generate import DatagenConfig
from masslift.datagen.run import RunOptions, generate_dataset
from masslift.estimator.checkpoint import load_checkpoint
from masslift.estimator.cli import train_options
from masslift.estimator.train_config import train_config

SMALL = [
    "--epochs",
    "1",
    "--image-size",
    "32",
    "--n-points",
    "64",
    "--batch-size",
    "4",
    "--threads",
    "1",
    "--set",
    "calibration_fraction=0",  # every training object trains: the step counts rely on it
]


@pytest.fixture(scope="module")
def dataset(datagen_dataset):
    """4 primitives x 6 canonical views (3 train objects, 1 test object), rendered by datagen."""
    return datagen_dataset


def test_train_eval_and_fit_density_commands(dataset, tmp_path, capsys):
    fit = tmp_path / "density.json"
    assert main(["fit-density", str(dataset), "--out", str(fit)]) == 0
    assert "3 objects" in capsys.readouterr().out
    activation = json.loads(fit.read_text())["activation"]
    assert activation["b"] > 0

    run = tmp_path / "run"
    args = [
        "train",
        "--data",
        str(dataset),
        "--model",
        "densenet+pointnet",
        "--out",
        str(run),
        "--density",
        str(fit),
        "--no-progress",
        *SMALL,
    ]
    assert main(args) == 0
    assert "| densenet+pointnet |" in capsys.readouterr().out
    final = load_checkpoint(run / "final.pt")
    assert final["config"].model.heads.density.b == pytest.approx(activation["b"])
    assert final["metrics"]["n"] == 6 and final["step"] == 5  # 18 views / 4 = 4 full + one of 2

    assert main(["eval", "--run", str(run), "--data", str(dataset), "--split", "train"]) == 0
    out = capsys.readouterr().out
    label = "mobilenet_v3_small+pointnet"  # the cpu preset's encoder names the run's row
    assert f"| {label} |" in out and "| 18 |" in out
    assert json.loads((run / "eval_train.json").read_text())[label]["n"] == 18


def test_cli_fills_the_preset_and_reports_bad_input(dataset, tmp_path, capsys):
    parser = build_parser()
    args = parser.parse_args(
        [
            "train",
            "--data",
            "d",
            "--model",
            "densenet+dgcnn",
            "--out",
            "o",
            "--preset",
            "paper",
            "--lr-max",
            "1e-4",
            "--density",
            "data",
            "--seed",
            "5",
        ]
    )
    config = train_config(args.model, args.preset, **train_options(args))
    assert (config.preprocess.image_size, config.epochs, config.seed) == (224, 25, 5)
    assert config.optim.lr_max == 1e-4 and config.density_source == "data"
    assert config.model.variant == "densenet+dgcnn"

    assert (
        main(
            [
                "train",
                "--data",
                str(tmp_path / "missing"),
                "--model",
                "densenet",
                "--out",
                str(tmp_path / "r"),
            ]
        )
        == 2
    )
    assert "missing" in capsys.readouterr().err
    assert main(["eval", "--run", str(tmp_path), "--data", str(dataset)]) == 2
    assert "no final.pt or checkpoint.pt" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text('{"a": 1.0, "b": -1.0, "c": 0.0}')
    assert (
        main(
            [
                "train",
                "--data",
                str(dataset),
                "--model",
                "densenet",
                "--out",
                str(tmp_path / "r"),
                "--density",
                str(tmp_path / "bad.json"),
            ]
        )
        == 2
    )
    assert "b > 0" in capsys.readouterr().err


def test_bench_commands_print_timings(capsys):
    assert main(["bench", "infer", "--repeats", "2", "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert "random weights (timing only)" in out and "batch 1: median" in out
    args = ["bench", "train", "--models", "densenet", "densenet", "--steps", "1", "--threads", "1"]
    assert main(args) == 0
    assert capsys.readouterr().out.count("| densenet | 64 | - | 32 |") == 2
    args = ["bench", "train", "--models", "densenet", "--steps", "1", "--threads", "1"]
    assert main([*args, "--set", "preprocess.image_size=32", "--set", "batch_size=4"]) == 0
    assert "| densenet | 32 | - | 4 |" in capsys.readouterr().out


@pytest.mark.slow  # ~20-40 s: two processes each import torch and train DenseNet-121
def test_torchrun_two_gloo_processes_end_with_identical_weights(dataset, tmp_path):
    run = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "masslift.estimator.train",
        "--data",
        str(dataset),
        "--model",
        "densenet+pointnet",
        "--out",
        str(run),
        "--no-progress",
        *SMALL,
    ]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    final = load_checkpoint(run / "final.pt")
    ranks = final["distributed"]["rank_checksums"]
    assert final["distributed"]["world_size"] == 2 and len(ranks) == 2 and ranks[0] == ranks[1]
    # 18 views over 2 ranks of 2 views per step: 9 per rank = 4 steps of 2 (+ one dropped).
    assert final["step"] == 4 and final["metrics"]["n"] == 6


def test_train_on_object_and_tabletop_renders_of_the_same_objects(dataset, tmp_path, capsys):
    table = tmp_path / "table"
    config = DatagenConfig(scene="tabletop", test_fraction=0.25)
    objects = dataset.parent / "objects"
    generate_dataset(objects, table, config, RunOptions(workers=1, progress=False))
    # Same objects, seed and fraction: the same object-level split, so no test object leaks.
    split = json.loads((dataset / "split.json").read_text())
    assert json.loads((table / "split.json").read_text()) == split
    run = tmp_path / "run"
    argv = ["train", "--data", str(dataset), str(table), "--model", "densenet+pointnet"]
    assert main([*argv, "--out", str(run), "--no-progress", *SMALL]) == 0
    capsys.readouterr()
    final = load_checkpoint(run / "final.pt")
    # 18 object + 3 x 5 tabletop views pooled -> 8 batches of 4 (a last view of one is
    # dropped); the first set's test split.
    assert final["step"] == 8 and final["metrics"]["n"] == 6
    assert set(json.loads((run / "skipped.json").read_text())) == {"data", "data2", "test"}


def test_set_overrides_parse_json_values_and_reject_bad_items():
    from masslift.estimator.cli import parse_overrides

    got = parse_overrides(["model.heads.uncertainty=gaussian", "max_steps=5", "model.geometry=true",
                           "exclude_categories=[\"mug\", \"vase\"]"])  # fmt: skip
    assert got == {
        "model.heads.uncertainty": "gaussian",
        "max_steps": 5,
        "model.geometry": True,
        "exclude_categories": ("mug", "vase"),
    }
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        parse_overrides(["no_equals_sign"])
