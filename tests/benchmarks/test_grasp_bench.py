"""`bench grasp` on primitives: same episodes for every prior, resume, bad input."""

import json
import math
from pathlib import Path

import pytest

import masslift.benchmarks.grasp as grasp
import masslift.benchmarks.grasp_tuning as tuning_mod
import masslift.envs.episodes as episodes_mod
from masslift.benchmarks.grasp import GraspBenchConfig, run_grasp_bench
from masslift.benchmarks.grasp_report import grasp_markdown
from masslift.datagen.split import select_objects
from masslift.envs.priors import parse_priors


def _cfg(lib, out, **kw):
    kw.setdefault("priors", ("oracle", "constant", "none"))
    kw.setdefault("episodes", 4)
    return GraspBenchConfig(objects=lib, out=out, workers=1, progress=False, **kw)


def test_bench_grasp_runs_and_resumes(prim_library, tmp_path, monkeypatch):
    out = tmp_path / "grasp"
    result = run_grasp_bench(_cfg(prim_library, out))
    summary = result["results"]["summary"]
    # The seeded half split holds out p1_cyl and p3_cyl; the training masses are 0.216 and
    # 0.72 kg, and the median of an even count is the geometric mean: sqrt(0.216 * 0.72).
    assert list(summary) == ["oracle", "constant 0.394 kg (median)", "none (max force)"]
    eps = result["episodes"]
    # Every prior sees the same objects with the same seeds; only the prior differs.
    plans = [[(r["episode"], r["seed"], r["object_id"]) for r in eps[k]] for k in summary]
    assert plans[0] == plans[1] == plans[2]
    assert [p[2] for p in plans[0]] == ["p1_cyl", "p3_cyl", "p1_cyl", "p3_cyl"]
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
    # Headroom: the oracle's success minus the constant's, on the same episodes.
    gap = summary["constant 0.394 kg (median)"]["success_gap_to_oracle"]
    assert result["results"]["headroom"]["constant 0.394 kg (median)"]["diff"] == -gap["diff"]
    stored = json.loads((out / "grasp.json").read_text())
    first = stored["results"]
    # The report renders from the stored data alone (what the demo reprints).
    md = grasp_markdown(stored["results"], stored["settings"])
    assert md == result["markdown"] and (out / "grasp.md").read_text().startswith(md)

    # Resume: nothing is rerun for unchanged settings ...
    def boom(*a, **k):
        raise AssertionError("episodes rerun although their results were saved")

    monkeypatch.setattr(episodes_mod, "_run_chunk", boom)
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

    split = select_objects(prim_library, tiny_dataset)
    table = RGBDDataset(tiny_dataset, split="all").objects
    assert [a.id for a in split.test] == sorted(table.loc[table["split"] == "test", "object_id"])
    assert [a.id for a in split.train] == sorted(table.loc[table["split"] == "train", "object_id"])
    assert str(tiny_dataset) in split.source and split.constant_kg > 0


