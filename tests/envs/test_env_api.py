"""Gymnasium conventions: checkers, determinism, memory, errors, state and pickling."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import masslift.envs  # noqa: F401 - registers the ids
from masslift.envs.lift import MassLiftEnv
from masslift.envs.registration import ENV_IDS


def _actions(n: int, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (n, 5)).astype(np.float32)
    actions[:, 2] = -0.6  # descend so that the fingers reach the object and the table
    return actions


def _rollout(env, seed: int, actions: np.ndarray):
    obs, info = env.reset(seed=seed)
    trace = [(obs, 0.0, info)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        trace.append((obs, reward, info))
        if terminated or truncated:
            break
    return trace


def _assert_same(trace_a, trace_b):
    assert len(trace_a) == len(trace_b)
    for (oa, ra, ia), (ob, rb, ib) in zip(trace_a, trace_b, strict=True):
        assert oa.keys() == ob.keys()
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
        assert ra == rb
        assert {k: v for k, v in ia.items() if not _is_nan(v)} == {
            k: v for k, v in ib.items() if not _is_nan(v)
        }


def _is_nan(v) -> bool:
    return isinstance(v, float) and math.isnan(v)


@pytest.mark.parametrize("env_id", ["MassLift-v0", "MassLiftSparse-v1"])
def test_gymnasium_env_checker_state(two_objects, env_id):
    env = gymnasium.make(env_id, objects=two_objects)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings (unbounded boxes...) too
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_gymnasium_env_checker_rgbd_and_render(two_objects):
    env = MassLiftEnv(
        two_objects, obs_mode="rgbd", image_width=32, image_height=24, render_mode="rgb_array",
        render_width=64, render_height=48,
    )  # fmt: skip
    check_env(env)
    obs, _ = env.reset(seed=0)
    assert obs["rgb"].shape == (24, 32, 3) and obs["depth_m"].shape == (24, 32)
    assert (obs["depth_m"] > 0).any(), "the Kinect sees the table"
    # K of the 32 x 24 crop of the 588 px Kinect: fy = 588 * 24 / 480.
    np.testing.assert_allclose(obs["K"], [[29.4, 0, 16], [0, 29.4, 12], [0, 0, 1]], rtol=1e-6)
    assert env.render().shape == (48, 64, 3)
    env.close()


def test_stable_baselines3_checker(two_objects):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = MassLiftEnv(two_objects)
    sb3_check_env(env, warn=True)  # raises on any violation of the Gymnasium API
    env.close()


def test_every_registered_id_makes_and_module_prefix_imports(two_objects):
    # The v0 ids are the two that bench env times (benchmarks/RESULTS.md's env speed figures).
    assert sorted(i for i in ENV_IDS if i.endswith("-v0")) == ["MassLift-v0", "MassLiftRGBD-v0"]
    for env_id, (_, steps, _) in ENV_IDS.items():
        kwargs = {"image_width": 16, "image_height": 16} if "RGBD" in env_id else {}
        env = gymnasium.make(env_id, objects=two_objects, **kwargs)
        expected = 125 if "Carry" in env_id else None if "Grip" in env_id else 200
        assert env.spec.max_episode_steps == steps == expected
        env.close()
    env = gymnasium.make("masslift.envs:MassLift-v0", objects=two_objects, prior="none")
    obs, _ = env.reset(seed=0)
    assert obs["mass_prior_valid"][0] == 0.0 and obs["mass_prior"][0] == 0.0
    env.close()


def test_same_seed_same_rollout_images_included(two_objects):
    actions = _actions(25)
    kwargs = dict(obs_mode="rgbd", image_width=32, image_height=32, prior="noisy:0.3")
    a, b = MassLiftEnv(two_objects, **kwargs), MassLiftEnv(two_objects, **kwargs)
    _assert_same(_rollout(a, 3, actions), _rollout(b, 3, actions))
    # A seeded reset replays the episode on the same env, after another episode ran.
    first = _rollout(a, 11, actions)
    _rollout(a, 12, actions)
    _assert_same(first, _rollout(a, 11, actions))
    a.close()
    b.close()


def test_initial_state_is_randomized(two_objects):
    env = MassLiftEnv([two_objects[1]])
    starts = []
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        starts.append(
            (*obs["object_pos_m"][:2], obs["object_quat"][3], *obs["gripper_pos_m"],
             info["object_friction"])
        )  # fmt: skip
    starts = np.array(starts)
    assert np.all(np.ptp(starts, axis=0) > 1e-3), starts
    # Positions stay inside the configured ranges; the object rests on the table.
    assert np.all(np.abs(starts[:, :2]) <= env.config.object_xy_range_m[1])
    assert abs(obs["object_pos_m"][2] - two_objects[1].dims_m[2] / 2) < 2e-3
    # Two listed objects are both drawn by the env's generator.
    env2 = MassLiftEnv(two_objects)
    drawn = {env2.reset(seed=s)[1]["object_id"] for s in range(12)}
    assert drawn == {a.id for a in two_objects}


def test_observations_do_not_share_memory(two_objects):
    env = MassLiftEnv(two_objects, obs_mode="rgbd", image_width=16, image_height=16)
    obs0, _ = env.reset(seed=0)
    snapshot = {k: v.copy() for k, v in obs0.items()}
    obs1, *_ = env.step(np.zeros(5, np.float32))
    for k in obs0:
        assert not np.shares_memory(obs0[k], obs1[k]), k
        for other in obs1:
            if other != k:
                assert not np.shares_memory(obs1[k], obs1[other]), (k, other)
        for name in ("qpos", "qvel", "ctrl", "xipos", "sensordata"):
            assert not np.shares_memory(obs1[k], getattr(env.data, name)), (k, name)
    for v in obs1.values():
        v[...] = 0  # scribbling on an observation must not reach the env
    obs2, *_ = env.step(np.zeros(5, np.float32))
    assert obs2["object_dims_m"].sum() > 0 and obs2["gripper_pos_m"][2] > 0
    for k in obs0:
        np.testing.assert_array_equal(obs0[k], snapshot[k], err_msg=k)
    env.close()


@pytest.mark.parametrize(
    ("action", "match"),
    [
        ([0, 0, np.nan, 0, 0], "non-finite.*dz"),
        ([0, 0, 0, 0, np.inf], "non-finite.*grip"),
        ([0, 1.5, 0, 0, 0], r"action\[1\] \(dy\) = 1.5 is outside \[-1, 1\]"),
        ([0, 0, 0, 0], r"shape \(5,\)"),
    ],
)
def test_bad_actions_raise_clear_errors(two_objects, action, match):
    env = MassLiftEnv(two_objects)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(np.array(action, dtype=np.float32))


def test_default_objects_are_procedural_and_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("MASSLIFT_CACHE_DIR", str(tmp_path))
    env = gymnasium.make("MassLift-v0")  # no arguments at all
    _, info = env.reset(seed=0)
    built = sorted(p.name for p in (tmp_path / "procedural").iterdir())
    assert info["object_id"] in built and info["object_id"].startswith("proc_0_")
    _, again = env.reset(seed=0)  # the second time it is loaded, not rebuilt
    assert again["object_id"] == info["object_id"]
    assert sorted(p.name for p in (tmp_path / "procedural").iterdir()) == built
    env.close()


def test_bad_construction_names_the_problem(two_objects, tmp_path):
    with pytest.raises(ValueError, match="objects= is an empty list"):
        MassLiftEnv([])
    with pytest.raises(ValueError, match="unknown option"):
        MassLiftEnv(two_objects, wings=2)
    with pytest.raises(ValueError, match="obs_mode 'pixels'"):
        MassLiftEnv(two_objects, obs_mode="pixels")
    with pytest.raises(ValueError, match="control_hz 23"):
        MassLiftEnv(two_objects, control_hz=23.0)
    with pytest.raises(ValueError, match="render_mode 'window'"):
        MassLiftEnv(two_objects, render_mode="window")
    with pytest.raises(FileNotFoundError, match="no objects"):
        MassLiftEnv(tmp_path)
    env = MassLiftEnv(two_objects)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(5, np.float32))
    with pytest.raises(ValueError, match="object_id.*not among"):
        env.reset(seed=0, options={"object_id": "nope"})


def test_reset_options_pick_the_object(two_objects, tmp_path):
    from masslift.assets.primitives import write_primitive

    env = MassLiftEnv(two_objects)
    for i, asset in enumerate(two_objects):
        assert env.reset(seed=0, options={"object_index": i})[1]["object_id"] == asset.id
    other = write_primitive(tmp_path / "other_box", "box", (0.05, 0.05, 0.08), 500.0)
    _, info = env.reset(seed=0, options={"object": other})  # any asset, for one episode
    assert info["object_id"] == "other_box"
    assert env.reset(seed=0)[1]["object_id"] in {a.id for a in two_objects}
    with pytest.raises(ValueError, match=r"object_index.*=2 out of range for 2 objects"):
        env.reset(seed=0, options={"object_index": 2})
    with pytest.raises(ValueError, match="must be an ObjectAsset"):
        env.reset(seed=0, options={"object": "other_box"})


def test_broken_object_fails_with_its_name(two_objects, tmp_path):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(two_objects[0].folder, broken)
    (broken / "object.xml").write_text("<mujoco><worldbody><body name='object'>")
    from masslift.assets.object_asset import ObjectAsset

    env = MassLiftEnv([ObjectAsset.load(broken)])
    with pytest.raises(ValueError, match="box_light.*broken"):
        env.reset(seed=0)


def test_reward_is_the_sum_of_its_terms(two_objects):
    for mode, terms in (("dense", 5), ("sparse", 1)):
        env = MassLiftEnv(two_objects, reward_mode=mode)
        env.reset(seed=1)
        for a in _actions(15):
            _, reward, _, _, info = env.step(a)
            parts = {k: v for k, v in info.items() if k.startswith("reward_")}
            assert len(parts) == terms
            assert reward == pytest.approx(sum(parts.values()), abs=1e-12)
            assert all(-2.0 - 1e-9 <= v <= 2.0 + 1e-9 for v in parts.values())


def test_staged_reward_pays_the_reach_with_open_fingers_only(two_objects):
    dense, staged = MassLiftEnv(two_objects), MassLiftEnv(two_objects, reward_mode="staged")
    dense.reset(seed=3)
    staged.reset(seed=3)
    close = np.array([0.0, 0.0, -0.5, 0.0, 1.0], np.float32)  # down, fingers shutting
    fractions = []
    for _ in range(25):
        _, _, _, _, info_d = dense.step(close)
        obs, _, _, _, info_s = staged.step(close)
        assert info_s["finger_contacts"] < 2  # the fingers close on air above the object
        narrow_m = min(staged.asset.dims_m[:2])  # the fingers clear the object above this
        fraction = float(np.clip(obs["finger_width_m"][0] / narrow_m, 0, 1))
        assert info_s["reward_reach"] == pytest.approx(info_d["reward_reach"] * fraction)
        assert info_s["reward_grasp"] == info_d["reward_grasp"]
        fractions.append(fraction)
    assert fractions[0] == 1.0 and fractions[-1] < 0.1  # from clear of the object to shut


def test_state_round_trip_replays_exactly(two_objects):
    actions = _actions(40)
    env = MassLiftEnv(two_objects)
    env.reset(seed=5)
    for a in actions[:15]:
        env.step(a)
    state = env.get_state()
    after = [env.step(a) for a in actions[15:]]
    # Restore into another env of the same config that was elsewhere.
    other = MassLiftEnv(two_objects)
    other.reset(seed=99)
    other.set_state(state)
    state2 = other.get_state()
    np.testing.assert_array_equal(state["physics"], state2["physics"])
    assert state["task"] == state2["task"]
    replay = [other.step(a) for a in actions[15:]]
    for (oa, ra, *_), (ob, rb, *_) in zip(after, replay, strict=True):
        assert ra == rb
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
    with pytest.raises(ValueError, match="not a state"):
        other.set_state({"asset": two_objects[0]})


def test_pickle_round_trip_continues_the_episode(two_objects):
    actions = _actions(30)
    env = MassLiftEnv(two_objects, prior="noisy:0.5")
    env.reset(seed=2)
    for a in actions[:10]:
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    for a in actions[10:]:
        oa, ra, *_ = env.step(a)
        ob, rb, *_ = clone.step(a)
        assert ra == rb
        np.testing.assert_array_equal(oa["object_pos_m"], ob["object_pos_m"])
    # The generator travels too: the next seedless reset draws the same episode.
    np.testing.assert_array_equal(
        env.reset()[0]["gripper_pos_m"], clone.reset()[0]["gripper_pos_m"]
    )


def test_pickled_env_with_a_sleeping_object_continues_exactly_after_it_wakes(two_objects):
    # Each episode is pickled at the first step where the object rests asleep on the table;
    # the gripper wakes it in some of them. What MuJoCo keeps for a sleeping tree outside its
    # state vector must travel, or those replays drift once it wakes.
    woken = 0
    for seed in range(16):
        actions = _actions(70, seed=seed)
        env = MassLiftEnv(two_objects, prior="noisy:0.5")
        env.reset(seed=seed)
        tree = env.model.body_treeid[env.scene.idx.object_body]
        steps = 0
        while env.data.tree_asleep[tree] < 0 and steps < 30:
            env.step(actions[steps])
            steps += 1
        if env.data.tree_asleep[tree] < 0:
            continue
        clone = pickle.loads(pickle.dumps(env))
        woke = False
        for a in actions[steps:]:
            oa, ra, *_ = env.step(a)
            ob, rb, *_ = clone.step(a)
            woke |= bool(env.data.tree_asleep[tree] < 0)
            assert ra == rb, f"seed {seed}"
            np.testing.assert_array_equal(env.data.qpos, clone.data.qpos, err_msg=f"seed {seed}")
            for k in oa:
                np.testing.assert_array_equal(oa[k], ob[k], err_msg=f"seed {seed}: {k}")
        woken += woke
    assert woken >= 3, "too few replays in which the gripper wakes a sleeping object"


def test_sync_and_async_vector_envs(library):
    def make():
        return gymnasium.make("MassLift-v0", objects=str(library), prior="oracle")

    for cls in (gymnasium.vector.SyncVectorEnv, gymnasium.vector.AsyncVectorEnv):
        vec = cls([make, make])
        obs, infos = vec.reset(seed=[1, 2])
        assert obs["gripper_pos_m"].shape == (2, 3)
        for _ in range(3):
            obs, reward, terminated, truncated, infos = vec.step(np.zeros((2, 5), dtype=np.float32))
        assert reward.shape == (2,) and np.all(np.isfinite(reward))
        assert infos["object_id"].shape == (2,)
        vec.close()


def test_human_render_without_display_is_a_clear_error(two_objects, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = MassLiftEnv(two_objects, render_mode="human")
    with pytest.raises(RuntimeError, match="display"):
        env.reset(seed=0)


def test_diverged_simulation_is_an_error_not_an_episode(two_objects):
    env = MassLiftEnv(two_objects)
    env.reset(seed=0)
    env.data.qvel[env.scene.idx.object_dof] = np.nan  # MuJoCo would silently reset the data
    with pytest.raises(RuntimeError, match="diverged.*box_light|diverged.*cyl_mid"):
        env.step(np.zeros(5, np.float32))
