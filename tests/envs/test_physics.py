"""The physics makes the story true: holding depends on grip force, mass and friction."""

from __future__ import annotations

import numpy as np
import pytest

from masslift.envs.controller import ControllerConfig, ScriptedLiftController
from masslift.envs.lift import MassLiftEnv
from masslift.envs.progress import contact_force_check
from masslift.envs.registration import MAX_EPISODE_STEPS


def episode(env, seed, controller=None, object_id=None):
    policy = ScriptedLiftController(env.config, controller)
    options = {"object_id": object_id} if object_id else {}
    obs, _ = env.reset(seed=seed, options=options)
    for _ in range(MAX_EPISODE_STEPS):
        obs, _, terminated, _, _ = env.step(policy(obs))
        if terminated:
            break
    return env.evaluate(), policy


def test_contact_sensors_match_mj_contact_force(assets):
    env = MassLiftEnv([assets["box_heavy"]])
    policy = ScriptedLiftController(env.config)
    obs, _ = env.reset(seed=0)
    checked = 0
    for _ in range(80):
        obs, *_ = env.step(policy(obs))
        m = env._measurement
        slow = contact_force_check(env.scene)
        # The sensor projects the net contact force on the closing axis; contact normals are
        # aligned with it up to the object's tilt, so friction leaks in at the 1e-5 level.
        np.testing.assert_allclose(m.finger_forces_n, slow, rtol=1e-3, atol=1e-6)
        checked += slow.min() > 1.0
    assert checked > 20, "the grasp was never loaded"


def test_heavy_box_slips_under_a_weak_grip_and_holds_under_a_strong_one(assets):
    env = MassLiftEnv([assets["box_heavy"]], prior="oracle")  # 1.73 kg, friction 0.5
    # Holding needs 2 mu F >= m (g + a): s = 0.3 is well under the friction bound.
    weak, _ = episode(env, 1, ControllerConfig(safety_factor=0.3, friction_guess=0.5))
    strong, policy = episode(env, 1, ControllerConfig(safety_factor=2.0, friction_guess=0.5))
    assert weak["slipped"] and not weak["success"] and weak["max_object_height_m"] < 0.05
    assert strong["success"] and not strong["slipped"]
    need_n = assets["box_heavy"].mass_kg * 9.81 / (2 * strong["object_friction"])
    assert policy.grip_force_n > need_n  # the strong grip is above the friction bound
    assert weak["peak_grip_force_n"] < need_n  # and the weak one below it


def test_holding_threshold_follows_coulomb_friction(assets):
    # The smallest grip that lifts is within 25% of m (g + a) / (2 mu): soft contacts do not
    # creep, and the friction cone is the one of the asset (scaled by the reset's draw).
    env = MassLiftEnv([assets["glass_cyl"]], friction_scale_range=(1.0, 1.0))
    m, mu, a = assets["glass_cyl"].mass_kg, assets["glass_cyl"].friction, 0.5
    bound_n = m * (9.81 + a) / (2 * mu)
    outcomes = {}
    for factor in (0.7, 1.3):
        cfg = ControllerConfig(safety_factor=factor, friction_guess=mu, lift_accel_m_s2=a)
        outcomes[factor], policy = episode(env, 4, cfg)
        assert policy.grip_force_n == pytest.approx(factor * bound_n)
    assert not outcomes[0.7]["success"] and outcomes[0.7]["slipped"]
    assert outcomes[1.3]["success"]


def test_fragile_object_is_crushed_by_maximum_force_not_by_the_oracle(assets):
    env = MassLiftEnv([assets["cyl_light"]], prior="none")  # 40 g, crush force 5 N
    crushed, policy = episode(env, 2)
    assert policy.grip_force_n == env.config.max_grip_force_n
    assert crushed["crushed"] and not crushed["success"]
    assert crushed["peak_grip_force_n"] > assets["cyl_light"].crush_force_n
    env_oracle = MassLiftEnv([assets["cyl_light"]], prior="oracle")
    gentle, _ = episode(env_oracle, 2)
    assert gentle["success"] and gentle["peak_grip_force_n"] < assets["cyl_light"].crush_force_n