def test_fixed_force_baseline_ignores_the_prior_and_best_force_is_tuned_on_train(
    prim_library, tmp_path
):
    cfg = _cfg(
        prim_library, tmp_path / "g", priors=("oracle", "fixed:7", "fixed:best"), tune_episodes=2
    )
    result = run_grasp_bench(cfg)
    tuning = result["results"]["fixed_force_tuning"]
    rates = {c["force_n"]: c["success"] for c in tuning["candidates"]}
    assert sorted(rates) == list(tuning_mod.FIXED_FORCE_GRID_N) and tuning["train_objects"] == 2
    assert rates[tuning["force_n"]] == max(rates.values())
    best = f"best fixed {tuning['force_n']:g} N"
    assert list(result["results"]["summary"]) == ["oracle", "fixed 7 N", best]
    for label, force in (("fixed 7 N", 7.0), (best, tuning["force_n"])):
        records = result["episodes"][label]
        # No mass in the observation; the same squeeze on light and heavy objects alike.
        assert all(r["mass_prior_kg"] is None and r["grip_command_n"] == force for r in records)
        # Tuned on the training objects only: none of their episodes is an evaluation episode.
        assert {r["object_id"] for r in records} == {"p1_cyl", "p3_cyl"}
    tuned = json.loads((tmp_path / "g" / "tuning" / "fixed_8_N" / "chunk_00000.json").read_text())[
        "records"
    ]
    assert {r["object_id"] for r in tuned} == {"p0_box", "p2_box"}
    assert set(result["results"]["headroom"]) == {"fixed 7 N", best}
    assert "### Headroom" in result["markdown"] and "Best fixed force" in result["markdown"]
    # Every other prior is paired with the best fixed force too; it is not paired with itself.
    summary = result["results"]["summary"]
    to_best = summary["fixed 7 N"]["success_gap_to_best_fixed"]
    ref = {r["episode"]: r["success"] for r in result["episodes"][best]}
    diffs = [r["success"] - ref[r["episode"]] for r in result["episodes"]["fixed 7 N"]]
    assert to_best["diff"] == pytest.approx(sum(diffs) / len(diffs)) and to_best["n"] == len(diffs)
    assert "success_gap_to_best_fixed" not in summary[best]
    assert "minus the best fixed force's" in result["markdown"]


def test_parse_priors(tiny_checkpoint):
    run = tiny_checkpoint.parent
    ps = parse_priors(["oracle", "noisy:0.3", "constant", "constant:2", "none", f"estimator:{run}"],
                      (0.5, None))  # fmt: skip
    assert [p.kind for p in ps] == ["oracle", "noisy", "constant", "constant", "none", "estimator"]
    assert ps[2].env_spec == "constant:0.5" and ps[3].env_spec == "constant:2.0"
    assert ps[5].label == "estimator mobilenet_v3_small+pointnet"  # the cpu preset's encoder
    assert ps[5].env_spec == f"estimator:{tiny_checkpoint}"
    copy = tiny_checkpoint.parent.parent / "run_b" / "final.pt"
    copy.parent.mkdir(exist_ok=True)
    copy.write_bytes(tiny_checkpoint.read_bytes())
    twice = parse_priors([f"estimator:{run}", f"estimator:{copy.parent}"])
    assert (
        [p.label for p in twice]
        == [
            "estimator mobilenet_v3_small+pointnet",
            "estimator mobilenet_v3_small+pointnet (run_b)",  # a second run of a variant: named by folder
        ]
    )
    with pytest.raises(ValueError, match="not understood"):
        parse_priors(["magic"])
    with pytest.raises(ValueError, match="not a number"):
        parse_priors(["noisy:x"])
    with pytest.raises(ValueError, match="given twice"):
        parse_priors(["oracle", "oracle"])
    with pytest.raises(ValueError, match="bare constant is the training objects' median"):
        parse_priors(["constant"])
    fixed = parse_priors(["fixed:12", "fixed:best"])
    assert fixed[0].env_spec == "none" and fixed[0].controller == (("fixed_grip_force_n", 12.0),)
    assert fixed[1].kind == "fixed-best"
    for bad in ("fixed:", "fixed:-3", "fixed:strong"):
        with pytest.raises(ValueError, match="fixed"):
            parse_priors([bad])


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


def test_bench_grasp_carry_tunes_force_and_acceleration(prim_library, tmp_path):
    cfg = _cfg(prim_library, tmp_path / "c", priors=("oracle", "fixed:best"), task="carry",
               tune_episodes=2, episodes=2)  # fmt: skip
    result = run_grasp_bench(cfg)
    tuning = result["results"]["fixed_force_tuning"]
    grid = {(c["force_n"], c["accel_m_s2"]) for c in tuning["candidates"]}
    assert grid == {(f, a) for f in tuning_mod.FIXED_FORCE_GRID_N for a in (1.5, 2.5)}
    label = f"best fixed {tuning['force_n']:g} N @ {tuning['accel_m_s2']:g} m/s²"
    assert list(result["results"]["summary"]) == ["oracle", label]
    assert all("placed" in r for r in result["episodes"]["oracle"])
    assert result["markdown"].startswith("### Carry success by mass prior")
    with pytest.raises(ValueError, match="task 'throw'"):
        _cfg(prim_library, tmp_path / "x", task="throw")


