"""The demo's stage plan and its resume logic (stages replaced by a recorder: no real work)."""

import json
from pathlib import Path

import pytest

import masslift.benchmarks.demo as demo
from masslift.benchmarks.demo import (
    PROFILES,
    DemoProfile,
    _cmd,
    demo_stages,
    estimator_headline,
    estimator_story,
    run_demo,
)
from masslift.cli import build_parser

_RATE = {"rate": 0.9, "lo": 0.8, "hi": 0.95}
FAKE = {
    "mass": {"results": {"summary": {"densenet+pointnet": {"alde": 0.31, "q": 0.82}}}},
    "grasp": {
        "results": {
            "summary": {
                "oracle": {"kind": "oracle", "success": _RATE},
                "estimator densenet+pointnet": {
                    "kind": "estimator",
                    "prior_alde": {"mean": 0.52},
                    "prior_within_2x": {"rate": 0.61},
                    "success": _RATE,
                    "success_gap_to_oracle": {"diff": -0.05, "lo": -0.1, "hi": 0.0},
                },
            }
        }
    },
}


def test_cmd_builds_argv():
    argv = _cmd("bench mass", data="a b", runs=["r1", "r2"], seed=0, no_progress=True, epochs=None)
    assert argv == [
        "bench",
        "mass",
        "--data",
        "a b",
        "--runs",
        "r1",
        "r2",
        "--seed",
        "0",
        "--no-progress",
    ]


def _same_call(stage, args) -> None:
    """The stage's library call is what its printed command runs (the command field aside)."""
    import dataclasses

    from masslift.assets.cli import plan_jobs
    from masslift.benchmarks.cli import grasp_config, mass_config
    from masslift.datagen.cli import config_from_args
    from masslift.estimator.cli import train_options

    call = stage.run
    if stage.name == "objects":
        assert call.args[:3] == (args.count, args.seed, args.preset) and call.args[3] == args.out
        jobs, _ = plan_jobs(args)
        from masslift.assets.build import ProceduralJob

        n, seed, library = call.args[:3]
        assert jobs == [ProceduralJob(i, seed, preset=library) for i in range(n)]
    elif "dataset" in stage.name:
        assert call.args[2] == config_from_args(args) and call.args[1] == args.out
    elif stage.name.startswith("train "):
        given = {k: v for k, v in train_options(args).items() if v not in (None, {})}
        assert given == {k: call.keywords[k] for k in given}
        assert [str(d) for d in call.args[0]] == [str(d) for d in args.data]
        assert call.keywords["preset"] == args.preset and call.args[1] == args.model
    else:
        made = (mass_config if stage.name == "bench mass" else grasp_config)(args)
        assert dataclasses.replace(made, command=None) == dataclasses.replace(
            call.args[1], command=None
        )


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_every_stage_is_a_valid_command_that_its_library_call_matches(name, tmp_path):
    stages = demo_stages(PROFILES[name], tmp_path, seed=3, workers=2, progress=False)
    names = [s.name for s in stages]
    studies = [f"bench grasp s={f:g}" for f in PROFILES[name].safety_factors]
    studies += ["bench grasp z=best"] if PROFILES[name].risk_aware else []
    assert names[:3] == ["objects", "dataset", "tabletop dataset"]
    assert names[-2 - len(studies) :] == ["bench mass", "bench grasp", *studies]
    assert [n for n in names if n.startswith("train ")] == [
        f"train {v}" for v in PROFILES[name].variants
    ]
    parser = build_parser()
    argv = {s.name: s.argv for s in stages}
    for stage in stages:
        args = parser.parse_args(stage.argv)  # exits (SystemExit) on an invalid command
        assert callable(args.func), stage.name
        _same_call(stage, args)
    grasp = parser.parse_args(argv["bench grasp"])
    assert "oracle" in grasp.priors and "constant" in grasp.priors and "none" in grasp.priors
    assert "fixed:best" in grasp.priors  # the honest baseline, tuned on the training objects
    assert grasp.tune_episodes == PROFILES[name].grasp_tune_episodes
    assert len(grasp.runs) == len(PROFILES[name].variants)  # each trained run is a prior
    assert str(grasp.data) == str(tmp_path / "data")  # held-out objects of the dataset
    # Every estimator trains on the turntable views and on the robot-camera tabletop views.
    table = parser.parse_args(argv["tabletop dataset"])
    assert table.scene == "tabletop" and table.test_fraction == PROFILES[name].test_fraction
    for variant in PROFILES[name].variants:
        train = parser.parse_args(argv[f"train {variant}"])
        assert [str(d) for d in train.data] == [str(tmp_path / "data"), str(tmp_path / "table")]


