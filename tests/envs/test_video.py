"""Videos of episodes (``video.py``): written, decodable, deterministic, and bad paths named."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from masslift.cli import main
from masslift.envs.controller import ControllerConfig, ScriptedLiftController
from masslift.envs.episodes import run_plan
from masslift.envs.grip import MassLiftGripEnv
from masslift.envs.lift import MassLiftEnv
from masslift.envs.video import (
    RENDER_OPTIONS,
    EpisodeRecorder,
    annotate,
    check_video_path,
    frame_lines,
)

SIZE_HW = (RENDER_OPTIONS["render_height"], RENDER_OPTIONS["render_width"])
EPISODES = [(0, 11, "box_light"), (1, 12, "box_heavy")]


def _scripted(assets, **options):
    env = MassLiftEnv([assets["box_light"], assets["box_heavy"]], prior="oracle", **options)
    return env, ScriptedLiftController(env.config, ControllerConfig())


def test_rollout_writes_an_mp4_of_its_first_episodes(library, tmp_path, capsys):
    video = tmp_path / "rollout.mp4"
    argv = ["rollout", "--objects", str(library), "--episodes", "2", "--video", str(video),
            "--video-episodes", "1", "--no-progress", "--json"]  # fmt: skip
    assert main(argv) == 0
    assert '"video"' in capsys.readouterr().out
    frames = iio.imread(video, plugin="FFMPEG", index=None)
    assert frames.shape[1:] == (*SIZE_HW, 3) and frames.shape[0] > 25  # an episode, > 1 s
    assert iio.immeta(video, plugin="FFMPEG")["fps"] == pytest.approx(25.0)
    assert frames[:, :40].mean() < frames[:, 100:].mean()  # the dark band behind the text


def test_recorded_episodes_are_the_plain_ones_and_frames_repeat_per_seed(assets, tmp_path):
    env, policy = _scripted(assets)
    plain = run_plan(env, policy, EPISODES, 200)
    films = []
    for name in ("a.mp4", "b.gif"):
        env, policy = _scripted(assets, **RENDER_OPTIONS)
        recorder = EpisodeRecorder(env)
        assert run_plan(env, policy, EPISODES, 200) == plain  # filming changes no episode
        recorder.write(tmp_path / name)
        films.append(recorder.frames)
    assert len(films[0]) == len(films[1]) > 2 * 25
    assert all(np.array_equal(a, b) for a, b in zip(*films, strict=True))  # same seeds
    mp4 = iio.imread(tmp_path / "a.mp4", plugin="FFMPEG", index=None)
    assert mp4.shape == (len(films[0]), *SIZE_HW, 3)  # every kept frame, the outcome's included
    gif = iio.imread(tmp_path / "b.gif", index=None)
    # Pillow merges equal frames (the held outcome) into one of a longer duration.
    assert gif.shape[1:] == (*SIZE_HW, 3) and 0 < gif.shape[0] <= len(films[0])
    assert iio.immeta(tmp_path / "b.gif")["duration"] == 40  # ms: 25 fps


def test_a_grip_episode_is_filmed_inside_its_one_step(assets, tmp_path):
    env = MassLiftGripEnv([assets["box_light"]], prior="none", **RENDER_OPTIONS)
    recorder = EpisodeRecorder(env)
    env.reset(seed=3)
    _, _, _, _, info = env.step(np.array([1.0], np.float32))  # the maximum: crushes it
    assert info["crushed"]
    steps = len(recorder.frames)
    assert steps > 10  # the approach and the squeeze, not just the decision
    recorder.write(tmp_path / "grip.gif")
    assert len(recorder.frames) == steps + 25  # the outcome held for 1 s
    assert env.control_observer is None  # detached
    env.close()


def test_frame_text_and_annotation(assets):
    ev = {"object_id": "cup", "mass_prior_kg": 0.25, "mass_prior_sigma_log": 0.3,
          "object_mass_kg": 0.2, "grip_force_n": 4.04}  # fmt: skip
    lines = frame_lines(ev, 5.0, 1.2)
    assert lines == ["cup  t 1.20 s", "prior 0.25 kg (sigma 0.30)", "true mass 0.2 kg",
                     "grip commanded 5.0 N, measured 4.0 N"]  # fmt: skip
    assert frame_lines(ev | {"mass_prior_kg": float("nan")}, 0, 0)[1] == "no prior"
    nan_sigma = frame_lines(ev | {"mass_prior_sigma_log": float("nan")}, 0, 0)[1]
    assert nan_sigma == "prior 0.25 kg (no sigma)"
    white = np.full((*SIZE_HW, 3), 255, np.uint8)
    plain, final = annotate(white, lines), annotate(white, lines, "slipped")
    assert plain.shape == white.shape and (plain[:20] < 255).any() and (white == 255).all()
    assert not np.array_equal(plain, final)


def test_bad_video_paths_are_named_before_any_episode(library, tmp_path, capsys):
    for path, message in (
        (tmp_path / "missing" / "a.mp4", "does not exist"),
        (tmp_path / "a.avi", "unknown format '.avi'"),
        (tmp_path / "a", "unknown format '(no extension)'"),
    ):
        argv = ["rollout", "--objects", str(library), "--episodes", "1", "--video", str(path),
                "--no-progress"]  # fmt: skip
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and str(path) in err
    with pytest.raises(FileNotFoundError, match="does not exist"):
        check_video_path(tmp_path / "missing" / "b.gif")
    assert check_video_path(tmp_path / "B.GIF") == tmp_path / "B.GIF"
    with pytest.raises(ValueError, match="render_mode='rgb_array'"):
        EpisodeRecorder(MassLiftEnv(library))