def test_bench_grasp_with_a_python_and_a_csv_prior(prim_library, tmp_path):
    example = Path(__file__).parents[2] / "docs" / "examples" / "box_density.py"
    table = tmp_path / "preds.csv"
    table.write_text("object_id,mass_kg\n" + "".join(f"{p},0.3\n" for p in ("p1_cyl", "p3_cyl")))
    cfg = _cfg(prim_library, tmp_path / "g", priors=("oracle", f"python:{example}:make",
                                                     f"csv:{table}"))  # fmt: skip
    summary = run_grasp_bench(cfg)["results"]["summary"]
    assert list(summary) == ["oracle", f"python {example}:make", "csv preds.csv"]
    assert summary["csv preds.csv"]["kind"] == "csv" and summary["csv preds.csv"]["n"] == 4
    assert summary[f"python {example}:make"]["prior_alde"]["mean"] > 0
    table.write_text("object_id,mass_kg\np1_cyl,0.3\n")  # p3_cyl missing: its episodes fail
    result = run_grasp_bench(_cfg(prim_library, tmp_path / "h", priors=("oracle", f"csv:{table}")))
    errors = result["results"]["errors"]["csv preds.csv"]
    assert len(errors) == 2 and "no row for object 'p3_cyl'" in errors[0]["error"]
    with pytest.raises(ValueError, match="has no function 'nope'"):
        parse_priors([f"python:{example}:nope"])


def test_carry_failures_are_told_apart_from_lift_failures(prim_library):
    from masslift.envs.carry import MassCarryEnv
    from masslift.envs.lift import MassLiftEnv

    base = {"crushed": False, "slipped": False, "grasped": False}
    lift, carry = MassLiftEnv(prim_library), MassCarryEnv(prim_library)
    assert lift._failure_cause(base) == carry._failure_cause(base) == "not grasped"
    assert lift._failure_cause(base | {"grasped": True}) == "grasped, not held"
    assert carry._failure_cause(base | {"grasped": True}) == "not placed in time"
    assert carry._failure_cause(base | {"grasped": True, "slipped": True}) == "slipped"
    # A carry ends with the fingers open: its grasped is whether it was lifted off in a grasp.
    carry.reset(seed=0)
    assert (
        carry.evaluate()["grasped"] is False and carry.evaluate()["failure_cause"] == "not grasped"
    )
    lift.close()
    carry.close()
    from masslift.benchmarks.grasp_table import failure_table

    carry_table = failure_table({"fixed": {"not placed in time": {"no prior": 2}}})
    assert carry_table.splitlines()[0].endswith("| not placed in time |")
    assert "| fixed | 0 | 0 | 0 | 0 | 2 (2 no prior) |" in carry_table


def test_the_constant_prior_carries_the_spread_of_the_training_masses(prim_library, tmp_path):
    import numpy as np

    split = select_objects(prim_library, None)
    masses = [a.mass_kg for a in split.train]
    assert split.constant_sigma_log == pytest.approx(float(np.std(np.log(masses))), rel=1e-12)
    ps = parse_priors(["constant", "constant:2", "constant:2:0.5"], (0.5, 0.7))
    assert [p.env_spec for p in ps] == ["constant:0.5:0.7", "constant:2.0", "constant:2.0:0.5"]
    assert [p.label for p in ps] == [
        "constant 0.5 kg (median)",
        "constant 2 kg",
        "constant 2 kg σ=0.5",
    ]
    with pytest.raises(ValueError, match="needs a finite non-negative number"):
        parse_priors(["constant:2:-0.5"])


