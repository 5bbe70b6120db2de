"""The scripted controller's formula, the rollout runner (resume, errors, pairing), the CLIs."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from masslift.cli import main
from masslift.envs.controller import ControllerConfig, object_yaw_rad
from masslift.envs.episodes import episode_plan
from masslift.envs.priors import parse_prior
from masslift.envs.rollout import RolloutConfig, run_rollouts


def test_grip_force_formula():
    cfg = ControllerConfig(safety_factor=1.5, lift_accel_m_s2=2.0, friction_guess=0.5)
    assert cfg.grip_force_n(1.0, 150.0) == pytest.approx(1.5 * 1.0 * (9.81 + 2.0) / 1.0)
    assert cfg.grip_force_n(None, 150.0) == 150.0  # no prior: maximum force
    assert cfg.grip_force_n(100.0, 150.0) == 150.0  # clipped to the gripper
    assert cfg.grip_force_n(1e-6, 150.0) == cfg.min_grip_force_n
    with pytest.raises(ValueError, match="friction_guess"):
        ControllerConfig(friction_guess=0.0)


def test_grip_z_zero_keeps_the_force_and_a_positive_z_grips_harder_for_an_unsure_prior():
    plain, z0, z2 = ControllerConfig(), ControllerConfig(grip_z=0.0), ControllerConfig(grip_z=2.0)
    for mass, offset in ((0.3, 0.0), (1.2, 0.03)):
        before = plain.grip_force_n(mass, 150.0, offset)
        for sigma in (0.0, 0.4, math.nan):
            assert z0.grip_force_n(mass, 150.0, offset, sigma) == before  # exactly today's force
        assert z2.grip_force_n(mass, 150.0, offset, 0.0) == before  # a certain prior: unchanged
        assert z2.grip_force_n(mass, 150.0, offset, math.nan) == before  # unknown sigma: too
        assert z2.grip_force_n(mass, 150.0, offset, 0.4) == pytest.approx(before * math.exp(0.8))
    assert z2.grip_force_n(None, 150.0, 0.0, 0.4) == 150.0  # no prior: still the maximum
    with pytest.raises(ValueError, match="grip_z must be a finite number, got nan"):
        ControllerConfig(grip_z=math.nan)


def test_the_controller_reads_sigma_from_v1_observations_and_none_from_v0(two_objects):
    from masslift.envs.controller import ScriptedLiftController
    from masslift.envs.lift import MassLiftEnv

    forces = {}
    for include in (False, True):
        env = MassLiftEnv(two_objects, prior="noisy:0.5", include_prior_sigma=include)
        obs, _ = env.reset(seed=3)
        for z in (0.0, 1.0):
            policy = ScriptedLiftController(env.config, ControllerConfig(grip_z=z))
            policy.reset(env.asset)
            policy(obs)
            forces[include, z] = policy.grip_force_n
    assert forces[False, 0.0] == forces[True, 0.0] == forces[False, 1.0]  # v0: no sigma, no z
    assert forces[True, 1.0] == pytest.approx(forces[True, 0.0] * math.exp(0.5), rel=1e-6)


def test_fixed_force_baseline_squeezes_the_same_whatever_the_mass():
    cfg = ControllerConfig(fixed_grip_force_n=12.0)
    assert {cfg.grip_force_n(m, 150.0) for m in (None, 0.01, 1.0, 50.0)} == {12.0}
    assert ControllerConfig(fixed_grip_force_n=400.0).grip_force_n(1.0, 150.0) == 150.0
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="fixed_grip_force_n"):
            ControllerConfig(fixed_grip_force_n=bad)


def test_rollout_with_a_fixed_force_runs_without_a_prior(library):
    summary = run_rollouts(RolloutConfig(objects=library, prior="fixed:12", episodes=3))
    assert summary["prior"] == "fixed:12" and summary["controller"]["fixed_grip_force_n"] == 12.0
    records = summary["records"]
    assert all(r["grip_command_n"] == 12.0 and r["mass_prior_kg"] is None for r in records)
    for bad in ("fixed:x", "fixed:0"):
        with pytest.raises(ValueError, match="fixed"):
            run_rollouts(RolloutConfig(objects=library, prior=bad, episodes=1))


def test_object_yaw_from_quaternion():
    for yaw in (-2.5, -0.3, 0.0, 1.0, 3.0):
        quat = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        assert object_yaw_rad(quat) == pytest.approx(yaw)


def test_episode_plan_pairs_priors_and_cycles_objects():
    plan = episode_plan(["b", "a", "c"], 7, seed=3)
    assert [oid for _, _, oid in plan] == ["a", "b", "c", "a", "b", "c", "a"]
    assert plan == episode_plan(["c", "b", "a"], 7, seed=3)  # order of the library irrelevant
    assert len({s for _, s, _ in plan}) == 7
    assert len(episode_plan(["a", "b"], 0, seed=0)) == 2  # 0: one per object
    # A bare constant is the median given, with the spread given as its sigma.
    spread = float(np.std(np.log([1.0, 3.0, 10.0])))
    assert parse_prior("constant", (3.0, spread)).env_spec == f"constant:3.0:{spread!r}"
    assert parse_prior("noisy:0.1").env_spec == "noisy:0.1"


def test_rollout_resumes_and_records_broken_objects(library, tmp_path):
    lib = tmp_path / "lib"
    shutil.copytree(library, lib)
    shutil.copytree(lib / "cyl_mid", lib / "zz_broken")
    # A broken MJCF: the episode is recorded with the object's name, the run goes on.
    (lib / "zz_broken" / "object.xml").write_text("<mujoco><worldbody>")
    cfg = RolloutConfig(objects=lib, prior="oracle", episodes=11, out=tmp_path / "out", chunk=6)
    first = run_rollouts(cfg)
    errors = [r for r in first["records"] if "error" in r]
    assert first["errors"] == len(errors) == 1 and "zz_broken" in errors[0]["error"]
    assert first["episodes"] == 10 and first["success_rate"] == 1.0
    stored = json.loads((tmp_path / "out" / "rollout.json").read_text())
    assert stored["success_rate"] == 1.0 and len(stored["records"]) == 11
    # Resume after losing one chunk (and with one corrupt): only those are redone, same result.
    chunks = sorted((tmp_path / "out" / "episodes").glob("*/chunk_*.json"))
    assert len(chunks) == 2
    chunks[0].unlink()
    chunks[1].write_text("{trunc")
    again = run_rollouts(cfg)
    assert again["records"] == first["records"]
    # Changing what determines the episodes invalidates the stored chunks.
    other = run_rollouts(
        RolloutConfig(
            objects=lib, prior="constant:0.05", episodes=11, out=tmp_path / "out", chunk=6
        )
    )
    assert other["prior"] == "constant:0.05" and other["success_rate"] < 1.0


def test_rollout_cli_and_parallel_workers_match_serial(library, tmp_path, capsys):
    rc = main(["rollout", "--objects", str(library), "--prior", "constant", "--episodes", "4",
               "--no-progress", "--json"])  # fmt: skip
    assert rc == 0
    serial = json.loads(capsys.readouterr().out)
    assert serial["prior"].startswith("constant:") and serial["episodes"] == 4
    cfg = RolloutConfig(objects=library, prior=serial["prior"], episodes=4, workers=2, chunk=2)
    parallel = run_rollouts(cfg)
    single = run_rollouts(RolloutConfig(objects=library, prior=serial["prior"], episodes=4))
    assert parallel["records"] == single["records"]
    assert main(["rollout", "--objects", str(tmp_path / "missing"), "--no-progress"]) == 2
    assert "library folder not found" in capsys.readouterr().err


def test_bench_env_reports_every_mode(library, tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = main(["bench", "env", "--objects", str(library), "--steps", "30", "--rgbd-steps", "3",
               "--out", str(out)])  # fmt: skip
    assert rc == 0
    result = json.loads(out.read_text())
    modes = [m["mode"] for m in result["modes"]]
    assert modes == [
        "state, random actions",
        "state, scripted controller",
        "state, random actions, one episode",
        "raw mj_step (same trajectory)",
        "rgbd 128x128, random actions",
        "rgbd 640x480, random actions",
    ]
    assert all(m["steps_per_s"] > 0 and m["steps"] > 0 for m in result["modes"])
    raw = result["modes"][3]
    assert raw["mj_steps_per_s"] == pytest.approx(20 * raw["steps_per_s"])
    startup = {m["mode"]: m for m in result["startup"]}
    assert sorted(startup) == ["start-up, MassLift-v0", "start-up, MassLiftRGBD-v0"]
    for row in startup.values():
        assert all(row[k] > 0 for k in ("import_s", "make_s", "first_reset_s"))
    printed = capsys.readouterr().out
    assert "| state, random actions |" in printed and "| start-up, MassLift-v0 |" in printed
