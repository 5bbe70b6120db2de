"""rl.demos: scripted demonstrations are seeded and successful; the clone fits them; a run
with --demo-episodes clones once, records it and resumes without cloning again."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest

import masslift.envs  # noqa: F401 - registers the ids
from masslift.rl import demos as rl_demos
from masslift.rl import runs as rl_runs
from masslift.rl import train as rl_train
from masslift.rl.config import RLTrainConfig


def _lift(library, **kw):
    dirs = sorted(str(p) for p in library.iterdir())
    return gymnasium.make("MassLift-v1", objects=dirs, prior="oracle", disable_env_checker=True,
                          **kw)  # fmt: skip


def _demos(library, episodes=3, seed=7):
    env = _lift(library)
    try:
        return rl_demos.collect_demos(env, episodes, seed)
    finally:
        env.close()


def test_demos_are_seeded_and_keep_whole_successful_episodes(library):
    a, b = _demos(library), _demos(library)
    assert a.kept == b.kept and 0 < a.kept <= a.episodes == 3
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.rewards, b.rewards)
    for key in a.obs:
        assert np.array_equal(a.obs[key], b.obs[key])
    n = len(a.actions)
    assert a.actions.shape == (n, 5) and np.all(np.abs(a.actions) <= 1.0)
    assert all(v.shape[0] == n for v in a.obs.values()) and a.rewards.shape == (n,)
    assert a.episode_starts.sum() == a.kept and a.episode_starts[0]
    # A successful scripted lift ends on success (the default terminate_on_success), not by
    # the time limit, so no tail is bootstrapped.
    assert not a.truncated_ends.any()
    other = _demos(library, seed=8)
    assert not np.array_equal(other.obs["gripper_pos_m"][:5], a.obs["gripper_pos_m"][:5])


def test_normalized_returns_are_discounted_per_episode():
    demos = rl_demos.Demos(
        obs={}, actions=np.zeros((5, 5), np.float32),
        rewards=np.array([1.0, 2.0, 3.0, 1.0, 1.0]),
        episode_starts=np.array([True, False, False, True, False]),
        truncated_ends=np.array([False, False, False, False, True]),
        episodes=2, kept=2,
    )  # fmt: skip
    g = 0.5
    out = rl_demos._normalized_returns(demos, None, g)
    # Episode 1 terminates: 3, 2 + 0.5 * 3, 1 + 0.5 * 3.5. Episode 2 is truncated: its last
    # reward is taken to go on, 1 / (1 - 0.5) = 2, then 1 + 0.5 * 2.
    assert out == pytest.approx([2.75, 3.5, 3.0, 2.0, 2.0])


def test_the_clone_fits_the_scripted_actions_and_seeds_the_statistics(library):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    demos = _demos(library, episodes=2)
    venv = VecNormalize(DummyVecEnv([lambda: _lift(library)]),
                        norm_obs_keys=["gripper_pos_m", "object_pos_m"])  # fmt: skip
    model = PPO("MultiInputPolicy", venv, seed=0, device="cpu",
                policy_kwargs={"net_arch": [32, 32]})  # fmt: skip

    def error():
        import torch

        obs = venv.normalize_obs({k: v.copy() for k, v in demos.obs.items()})
        with torch.no_grad():
            t = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in obs.items()}
            mean = model.policy.get_distribution(t).distribution.mean.numpy()
        return float(np.abs(mean - demos.actions).mean())

    before = error()
    fit = rl_demos.behaviour_clone(model, venv, demos, epochs=300, seed=0)
    assert fit["states"] == len(demos.actions)
    assert error() < 0.5 * before
    # The statistics saw the demonstrations: the mean gripper position is theirs.
    assert venv.obs_rms["gripper_pos_m"].mean == pytest.approx(
        demos.obs["gripper_pos_m"].mean(0), abs=1e-3
    )
    std = np.exp(model.policy.log_std.detach().numpy())
    assert np.all(std[:4] >= rl_demos.MIN_MOTION_STD - 1e-6)
    venv.close()


def test_a_demo_run_clones_once_and_resumes_from_the_clone(library, tiny_hyperparams, tmp_path,
                                                           monkeypatch):  # fmt: skip
    from masslift.rl.evaluate import env_label

    run = tmp_path / "run"
    kw = dict(objects=library, out=run, env_id="MassLift-v1", demo_episodes=2, bc_epochs=2,
              hyperparams=tiny_hyperparams, eval_every_steps=16, eval_episodes=1,
              checkpoint_every_steps=1_000)  # fmt: skip
    rl_train.train(RLTrainConfig(timesteps=16, **kw))
    info = json.loads((run / "run.json").read_text())
    assert info["pretrain"] == {"demo_episodes": 2, "bc_epochs": 2}
    assert env_label(info) == "MassLift-v1 (bc_epochs=2, demo_episodes=2)"
    pre = json.loads((run / "pretrain.json").read_text())
    assert pre["demo_episodes"] == 2 and 0 <= pre["held_out_success"] <= 1
    first = rl_runs.eval_history(run)[0]  # the clone's evaluation starts the curve
    assert first["timesteps"] == 0 and first["success_rate"] == pre["held_out_success"]
    assert first["train_s"] == pytest.approx(pre["collect_s"] + pre["fit_s"])
    assert (run / "checkpoints" / "model_0_steps.zip").is_file()
    assert (run / "checkpoints" / "model_vecnormalize_0_steps.pkl").is_file()

    def refuse(*args, **kwargs):
        raise AssertionError("a resumed run cloned again")

    monkeypatch.setattr(rl_demos, "collect_demos", refuse)
    (run / "train.json").unlink()  # as if killed after the clone's checkpoint
    record = rl_train.train(RLTrainConfig(timesteps=32, **kw))
    assert record["resumed_from"] == 0 and record["timesteps"] >= 32


def test_demonstrations_are_refused_where_no_expert_fits(library, tiny_hyperparams, tmp_path):
    with pytest.raises(ValueError, match="not MassLiftGripEnv"):
        rl_train.train(RLTrainConfig(objects=library, out=tmp_path / "g", demo_episodes=2,
                                     hyperparams=tiny_hyperparams))  # fmt: skip
    with pytest.raises(ValueError, match="demo_episodes must be >= 0"):
        RLTrainConfig(objects=library, out=tmp_path, demo_episodes=-1)