def test_default_profile_is_the_household_library_and_the_cpu_preset(tmp_path):
    profile = PROFILES["default"]
    assert profile.library == "household" and profile.preset == "cpu"
    assert profile.variants == ("densenet+pointnet",)
    objects = demo_stages(profile, tmp_path, 0, 2, False)[0]
    args = build_parser().parse_args(objects.argv)
    assert args.preset == "household" and args.count == profile.n_objects
    assert PROFILES["classic"].variants == ("densenet+pointnet", "densenet")
    grasp = next(s for s in demo_stages(profile, tmp_path, 0, 2, False) if s.name == "bench grasp")
    assert build_parser().parse_args(grasp.argv).grip_z == "best"  # the risk-aware grip
    assert grasp.run.args[1].tune_grip_z
    with pytest.raises(ValueError, match="test_fraction"):
        DemoProfile("x", 10, 1.5, ("densenet",), "cpu", 5, ())


def _fake_report(kind: str) -> dict:
    """A stored bench report that the demo's renderers accept."""
    if kind == "mass":
        return {"results": {"summary": {}}, "settings": {}}
    return FAKE["grasp"] | {"settings": {}}


def test_demo_resumes_finished_stages(tmp_path, monkeypatch, capsys):
    ran = []

    def fake_stage(stage):
        ran.append(stage.argv[:2])
        if stage.argv[:2] in (["bench", "mass"], ["bench", "grasp"]):
            out = Path(stage.argv[stage.argv.index("--out") + 1])
            out.mkdir(exist_ok=True)
            kind = stage.argv[1]
            (out / f"{kind}.json").write_text(json.dumps(FAKE[kind] | {"settings": {}}))

    monkeypatch.setattr(demo, "_run_stage", fake_stage)
    monkeypatch.setattr(demo, "_markdown", lambda folder, name: f"| {name} table |\n")
    monkeypatch.setattr(demo, "_first_table", lambda stored: "| study table |\n")
    profile = PROFILES["classic"]
    n_stages = len(demo_stages(profile, tmp_path, 0, 1, False))
    assert profile.risk_aware
    assert n_stages == 3 + len(profile.variants) + 2 + len(profile.safety_factors) + 1
    run_demo(profile, tmp_path, seed=0, workers=1, progress=False)
    assert len(ran) == n_stages
    text = capsys.readouterr().out
    assert "## Grasp success with safety factor s = 3" in text
    assert "## Grasp success with the risk-aware grip" in text
    assert "| mass table |" in text and "| grasp table |" in text
    assert f"Results are in {tmp_path}/" in text
    state = json.loads((tmp_path / "demo_state.json").read_text())
    assert set(state["stages"]) == {s.name for s in demo_stages(profile, tmp_path, 0, 1, False)}

    ran.clear()
    run_demo(profile, tmp_path, seed=0, workers=1, progress=False)
    assert ran == []  # everything reused
    assert "reused" in capsys.readouterr().out
    # A different seed changes every command: all stages run again.
    run_demo(profile, tmp_path, seed=1, workers=1, progress=False)
    assert len(ran) == n_stages
    summary = (tmp_path / "summary.md").read_text()
    assert "## Stage times" in summary and "| grasp table |" in summary


