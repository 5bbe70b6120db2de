"""MassCarry: the API, determinism, the target, and the scripted carry's outcomes."""

from __future__ import annotations

import math
import pickle

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from masslift.envs.carry import CarryConfig, MassCarryEnv
from masslift.envs.controller import ScriptedCarryController, carry_controller_config
from masslift.envs.episodes import run_episode
from masslift.envs.rollout import RolloutConfig, run_rollouts


def _carry(env, seed, object_id, **controller):
    policy = ScriptedCarryController(env.config, carry_controller_config(**controller))
    return run_episode(env, policy, seed, object_id, 125)


def test_api_checkers_and_the_registered_id(two_objects):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = MassCarryEnv(two_objects)
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    env.close()
    made = gymnasium.make("MassCarry-v1", objects=two_objects, prior="none")
    obs, _ = made.reset(seed=0)
    assert obs["target_pos_m"].shape == (3,) and made.spec.max_episode_steps == 125
    made.close()
    with pytest.raises(ValueError, match="time_limit_s"):
        CarryConfig(time_limit_s=0.0)


def test_the_target_is_drawn_30_cm_away_on_the_table(two_objects):
    env = MassCarryEnv(two_objects)
    targets = []
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        target = obs["target_pos_m"]
        assert math.dist(target[:2], obs["object_pos_m"][:2]) == pytest.approx(0.30, abs=1e-5)
        assert np.all(np.abs(target[:2]) <= 0.25 + 1e-6)
        assert info["target_distance_m"] == pytest.approx(0.30, abs=1e-5)
        targets.append(target.copy())
    assert len({tuple(np.round(t, 4)) for t in targets}) == 12  # randomised per episode
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs["target_pos_m"], targets[3])  # and seeded
    obs["target_pos_m"][:] = 9.0  # observations do not share memory with the env
    assert env.reset(seed=3)[0]["target_pos_m"][0] != 9.0


def test_same_seed_same_rollout_and_pickle_continues_the_carry(two_objects):
    env = MassCarryEnv(two_objects, prior="noisy:0.3")
    policy = ScriptedCarryController(env.config, carry_controller_config())
    obs, _ = env.reset(seed=4)
    policy.reset()
    for _ in range(40):  # into the carry
        obs, *_ = env.step(policy(obs))
    clone = pickle.loads(pickle.dumps(env))
    twin = pickle.loads(pickle.dumps(policy))
    for _ in range(40):
        a = policy(obs)
        oa, ra, _, _, ia = env.step(a)
        ob, rb, _, _, ib = clone.step(twin(obs))
        obs = oa
        assert ra == rb and ia["placed"] == ib["placed"]
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)


def test_oracle_places_each_object_in_time_and_a_slow_carry_runs_out_of_time(assets):
    objects = [assets[k] for k in ("box_light", "cyl_mid", "box_heavy", "flat_box")]
    env = MassCarryEnv(objects, prior="oracle")
    for seed, a in enumerate(objects):
        record = _carry(env, seed, a.id)
        assert record["success"] and record["placed"], a.id
        assert 2.0 < record["time_to_place_s"] <= 5.0
    slow = _carry(env, 0, "box_light", lift_accel_m_s2=0.5, lift_speed_m_s=0.15)
    assert not slow["success"] and not slow["placed"]  # still on its way at 5 s


def test_a_weak_fixed_grip_drops_a_heavy_object_during_the_carry(assets):
    env = MassCarryEnv([assets["box_heavy"]], prior="none")
    record = _carry(env, 1, "box_heavy", fixed_grip_force_n=8.0)
    assert record["dropped"] or not record["placed"]
    assert not record["success"]


def test_dense_reward_is_the_sum_of_bounded_terms(two_objects):
    env = MassCarryEnv(two_objects)
    policy = ScriptedCarryController(env.config, carry_controller_config())
    obs, _ = env.reset(seed=2)
    seen = set()
    for _ in range(125):
        obs, reward, terminated, _, info = env.step(policy(obs))
        parts = {k: v for k, v in info.items() if k.startswith("reward_")}
        assert set(parts) == {"reward_reach", "reward_grasp", "reward_carry", "reward_place",
                              "reward_force_penalty"}  # fmt: skip
        assert reward == pytest.approx(sum(parts.values()), abs=1e-12)
        assert all(-2.0 - 1e-9 <= v <= 2.0 + 1e-9 for v in parts.values())
        seen |= {k for k, v in parts.items() if v > 0}
        if terminated:
            break
    assert info["success"] and {"reward_carry", "reward_place"} <= seen


def test_rollout_runs_the_carry_task_and_fixed_baselines(library):
    summary = run_rollouts(RolloutConfig(objects=library, task="carry", episodes=3))
    assert summary["task"] == "carry" and summary["controller"]["lift_accel_m_s2"] == 2.5
    assert all("placed" in r and "time_to_place_s" in r for r in summary["records"])
    fixed = run_rollouts(RolloutConfig(objects=library, task="carry", prior="fixed:20@1.5",
                                       episodes=2))  # fmt: skip
    assert fixed["controller"]["fixed_grip_force_n"] == 20.0
    assert fixed["controller"]["lift_accel_m_s2"] == 1.5
    for bad in ("fixed:20@", "fixed:20@-1", "fixed:@2"):
        with pytest.raises(ValueError, match="fixed"):
            run_rollouts(RolloutConfig(objects=library, task="carry", prior=bad, episodes=1))
    with pytest.raises(ValueError, match="task 'throw'"):
        RolloutConfig(objects=library, task="throw")
