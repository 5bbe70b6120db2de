"""rl.curriculum: scripted starts are seeded, leave the time limit alone and train only."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest

import masslift.envs  # noqa: F401 - registers the ids
from masslift.rl import train as rl_train
from masslift.rl.config import RLTrainConfig
from masslift.rl.curriculum import ScriptedStart


def _lift(library, **kw):
    dirs = sorted(str(p) for p in library.iterdir())
    return gymnasium.make("MassLift-v1", objects=dirs, prior="oracle", disable_env_checker=True,
                          **kw)  # fmt: skip


def test_a_seed_gives_the_same_scripted_start(library):
    starts = []
    for _ in range(2):
        env = ScriptedStart(_lift(library), prob=1.0)
        runs = []
        for seed in range(6):
            obs, _ = env.reset(seed=seed)
            runs.append((env.prefix_steps, obs["gripper_pos_m"].copy()))
        env.close()
        starts.append(runs)
    for (k0, pos0), (k1, pos1) in zip(*starts, strict=True):
        assert k0 == k1 and np.array_equal(pos0, pos1)
    prefixes = [k for k, _ in starts[0]]
    assert max(prefixes) > 0 and len(set(prefixes)) > 1  # k is drawn, not fixed


def test_the_prefix_moves_the_gripper_and_not_the_time_limit(library):
    plain = _lift(library)
    env = ScriptedStart(_lift(library), prob=1.0)
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        if env.prefix_steps > 20:  # well into the approach
            break
    else:
        pytest.fail("no prefix of over 20 steps in 10 seeds")
    obs0, _ = plain.reset(seed=seed)
    # The controller has moved the pinch point towards the object.
    before = np.linalg.norm(obs0["gripper_pos_m"][:2] - obs0["object_com_m"][:2])
    after = np.linalg.norm(obs["gripper_pos_m"][:2] - obs["object_com_m"][:2])
    assert after < before
    steps = 0
    while True:  # the policy still has the whole 200 steps
        _, _, terminated, truncated, _ = env.step(np.zeros(5, np.float32))
        steps += 1
        if terminated or truncated:
            break
    assert truncated and steps == 200
    # prob 0 is the env's own reset.
    off = ScriptedStart(_lift(library), prob=0.0)
    obs_off, _ = off.reset(seed=seed)
    assert off.prefix_steps == 0 and np.array_equal(obs_off["gripper_pos_m"], obs0["gripper_pos_m"])
    for e in (plain, env, off):
        e.close()


def test_scripted_starts_are_refused_where_they_do_not_fit(library, tiny_hyperparams, tmp_path):
    with pytest.raises(ValueError, match="not MassLiftGripEnv: the grip tasks script"):
        rl_train.train(RLTrainConfig(objects=library, out=tmp_path / "g", scripted_start=0.5,
                                     hyperparams=tiny_hyperparams))  # fmt: skip
    with pytest.raises(ValueError, match="need privileged=True"):
        ScriptedStart(_lift(library, privileged=False), prob=0.5)
    with pytest.raises(ValueError, match="scripted_start must be in \\[0, 1\\], got 1.5"):
        RLTrainConfig(objects=library, out=tmp_path, scripted_start=1.5)


def test_a_curriculum_run_records_it_and_its_policy_evaluates(library, tiny_hyperparams, tmp_path,
                                                              monkeypatch):  # fmt: skip
    from masslift.rl.evaluate import env_label, evaluate_run

    starts, real = [], rl_train.make_vec_env

    def spy(*args):
        starts.append(args[7] if len(args) > 7 else 0.0)  # scripted_start
        return real(*args)

    monkeypatch.setattr(rl_train, "make_vec_env", spy)
    run = tmp_path / "run"
    cfg = RLTrainConfig(objects=library, out=run, env_id="MassLift-v1", scripted_start=0.5,
                        hyperparams=tiny_hyperparams, timesteps=32, eval_every_steps=16,
                        eval_episodes=1, checkpoint_every_steps=16)  # fmt: skip
    rl_train.train(cfg)
    assert starts == [0.5, 0.0]  # the training envs, not the held-out evaluation's
    info = json.loads((run / "run.json").read_text())
    assert info["curriculum"] == {"scripted_start": 0.5, "max_prefix_steps": 60}
    assert env_label(info) == "MassLift-v1 (max_prefix_steps=60, scripted_start=0.5)"
    report = evaluate_run(run, tmp_path / "ev", episodes=1)
    assert report["summary"]["episodes"] == 1