def test_constant_prior_slips_heavy_and_crushes_light_fragile(assets):
    # A 0.3 kg belief under-grips the 5 kg box and over-grips the 35 g, 5 N box.
    heavy, _ = episode(MassLiftEnv([assets["box_5kg"]], prior="constant:0.3"), 3)
    fragile, _ = episode(MassLiftEnv([assets["box_light"]], prior="constant:0.3"), 3)
    assert heavy["slipped"] and not heavy["success"]
    assert fragile["crushed"] and not fragile["success"]


def test_oracle_succeeds_on_all_ten_primitives(assets):
    env = MassLiftEnv(list(assets.values()), prior="oracle")
    failures = []
    for i, oid in enumerate(sorted(assets)):
        ev, _ = episode(env, 100 + i, object_id=oid)
        if not ev["success"]:
            failures.append((oid, ev["slipped"], ev["crushed"], ev["max_object_height_m"]))
    assert not failures
    assert ev["hold_time_s"] >= env.config.hold_time_s - 1e-9


def test_success_needs_the_lift_height_and_the_hold_time(assets):
    env = MassLiftEnv([assets["cyl_mid"]])
    # Lifting only 6 cm holds the object but never reaches the 10 cm success height.
    low, _ = episode(env, 5, ControllerConfig(lift_m=0.06))
    assert low["grasped"] and not low["success"] and 0.04 < low["object_height_m"] < 0.1
    assert not low["slipped"] and not low["crushed"]
    # With a 4 s hold requirement the 8 s episode still succeeds; the hold counter tells.
    env_long = MassLiftEnv([assets["cyl_mid"]], hold_time_s=4.0)
    ok, _ = episode(env_long, 5)
    assert ok["success"] and ok["hold_time_s"] == pytest.approx(4.0)


def test_dense_reward_rises_through_a_successful_grasp(assets):
    env = MassLiftEnv([assets["cyl_mid"]])
    policy = ScriptedLiftController(env.config)
    obs, _ = env.reset(seed=6)
    rewards, grasps = [], []
    for _ in range(MAX_EPISODE_STEPS):
        obs, reward, terminated, _, info = env.step(policy(obs))
        rewards.append(reward)
        grasps.append(info["reward_grasp"])
        if terminated:
            break
    assert info["success"]
    assert rewards[-1] > rewards[0] + 3.0  # reach, grasp, lift and hold all earned
    assert 0.7 < grasps[-1] < 1.0  # smooth grasp quality at twice the holding force
    assert info["reward_force_penalty"] == 0.0


@pytest.mark.parametrize("command", [0.013, 0.06, 0.2, 1.0])
def test_fingers_close_at_their_speed_whatever_the_force(assets, command):
    # A real force-controlled gripper sets speed and force apart: in free air the fingers move
    # at FINGER_SPEED_M_S for any force command. The velocity servo with a per-step force limit
    # this replaced stalled in free air at 9-30 N and slammed shut at 1.6-4.7 m/s at 75-150 N.
    from masslift.envs.scene import FINGER_SPEED_M_S

    env = MassLiftEnv([assets["box_heavy"]])
    obs, _ = env.reset(seed=0)
    for _ in range(3):  # up and clear of the object, fingers open
        obs, *_ = env.step(np.array([0, 0, 1, 0, -0.1], np.float32))
    widths_m = [float(obs["finger_width_m"][0])]
    for _ in range(16):
        obs, *_ = env.step(np.array([0, 0, 0, 0, command], np.float32))
        widths_m.append(float(obs["finger_width_m"][0]))
    # Each 4-step stretch after the first (which accelerates) closes both fingers at their speed.
    per_stretch_m = 2 * FINGER_SPEED_M_S * 4 * env.config.control_dt_s
    closed_m = -np.diff(widths_m[4::4])  # (3,)
    np.testing.assert_allclose(closed_m, per_stretch_m, rtol=0.1)
