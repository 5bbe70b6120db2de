"""``masslift depth train | eval | predict`` on a real (tiny) dataset written by datagen."""

import json

import numpy as np
import pytest
from PIL import Image

from masslift.cli import main
from masslift.datagen.reader import RGBDDataset
from masslift.estimator.depth.predict import white_background_mask

TINY = [
    "--set",
    "hidden_sizes=[8, 16, 24, 32]",
    "--set",
    "depths=[1, 1, 1, 1]",
    "--set",
    "num_attention_heads=[1, 1, 1, 1]",
    "--set",
    "decoder_hidden_size=8",
    "--set",
    "image_size_px=32",
    "--set",
    "batch_size=4",
    "--set",
    "steps=4",
    "--set",
    "warmup_steps=1",
    "--threads",
    "1",
    "--no-progress",
]


@pytest.fixture(scope="module")
def dataset(datagen_dataset):
    """4 primitives x 6 canonical views (3 train objects, 1 test object), rendered by datagen."""
    return datagen_dataset


@pytest.fixture(scope="module")
def images(dataset, tmp_path_factory):
    """The test views as full-frame RGB PNGs, their true depth as .npy and their diagonals."""
    root = tmp_path_factory.mktemp("depth_images")
    (root / "rgb").mkdir()
    (root / "true").mkdir()
    dims = {}
    for i, item in enumerate(RGBDDataset(dataset, "test")):
        stem = f"{item['object_id']}_{item['view']}"
        Image.fromarray(item["rgb"]).save(root / "rgb" / f"{stem}.png")
        np.save(root / "true" / f"{stem}.npy", item["depth_m"])
        dims[stem] = item["dims_m"].tolist()
        if i == 2:
            break
    (root / "dims.json").write_text(json.dumps(dims))
    return root


def test_train_eval_and_predict_commands(dataset, images, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["depth", "train", "--data", str(dataset), "--out", str(run), *TINY]) == 0
    assert "GLPDepth metric (cpu)" in capsys.readouterr().out
    assert json.loads((run / "eval_test.json").read_text())["metrics"]["n_views"] == 6

    assert (
        main(["depth", "eval", "--run", str(run), "--data", str(dataset), "--split", "train"]) == 0
    )
    record = json.loads((run / "eval_train.json").read_text())
    assert record["metrics"]["n_views"] == 18 and record["scale"] == "metric model"
    assert (run / "eval_train.md").read_text().count("| GLPDepth metric (cpu) |") == 1

    out = tmp_path / "pred"
    args = [
        "depth",
        "predict",
        "--run",
        str(run),
        "--images",
        str(images / "rgb"),
        "--out",
        str(out),
    ]
    assert main([*args, "--true-depth", str(images / "true")]) == 0
    assert "has no K" in capsys.readouterr().err  # the Kinect default, with a warning
    stems = sorted(p.stem for p in (images / "rgb").glob("*.png"))
    for stem in stems:
        with Image.open(out / f"{stem}.png") as img:
            depth = np.array(img)
        rgb = np.array(Image.open(images / "rgb" / f"{stem}.png"))
        mask = white_background_mask(rgb)
        assert depth.dtype == np.uint16 and depth.shape == rgb.shape[:2]
        assert np.all(depth[~mask] == 0) and np.all(depth[mask] > 0)
        assert json.loads((out / f"{stem}.json").read_text())["K_source"].startswith("default")
    with Image.open(out / "preview.png") as sheet:
        assert sheet.mode == "RGB" and sheet.height > 120 * len(stems)

    K = tmp_path / "K.json"
    K.write_text(json.dumps([[588.0, 0, 32], [0, 588.0, 24], [0, 0, 1]]))  # for 64 x 48 images
    assert main([*args, "--K", str(K)]) == 2
    assert "K is for another image size" in capsys.readouterr().err
    K.write_text(json.dumps([[588.0, 0, 320], [0, 588.0, 240]]))
    assert main([*args, "--K", str(K)]) == 2
    assert "3 x 3" in capsys.readouterr().err


def test_a_normalized_run_needs_the_dimensions_at_prediction(dataset, images, tmp_path, capsys):
    run = tmp_path / "run"
    assert (
        main(["depth", "train", "--data", str(dataset), "--normalize", "--out", str(run), *TINY])
        == 0
    )
    assert "dims given" in capsys.readouterr().out
    args = ["depth", "predict", "--run", str(run), "--images", str(images / "rgb")]
    assert main([*args, "--out", str(tmp_path / "a")]) == 2
    assert "bbox_diag_m" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "b"), "--dims", str(images / "dims.json")]) == 0
    first = sorted((tmp_path / "b").glob("*.json"))[0]
    assert json.loads(first.read_text())["scale"].startswith("dims given")


def test_bad_inputs_are_clear_command_line_errors(dataset, tmp_path, capsys):
    missing = tmp_path / "missing"
    args = ["depth", "train", "--data", str(dataset), "--out", str(tmp_path / "run"), *TINY]
    assert main([*args, "--init", str(missing)]) == 2
    assert f"--init {missing}: folder not found" in capsys.readouterr().err
    assert main([*args, "--set", "target=depth"]) == 2
    assert "target='depth'" in capsys.readouterr().err

    white = tmp_path / "white"
    white.mkdir()
    Image.fromarray(np.full((48, 64, 3), 255, dtype=np.uint8)).save(white / "empty.png")
    run = tmp_path / "run2"
    assert main(["depth", "train", "--data", str(dataset), "--out", str(run), *TINY]) == 0
    predict = ["depth", "predict", "--run", str(run), "--images", str(white)]
    assert main([*predict, "--out", str(tmp_path / "p")]) == 2
    assert "no object pixels" in capsys.readouterr().err


def test_predict_skips_a_bad_image_records_it_and_goes_on(dataset, images, tmp_path, capsys):
    folder = tmp_path / "mixed"
    folder.mkdir()
    good = sorted((images / "rgb").glob("*.png"))[0]
    (folder / good.name).write_bytes(good.read_bytes())
    Image.fromarray(np.full((48, 64, 3), 255, dtype=np.uint8)).save(folder / "a_white.png")
    run = tmp_path / "run"
    assert main(["depth", "train", "--data", str(dataset), "--out", str(run), *TINY]) == 0
    out = tmp_path / "p"
    assert (
        main(["depth", "predict", "--run", str(run), "--images", str(folder), "--out", str(out)])
        == 1
    )
    assert "1 image(s) failed" in capsys.readouterr().err
    failures = json.loads((out / "failures.json").read_text())
    assert [f["image"] for f in failures] == ["a_white.png"]
    assert "no object pixels" in failures[0]["error"]
    assert (out / f"{good.stem}.png").is_file() and not (out / "a_white.png").exists()
