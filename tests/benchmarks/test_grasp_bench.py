"""`bench grasp` on primitives: same episodes for every prior, resume, bad input."""

import json
from pathlib import Path

import pytest

import masslift.benchmarks.grasp as grasp
from masslift.benchmarks.grasp import GraspBenchConfig, parse_priors, run_grasp_bench


def _cfg(lib, out, **kw):
    kw.setdefault("priors", ("oracle", "constant", "none"))
    return GraspBenchConfig(objects=lib, out=out, episodes=4, workers=1, progress=False, **kw)


def test_bench_grasp_runs_and_resumes(prim_library, tmp_path, monkeypatch):
    out = tmp_path / "grasp"
    result = run_grasp_bench(_cfg(prim_library, out))
    summary = result["results"]["summary"]
    # Masses 0.115, 0.216, 0.304, 0.72 kg: the median of an even count is the geometric mean
    # of the middle two, sqrt(0.216 * 0.3045) = 0.2565 kg.
    assert list(summary) == ["oracle", "constant 0.256 kg (median)", "none (max force)"]
    eps = result["episodes"]
    # Every prior sees the same objects with the same seeds; only the prior differs.
    plans = [[(r["episode"], r["seed"], r["object_id"]) for r in eps[k]] for k in summary]
    assert plans[0] == plans[1] == plans[2]
    assert [p[2] for p in plans[0]] == ["p0_box", "p1_cyl", "p2_box", "p3_cyl"]
    assert summary["oracle"]["prior_alde"]["mean"] == 0.0
    assert summary["none (max force)"]["prior_alde"] is None
    for k, s in summary.items():
        assert s["n"] == 4 and 0.0 <= s["success"]["lo"] <= s["success"]["hi"] <= 1.0, k
    # No prior means maximum force: it squeezes harder than the oracle's formula.
    assert (
        summary["none (max force)"]["peak_grip_force_n"]["mean"]
        > summary["oracle"]["peak_grip_force_n"]["mean"]
    )
    for f in ("grasp.json", "grasp.md", "success_vs_prior_alde.png"):
        assert (out / f).is_file()
    # Primitives are plastic_abs: one material row, every prior's episodes in it.
    by_material = result["results"]["by_material"]
    assert list(by_material["oracle"]) == ["plastic_abs"]
    assert by_material["oracle"]["plastic_abs"]["n"] == 4
    first = json.loads((out / "grasp.json").read_text())["results"]

    # Resume: nothing is rerun for unchanged settings ...
    def boom(*a, **k):
        raise AssertionError("episodes rerun although their results were saved")

    monkeypatch.setattr(grasp, "run_episodes", boom)
    again = run_grasp_bench(_cfg(prim_library, out))
    assert json.loads((out / "grasp.json").read_text())["results"] == first
    assert again["episodes"] == eps
    # ... but a changed controller invalidates the saved episodes.
    with pytest.raises(AssertionError, match="rerun"):
        run_grasp_bench(
            _cfg(prim_library, out, controller=grasp.ControllerParams(safety_factor=3.0))
        )


def test_bench_grasp_with_dataset_uses_held_out_objects(prim_library, tiny_dataset):
    from masslift.datagen.reader import RGBDDataset

    assets, median, source = grasp.select_objects(prim_library, tiny_dataset)
    table = RGBDDataset(tiny_dataset, split="all").objects
    assert [a.id for a in assets] == sorted(table.loc[table["split"] == "test", "object_id"])
    assert "training objects" in source and median > 0


def test_parse_priors(tiny_checkpoint):
    ps = parse_priors(
        ["oracle", "noisy:0.3", "constant", "constant:2", "none"], [tiny_checkpoint.parent], 0.5
    )
    assert [p.kind for p in ps] == ["oracle", "noisy", "constant", "constant", "none", "estimator"]
    assert ps[2].env_spec == "constant:0.5" and ps[3].env_spec == "constant:2.0"
    assert ps[5].label == "estimator densenet+pointnet"
    assert ps[5].env_spec == f"estimator:{tiny_checkpoint}"
    copy = tiny_checkpoint.parent.parent / "run_b" / "final.pt"
    copy.parent.mkdir(exist_ok=True)
    copy.write_bytes(tiny_checkpoint.read_bytes())
    twice = parse_priors([], [tiny_checkpoint.parent, copy.parent], 0.5)
    assert [p.label for p in twice] == [
        "estimator densenet+pointnet",
        "estimator densenet+pointnet (run_b)",  # a second run of a variant: named by folder
    ]
    with pytest.raises(ValueError, match="not understood"):
        parse_priors(["magic"], [], 0.5)
    with pytest.raises(ValueError, match="not a number"):
        parse_priors(["noisy:x"], [], 0.5)
    with pytest.raises(ValueError, match="given twice"):
        parse_priors(["oracle", "oracle"], [], 0.5)


def test_bench_grasp_cli_bad_prior(prim_library, tmp_path, capsys):
    from masslift.cli import main

    rc = main(["bench", "grasp", "--objects", str(prim_library), "--priors", "bogus",
               "--out", str(tmp_path / "g"), "--no-progress"])  # fmt: skip
    assert rc == 2
    assert "prior 'bogus' not understood" in capsys.readouterr().err


def test_bench_grasp_with_relative_paths(prim_library, tmp_path, monkeypatch):
    # `make demo` passes paths relative to the checkout (results/demo/...).
    import shutil

    shutil.copytree(prim_library, tmp_path / "objects")
    monkeypatch.chdir(tmp_path)
    cfg = GraspBenchConfig(
        objects=Path("objects"), out=Path("out"), priors=("oracle",), episodes=2, workers=1,
        progress=False,
    )  # fmt: skip
    result = run_grasp_bench(cfg)
    assert not result["results"]["errors"]
    assert (tmp_path / "out" / "grasp.md").is_file()