def test_failed_stage_stops_with_a_rerun_hint(tmp_path, monkeypatch):
    def boom():
        raise ValueError("no objects")

    first = demo_stages(PROFILES["default"], tmp_path, 0, 1, False)[0]
    monkeypatch.setattr(demo, "demo_stages", lambda *a: [demo.Stage(first.name, first.argv, boom)])
    with pytest.raises(RuntimeError, match="ValueError: no objects.*rerun the demo"):
        run_demo(PROFILES["default"], tmp_path, progress=False)
    assert not (tmp_path / "demo_state.json").exists()


def test_estimator_story_lines_up_dataset_and_robot_errors():
    lines = estimator_story(FAKE["mass"], FAKE["grasp"]).splitlines()
    assert lines[0].startswith("| estimator | ALDE, dataset views | q, dataset views |")
    assert lines[2] == (
        "| densenet+pointnet | 0.310 | 0.820 | 0.520 | 0.610 | 0.90 [0.80, 0.95] "
        "| -0.05 [-0.10, +0.00] |"
    )
    assert estimator_story(FAKE["mass"], {"results": {"summary": {}}}) == ""
    # A risk-aware row ("..., z=1") is still the run the mass table measured.
    summary = FAKE["grasp"]["results"]["summary"]
    tuned = {"estimator densenet+pointnet, z=1": summary["estimator densenet+pointnet"]}
    row = estimator_story(FAKE["mass"], {"results": {"summary": tuned}}).splitlines()[2]
    assert row.startswith("| densenet+pointnet | 0.310 | 0.820 |")


def test_estimator_headline_says_whether_vision_beats_the_best_fixed_force():
    def summary(lo, hi):
        gap = {"diff": (lo + hi) / 2, "lo": lo, "hi": hi}
        return {"kind": "estimator", "success": _RATE, "success_gap_to_best_fixed": gap}

    grasp = {"results": {"summary": {
        "estimator a": summary(0.05, 0.25),
        "estimator b": summary(-0.05, 0.05),
        "estimator c": summary(-0.2, -0.1),
        "oracle": {"kind": "oracle", "success": _RATE,
                   "success_gap_to_best_fixed": {"diff": 0.2, "lo": 0.1, "hi": 0.3}},
    }}}  # fmt: skip
    lines = estimator_headline(grasp).splitlines()
    assert lines == [
        "estimator a beats the best fixed force: +0.150 [+0.050, +0.250] (success 0.900, "
        "paired 95% CI)",
        "estimator b ties the best fixed force: +0.000 [-0.050, +0.050] (success 0.900, "
        "paired 95% CI)",
        "estimator c loses to the best fixed force: -0.150 [-0.200, -0.100] (success 0.900, "
        "paired 95% CI)",
    ]
    assert estimator_headline({"results": {"summary": {}}}) == ""


def test_safety_factor_study_stage(tmp_path):
    stages = {s.name: s.argv for s in demo_stages(PROFILES["classic"], tmp_path, 0, 2, False)}
    args = build_parser().parse_args(stages["bench grasp s=3"])
    assert args.safety_factor == 3.0 and args.priors == ["oracle", "constant"]
    assert len(args.runs) == 2 and str(args.out) == str(tmp_path / "grasp_s3")


def test_risk_aware_study_stage(tmp_path):
    stages = {s.name: s.argv for s in demo_stages(PROFILES["classic"], tmp_path, 0, 2, False)}
    args = build_parser().parse_args(stages["bench grasp z=best"])
    assert args.grip_z == "best" and args.safety_factor is None
    # The estimators are judged against the baselines a user would otherwise pick.
    assert {"oracle", "fixed:best", "none"} <= set(args.priors) and len(args.runs) == 2
    assert str(args.out) == str(tmp_path / "grasp_zbest")
    off = DemoProfile("x", 10, 0.2, ("densenet",), "cpu", 5, (), risk_aware=False)
    assert "bench grasp z=best" not in {
        s.name: s.argv for s in demo_stages(off, tmp_path, 0, 2, False)
    }
