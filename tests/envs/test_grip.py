"""MassLiftGrip: one decision (the grip force), the scripted lift inside the step."""

from __future__ import annotations

import math
import pickle

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from masslift.envs.controller import ControllerConfig
from masslift.envs.grip import F_MIN_N, MassLiftGripEnv


def _action_for(env, force_n: float) -> np.ndarray:
    lo, hi = math.log(F_MIN_N), math.log(env.config.max_grip_force_n)
    return np.array([2.0 * (math.log(force_n) - lo) / (hi - lo) - 1.0], dtype=np.float32)


def test_api_checker_and_registered_id(two_objects):
    env = MassLiftGripEnv(two_objects)
    check_env(env, skip_render_check=True)
    env.close()
    made = gymnasium.make("MassLiftGrip-v1", objects=two_objects, prior="none")
    obs, _ = made.reset(seed=0)
    assert obs["mass_prior_valid"][0] == 0.0 and made.spec.max_episode_steps is None
    _, reward, terminated, truncated, info = made.step(made.action_space.sample())
    assert terminated and not truncated and reward in (-1.0, 0.0, 1.0)
    made.close()


def test_the_decision_is_taken_when_the_fingers_touch(assets):
    env = MassLiftGripEnv([assets["box_light"]])
    obs, _ = env.reset(seed=0)
    width = float(obs["finger_width_m"][0])
    assert width == pytest.approx(min(assets["box_light"].dims_m[:2]), abs=0.01)
    assert obs["object_pos_m"][2] < 0.06  # still on the table
    assert env.force_n(np.array([-1.0])) == pytest.approx(F_MIN_N)
    assert env.force_n(np.array([1.0])) == pytest.approx(env.config.max_grip_force_n)


def test_the_force_decides_slip_success_and_crush(assets):
    heavy = MassLiftGripEnv([assets["box_heavy"]], prior="oracle")
    heavy.reset(seed=1)
    _, reward, _, _, info = heavy.step(_action_for(heavy, 1.0))  # far too light a grip
    assert reward == 0.0 and not info["success"]
    force = ControllerConfig().grip_force_n(assets["box_heavy"].mass_kg, 150.0)
    heavy.reset(seed=1)
    _, reward, _, _, info = heavy.step(_action_for(heavy, force))  # the oracle's grip
    assert reward == 1.0 and info["grip_force_n_chosen"] == pytest.approx(force, rel=1e-6)
    fragile = MassLiftGripEnv([assets["box_light"]])  # crushes at 5 N
    fragile.reset(seed=2)
    _, reward, _, _, info = fragile.step(_action_for(fragile, 100.0))
    assert reward == -1.0 and info["crushed"] and info["reward_crush"] == -1.0


def test_same_seed_same_decision_and_pickle_mid_episode(two_objects):
    a, b = (
        MassLiftGripEnv(two_objects, prior="noisy:0.3"),
        MassLiftGripEnv(two_objects, prior="noisy:0.3"),
    )
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    for k in oa:
        np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
    clone = pickle.loads(pickle.dumps(a))  # at the decision point
    action = np.array([0.2], dtype=np.float32)
    ra, rc = a.step(action), clone.step(action)
    assert ra[1] == rc[1] and ra[4]["object_height_m"] == rc[4]["object_height_m"]
    with pytest.raises(ValueError, match="one finite value"):
        b.step(np.array([2.0]))


def test_a_policy_without_privileged_state_sees_no_object_state(assets):
    from masslift.envs.grasp import PRIVILEGED_KEYS

    full = MassLiftGripEnv([assets["box_heavy"]], prior="oracle")
    sensed = MassLiftGripEnv([assets["box_heavy"]], prior="oracle", policy_privileged=False)
    check_env(sensed, skip_render_check=True)
    obs_full, _ = full.reset(seed=3)
    obs, _ = sensed.reset(seed=3)
    assert not set(PRIVILEGED_KEYS) & set(obs) and set(obs) == set(sensed.observation_space)
    assert set(obs_full) == set(obs) | set(PRIVILEGED_KEYS)
    for k in obs:  # the same episode: only the view differs
        np.testing.assert_array_equal(obs[k], obs_full[k], err_msg=k)
    force = ControllerConfig().grip_force_n(assets["box_heavy"].mass_kg, 150.0)
    # The scripted controller still plans on the full state: the same lift, the same outcome.
    a, b = full.step(_action_for(full, force)), sensed.step(_action_for(sensed, force))
    assert a[1] == b[1] == 1.0 and a[4]["object_height_m"] == b[4]["object_height_m"]
    assert sensed.observation_space.contains(b[0])
    clone = pickle.loads(pickle.dumps(sensed))
    assert not set(PRIVILEGED_KEYS) & set(clone.reset(seed=3)[0])
    with pytest.raises(ValueError, match="policy_privileged must be True or False"):
        MassLiftGripEnv([assets["box_heavy"]], policy_privileged="no")