def test_grip_z_best_is_chosen_per_prior_from_the_grid_on_training_objects(prim_library, tmp_path):
    cfg = _cfg(prim_library, tmp_path / "z", priors=("oracle", "noisy:0.5"), tune_grip_z=True,
               tune_episodes=2, episodes=2)  # fmt: skip
    result = run_grasp_bench(cfg)
    tuning = result["results"]["grip_z_tuning"]
    assert list(tuning) == ["noisy σ=0.5"]  # the oracle's sigma is 0: z cannot matter
    rows = tuning["noisy σ=0.5"]["candidates"]
    assert [r["z"] for r in rows] == list(tuning_mod.GRIP_Z_GRID) and all(
        r["episodes"] == 2 for r in rows
    )
    z = tuning["noisy σ=0.5"]["z"]
    best = max(r["success"] for r in rows)
    # The most successes (a crush is a failure), then fewer crushes, then the smaller z.
    ties = [r for r in rows if r["success"] == best]
    fewest = min(r["crushed"] for r in ties)
    assert z == min(r["z"] for r in ties if r["crushed"] == fewest)
    label = f"noisy σ=0.5, z={z:g}"
    assert list(result["results"]["summary"]) == ["oracle", label]
    # Tuned on the training objects only; evaluated on the test objects with the chosen z.
    tuned = json.loads(
        (tmp_path / "z" / "tuning" / "noisy_0.5_z_2.5" / "chunk_00000.json").read_text()
    )
    assert {r["object_id"] for r in tuned["records"]} == {"p0_box", "p2_box"}
    assert {r["object_id"] for r in result["episodes"][label]} == {"p1_cyl", "p3_cyl"}
    stored = json.loads((tmp_path / "z" / "grasp.json").read_text())
    assert stored["results"]["grip_z_tuning"]["noisy σ=0.5"]["z"] == z
    assert dict(stored["settings"]["priors"][1]["controller"]) == {"grip_z": z}
    assert (
        "Risk-aware grip" in result["markdown"] and f"noisy σ=0.5: z = {z:g}" in result["markdown"]
    )
    with pytest.raises(ValueError, match="choose one"):
        _cfg(prim_library, tmp_path / "x", tune_grip_z=True,
             controller=grasp.ControllerParams(grip_z=1.0))  # fmt: skip


def test_a_fixed_grip_z_grips_harder_for_an_unsure_prior(prim_library, tmp_path):
    plain = run_grasp_bench(_cfg(prim_library, tmp_path / "a", priors=("noisy:0.5",), episodes=2))
    risky = run_grasp_bench(_cfg(prim_library, tmp_path / "b", priors=("noisy:0.5",), episodes=2,
                                 controller=grasp.ControllerParams(grip_z=1.0)))  # fmt: skip
    (a,), (b,) = plain["episodes"].values(), risky["episodes"].values()
    for r, s in zip(a, b, strict=True):
        assert r["mass_prior_kg"] == s["mass_prior_kg"] and r["mass_prior_sigma_log"] == 0.5
        assert s["grip_command_n"] == pytest.approx(min(r["grip_command_n"] * math.exp(0.5), 150.0))
    assert "z = 1 (σ: the prior's mass_prior_sigma)" in risky["markdown"]


def test_bench_grasp_cli_bad_grip_z(prim_library, tmp_path, capsys):
    from masslift.cli import main

    rc = main(["bench", "grasp", "--objects", str(prim_library), "--grip-z", "high",
               "--out", str(tmp_path / "g"), "--no-progress"])  # fmt: skip
    assert rc == 2
    assert "--grip-z must be a number or best, got 'high'" in capsys.readouterr().err


def test_prior_views_fuse_more_robot_views_and_are_part_of_the_fingerprint(prim_library, tmp_path):
    example = Path(__file__).parents[2] / "docs" / "examples" / "box_density.py"
    priors = (f"python:{example}:make",)
    one = run_grasp_bench(_cfg(prim_library, tmp_path / "g", priors=priors))
    three = run_grasp_bench(_cfg(prim_library, tmp_path / "g", priors=priors, prior_views=3))
    label = f"python {example}:make"
    a, b = (r["results"]["summary"][label]["prior_alde"]["mean"] for r in (one, three))
    assert a != b  # the same episodes, other views: other estimates (not the stored records)
    with pytest.raises(ValueError, match="prior_views"):
        _cfg(prim_library, tmp_path / "x", priors=priors, prior_views=0)
