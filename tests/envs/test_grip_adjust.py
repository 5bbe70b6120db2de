"""MassLiftGripAdjust: the grip force at contact, then changed every few control steps."""

from __future__ import annotations

import math
import pickle

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from masslift.envs.controller import ControllerConfig
from masslift.envs.grip import F_MIN_N
from masslift.envs.grip_adjust import MassLiftGripAdjustEnv


def _action_for(env, force_n: float) -> np.ndarray:
    lo, hi = math.log(F_MIN_N), math.log(env.unwrapped.config.max_grip_force_n)
    return np.array([2.0 * (math.log(force_n) - lo) / (hi - lo) - 1.0], dtype=np.float32)


def _episode(env, seed: int, force_of):
    """(observations, rewards, infos) of one episode; ``force_of(k, obs)`` is decision k's N."""
    obs, _ = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], []
    done = False
    while not done:
        obs, reward, done, truncated, info = env.step(_action_for(env, force_of(len(rewards), obs)))
        assert not truncated
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
    return observations, rewards, infos


def test_api_checker_and_registered_id(two_objects):
    env = MassLiftGripAdjustEnv(two_objects)
    check_env(env, skip_render_check=True)
    env.close()
    assert "MassLiftGripAdjust-v0" not in gymnasium.registry  # new in v1: no v0 observation
    made = gymnasium.make("MassLiftGripAdjust-v1", objects=two_objects, prior="noisy:0.3")
    assert made.spec.max_episode_steps is None  # it ends itself
    assert made.action_space.shape == (1,) and "mass_prior_sigma" in made.observation_space.spaces
    _, rewards, infos = _episode(made, 0, lambda k, obs: 20.0)
    assert len(rewards) > 1 and all(r == 0.0 for r in rewards[:-1])
    assert rewards[-1] == infos[-1]["reward_success"] + infos[-1]["reward_crush"]
    made.close()
    with pytest.raises(ValueError, match="adjust_every_steps must be an int >= 1, got 0"):
        MassLiftGripAdjustEnv(two_objects, adjust_every_steps=0)


def test_an_adjusted_force_takes_effect_mid_lift(assets):
    """The oracle's grip lifts the heavy box; the same episode with the grip dropped to 2 N once
    the box is 5 cm up lets it slip, and the fingers press with the new force at once."""
    heavy = assets["box_heavy"]
    env = MassLiftGripAdjustEnv([heavy], adjust_every_steps=5)
    force = ControllerConfig().grip_force_n(heavy.mass_kg, env.config.max_grip_force_n)
    held_obs, held_rewards, held = _episode(env, 1, lambda k, obs: force)
    assert held_rewards[-1] == 1.0 and held[-1]["success"] and len(held_rewards) > 5

    def drop(k, obs):
        return 2.0 if obs["object_pos_m"][2] - held_obs[0]["object_pos_m"][2] > 0.05 else force

    obs, rewards, infos = _episode(env, 1, drop)
    dropped = next(k for k, info in enumerate(infos) if info["grip_force_n_chosen"] < force / 2)
    assert dropped >= 2  # lifted with the oracle's grip first ...
    for k in range(dropped):  # ... exactly as the held episode
        np.testing.assert_array_equal(obs[k + 1]["object_pos_m"], held_obs[k + 1]["object_pos_m"])
    assert infos[dropped]["grip_force_n_chosen"] == pytest.approx(2.0, rel=1e-5)
    assert obs[dropped + 1]["finger_force_n"][0] == pytest.approx(2.0, abs=0.05)  # motor force
    assert infos[-1]["slipped"] and not infos[-1]["success"] and rewards[-1] == 0.0
    env.close()


def test_same_seed_same_episode_and_pickle_mid_episode(two_objects):
    a, b = (MassLiftGripAdjustEnv(two_objects, prior="noisy:0.3") for _ in range(2))
    forces = [30.0, 8.0, 60.0, 15.0] * 50
    ea, eb = (_episode(env, 5, lambda k, obs: forces[k]) for env in (a, b))
    assert ea[1] == eb[1] and len(ea[0]) == len(eb[0])
    for oa, ob in zip(ea[0], eb[0], strict=True):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
    a.reset(seed=5)
    a.step(_action_for(a, forces[0]))
    clone = pickle.loads(pickle.dumps(a))  # between two decisions, mid-squeeze
    for k in range(1, 4):
        ra, rc = a.step(_action_for(a, forces[k])), clone.step(_action_for(clone, forces[k]))
        assert ra[1:3] == rc[1:3]
        for key in ra[0]:
            np.testing.assert_array_equal(ra[0][key], rc[0][key], err_msg=key)
    with pytest.raises(ValueError, match="one finite value"):
        a.step(np.array([np.nan]))


def test_observations_do_not_share_memory_and_edits_do_not_steer(two_objects):
    env, twin = MassLiftGripAdjustEnv(two_objects), MassLiftGripAdjustEnv(two_objects)
    observations = [env.reset(seed=2)[0]]
    twin.reset(seed=2)
    done = False
    while not done:
        obs, _, done, _, _ = env.step(_action_for(env, 25.0))
        for key, value in obs.items():
            assert not any(np.shares_memory(value, old[key]) for old in observations), key
        expected = twin.step(_action_for(twin, 25.0))[0]
        for key in obs:
            np.testing.assert_array_equal(obs[key], expected[key], err_msg=key)
        observations.append(obs)
        for value in obs.values():
            value[...] = 0  # a caller editing in place (a normaliser) must not reach the env
    assert len(observations) > 2
