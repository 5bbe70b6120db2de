import json

import numpy as np
from PIL import Image

from masslift.cli import main
from masslift.datagen.bench import run_benchmark


def test_datagen_command_with_preview_and_exit_codes(library, tmp_path, capsys):
    out, sheet = tmp_path / "data", tmp_path / "sheet.png"
    argv = ["datagen", "--objects", str(library), "--out", str(out), "--workers", "1"]
    rc = main([*argv, "--no-progress", "--preview", str(sheet), "--preview-object", "cyl_a"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "3 objects rendered" in printed and "42 views" in printed
    with Image.open(sheet) as img:
        pixels = np.asarray(img.convert("RGB"))
    # 14 views in 2 columns of (RGB | depth) pairs at half size, plus labels.
    assert pixels.shape[1] == 2 * 640 and pixels.shape[0] > 7 * 240
    assert (pixels < 250).any(axis=2).mean() > 0.02  # not a blank sheet
    (library / "broken").mkdir()
    (library / "broken" / "object.json").write_text("[]")
    assert main([*argv, "--no-progress"]) == 1  # a failed object is reported in the exit code
    assert "failed broken" in capsys.readouterr().out
    assert main(["datagen", "--objects", str(tmp_path / "none"), "--out", str(out)]) == 2
    assert "object library folder not found" in capsys.readouterr().err


def test_bench_reports_views_per_second_and_identity(library, tmp_path):
    result = run_benchmark(objects_dir=library, max_workers=2)
    one, two = result["runs"]
    assert one["views"] == two["views"] == 42 and (one["workers"], two["workers"]) == (1, 2)
    assert one["views_per_s_per_process"] > 0 and two["views_per_s_wall"] > 0
    assert result["identical_across_workers"] is True
    assert set(result["targets"]) >= {"met_per_process", "met_wall"}
    json.dumps(result)  # serialisable for --out
