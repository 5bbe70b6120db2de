"""Mass priors: parsing, noise, the observation, and the estimator plugged in as on a robot."""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from masslift.envs.lift import MassLiftEnv
from masslift.envs.priors import (
    ConstantPrior,
    NoisyOraclePrior,
    NoPrior,
    OraclePrior,
    make_prior,
)
from masslift.envs.view_priors import EstimatorPrior


def test_make_prior_parses_specs_and_rejects_others(tmp_path):
    assert isinstance(make_prior(None), NoPrior) and isinstance(make_prior("none"), NoPrior)
    assert isinstance(make_prior("oracle"), OraclePrior)
    assert make_prior("noisy:0.25").sigma_log == 0.25
    assert make_prior("constant:0.4").mass_kg == 0.4
    p = ConstantPrior(1.5)
    assert make_prior(p) is p and make_prior(p.spec()).mass_kg == 1.5
    for bad, match in (
        ("oracle:3", "not understood"),
        ("noisy:abc", "noisy:abc"),
        ("constant:-1", "positive"),
        ("noisy:-0.1", ">= 0"),
        ("magic", "not understood"),
        ("no", "not understood"),  # the spec is "none", as parse_prior's
        (3.0, "MassPrior"),
    ):
        with pytest.raises(ValueError, match=match):
            make_prior(bad)
    with pytest.raises(FileNotFoundError, match="nope"):
        make_prior(f"estimator:{tmp_path / 'nope'}")
    with pytest.raises(FileNotFoundError, match="no final.pt or checkpoint.pt"):
        EstimatorPrior(tmp_path)


def test_priors_in_observation_and_info(two_objects):
    mass = two_objects[0].mass_kg
    for prior, expected in (("oracle", mass), ("constant:0.7", 0.7), ("none", None)):
        env = MassLiftEnv([two_objects[0]], prior=prior)
        obs, info = env.reset(seed=0)
        if expected is None:
            assert obs["mass_prior_valid"][0] == 0 and math.isnan(info["mass_prior_kg"])
        else:
            assert obs["mass_prior_valid"][0] == 1
            assert obs["mass_prior"][0] == pytest.approx(math.log(expected), abs=1e-6)
            assert info["mass_prior_kg"] == pytest.approx(expected)
        assert info["prior"] == env.prior.spec()


def test_noisy_oracle_is_seeded_and_log_normal(two_objects):
    env = MassLiftEnv([two_objects[1]], prior=NoisyOraclePrior(0.5))
    true = two_objects[1].mass_kg
    logs = [math.log(env.reset(seed=s)[1]["mass_prior_kg"] / true) for s in range(60)]
    again = [math.log(env.reset(seed=s)[1]["mass_prior_kg"] / true) for s in range(60)]
    assert logs == again
    assert abs(np.mean(logs)) < 0.2 and 0.35 < np.std(logs) < 0.65


class FakeEstimator:
    """Records what the env hands to ``predict`` and answers with the mask's pixel count."""

    def __init__(self):
        self.calls = []

    def predict(self, rgb, depth_m, K, mask):
        self.calls.append((rgb.copy(), depth_m.copy(), K.copy(), mask.copy()))
        return 1e-4 * mask.sum()


def test_estimator_prior_sees_the_kinect_view_of_the_object(two_objects):
    fake = FakeEstimator()
    prior = EstimatorPrior("unused.pt", estimator=fake)
    env = MassLiftEnv(
        [two_objects[1]], prior=prior, obs_mode="rgbd", image_width=640, image_height=480
    )
    obs, info = env.reset(seed=0)
    ((rgb, depth, K, mask),) = fake.calls
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    np.testing.assert_allclose(K, [[588, 0, 320], [0, 588, 240], [0, 0, 1]])
    assert mask.dtype == bool and 500 < mask.sum() < 0.2 * mask.size
    # Isolated like a dataset view: white background, no depth outside the object.
    assert np.all(rgb[~mask] == 255) and np.all(depth[~mask] == 0)
    # Inside the mask: the very pixels of the robot's Kinect image (same pose and intrinsics),
    # real colours, not the segmentation pass's ID colours.
    np.testing.assert_array_equal(rgb[mask], obs["rgb"][mask])
    np.testing.assert_array_equal(depth[mask], obs["depth_m"][mask])
    assert obs["rgb"][mask].mean() > 20
    # The masked depth is the object's: about 0.9 m from the head camera, within its size.
    d = depth[mask]
    assert 0.6 < d.min() and d.max() < 1.2 and d.max() - d.min() < 0.3
    assert info["mass_prior_kg"] == pytest.approx(1e-4 * mask.sum())
    assert obs["mass_prior"][0] == pytest.approx(math.log(1e-4 * mask.sum()), abs=1e-6)


def test_estimator_prior_view_is_noisy_when_asked_and_seeded(two_objects):
    def depths(noise, seed):
        fake = FakeEstimator()
        env = MassLiftEnv(
            [two_objects[1]],
            prior=EstimatorPrior("unused.pt", estimator=fake),
            prior_view_noise=noise,
        )
        obs, _ = env.reset(seed=seed)
        env.close()
        ((_, depth, _, mask),) = fake.calls
        return depth, mask, obs

    clean, mask, clean_obs = depths("none", 0)
    noisy, noisy_mask, noisy_obs = depths("kinect_v1", 0)
    again, _, _ = depths("kinect_v1", 0)
    other, _, _ = depths("kinect_v1", 1)
    np.testing.assert_array_equal(noisy, again)  # same episode seed, same sensor noise
    np.testing.assert_array_equal(noisy_mask, mask)  # the noise moves depth, not the mask
    on = mask & (clean > 0) & (noisy > 0)
    # Kinect v1 at ~0.9 m: a few millimetres of axial noise and 1/8 px disparity steps.
    step_mm = 1e3 * np.abs(noisy[on] - clean[on])
    assert 0.5 < np.median(step_mm) < 10 and (noisy[mask] == 0).any()  # and edge dropouts
    assert not np.array_equal(noisy, other)
    # The noise is drawn after everything else at reset: the episode itself is unchanged (the
    # fake's answer, the mask's pixel count, too).
    assert clean_obs.keys() == noisy_obs.keys()
    for key in clean_obs:
        np.testing.assert_array_equal(clean_obs[key], noisy_obs[key])
    with pytest.raises(ValueError, match="prior_view_noise"):
        MassLiftEnv([two_objects[1]], prior="oracle", prior_view_noise="kinect")


def test_estimator_prior_errors_are_clear(two_objects):
    class Broken:
        def predict(self, rgb, depth_m, K, mask):
            return float("nan")

    env = MassLiftEnv([two_objects[0]], prior=EstimatorPrior("x.pt", estimator=Broken()))
    with pytest.raises(RuntimeError, match="estimator returned nan"):
        env.reset(seed=0)


@pytest.fixture
def estimator_run(tmp_path):
    """A ``masslift train`` run folder holding an untrained 32 px densenet+pointnet."""
    from masslift.estimator.checkpoint import save_checkpoint
    from masslift.estimator.config import preset, with_overrides
    from masslift.estimator.model import build_model

    config = with_overrides(preset("cpu", "densenet+pointnet"), preprocess={"image_size": 32})
    model = build_model(config.model, seed=0, load_weights=False)
    run = tmp_path / "run"
    save_checkpoint(run / "final.pt", model, config, step=0, epoch=0)
    return run


def test_estimator_prior_end_to_end_with_a_real_checkpoint(two_objects, estimator_run):
    prior = make_prior(f"estimator:{estimator_run}")  # a run folder, as `masslift train` leaves it
    env = MassLiftEnv([two_objects[1]], prior=prior)
    obs, info = env.reset(seed=0)
    assert obs["mass_prior_valid"][0] == 1 and info["mass_prior_kg"] > 0
    first = info["mass_prior_kg"]
    assert env.reset(seed=0)[1]["mass_prior_kg"] == first  # same view, same answer
    # The prior pickles as its path (for async vector envs) and reloads the same model.
    clone = pickle.loads(pickle.dumps(env))
    assert clone.prior._estimator is None
    assert clone.reset(seed=0)[1]["mass_prior_kg"] == pytest.approx(first, rel=1e-6)
    env.close()
    clone.close()


_RENDER_THEN_ESTIMATE = """
import sys
from masslift.assets.object_asset import ObjectAsset
from masslift.envs.lift import MassLiftEnv

assert "torch" not in sys.modules, "a plain env must not import torch"
objects = [ObjectAsset.load(sys.argv[1])]
video = MassLiftEnv(objects, render_mode="rgb_array")
video.reset(seed=0)
frame = video.render()  # a GL context (Mesa's LLVM) exists from here on
env = MassLiftEnv(objects, prior="estimator:" + sys.argv[2])
obs, info = env.reset(seed=0)
print("ok", frame.shape, info["mass_prior_kg"] > 0)
"""


def test_render_then_estimator_prior_in_one_process(two_objects, estimator_run):
    # A user's script that renders a video, then evaluates an estimator prior: torch and
    # torchvision are imported after Mesa's EGL context exists (this died with SIGSEGV).
    result = subprocess.run(
        [
            sys.executable,
            "-c",
            _RENDER_THEN_ESTIMATE,
            str(two_objects[1].folder),
            str(estimator_run),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert result.returncode == 0, f"exit {result.returncode}: {result.stderr[-2000:]}"
    assert result.stdout.split()[0] == "ok" and result.stdout.split()[-1] == "True"


EXAMPLE_ESTIMATOR = Path(__file__).parents[2] / "docs" / "examples" / "box_density.py"
_PLUGIN = """
import numpy as np

class Pixels:
    def predict(self, rgb, depth_m, K, mask):
        assert rgb.shape == (480, 640, 3) and depth_m.shape == (480, 640) and K.shape == (3, 3)
        return 1e-4 * float(mask.sum())

def make():
    return Pixels()

def make_text():
    class Text:
        def predict(self, rgb, depth_m, K, mask):
            return "heavy"
    return Text()

def make_nothing():
    return object()

NOT_A_FUNCTION = 3
"""


def test_python_plugin_prior_runs_your_estimator_on_the_robot_view(two_objects, tmp_path):
    from masslift.envs.view_priors import MassEstimatorLike, PluginPrior

    plugin = tmp_path / "my_estimator.py"
    plugin.write_text(_PLUGIN)
    prior = make_prior(f"python:{plugin}:make")
    assert isinstance(prior, PluginPrior) and isinstance(prior.estimator, MassEstimatorLike)
    env = MassLiftEnv([two_objects[0]], prior=prior)
    obs, info = env.reset(seed=0)
    assert info["prior"] == f"python:{plugin}:make" and info["mass_prior_kg"] > 0
    clone = pickle.loads(pickle.dumps(env))  # pickles as its target, rebuilt in the receiver
    assert clone.reset(seed=0)[1]["mass_prior_kg"] == info["mass_prior_kg"]
    # The tutorial's example estimator, by path.
    example = make_prior(f"python:{EXAMPLE_ESTIMATOR}:make")
    assert MassLiftEnv([two_objects[1]], prior=example).reset(seed=1)[1]["mass_prior_kg"] > 0


def test_python_plugin_errors_name_what_is_wrong(two_objects, tmp_path):
    plugin = tmp_path / "my_estimator.py"
    plugin.write_text(_PLUGIN)
    for spec, match in (
        (f"python:{tmp_path / 'gone.py'}:make", "gone.py not found"),
        ("python:no_such_module_xyz:make", "cannot import 'no_such_module_xyz'"),
        (f"python:{plugin}:missing", "has no function 'missing'"),
        (f"python:{plugin}:NOT_A_FUNCTION", "'NOT_A_FUNCTION' is not callable"),
        (f"python:{plugin}:make_nothing", "returned a object without predict"),
        ("python:make", "expected python:MODULE:FACTORY"),
    ):
        with pytest.raises(ValueError, match=match):
            make_prior(spec)
    env = MassLiftEnv([two_objects[0]], prior=f"python:{plugin}:make_text")
    with pytest.raises(RuntimeError, match=r"predict returned 'heavy' \(str\) for 'box_light'"):
        env.reset(seed=0)


def test_csv_prior_reads_masses_per_object_and_names_missing_ones(two_objects, tmp_path):
    from masslift.envs.priors import CsvPrior

    table = tmp_path / "predictions.csv"
    table.write_text("object_id,mass_kg,model\nbox_light,0.33,mine\n")
    env = MassLiftEnv(two_objects, prior=f"csv:{table}")
    assert env.reset(seed=0, options={"object_id": "box_light"})[1]["mass_prior_kg"] == 0.33
    with pytest.raises(ValueError, match=r"no row for object 'cyl_mid' \(1 objects"):
        env.reset(seed=0, options={"object_id": "cyl_mid"})
    for text, match in (
        ("id,mass\nbox_light,0.3\n", "needs columns object_id and mass_kg"),
        ("object_id,mass_kg\nbox_light,-1\n", "line 2: need an object_id and a positive"),
        ("object_id,mass_kg\nbox_light,heavy\n", "'heavy'"),
        ("object_id,mass_kg\nbox_light,0.3\nbox_light,0.4\n", "line 3: 'box_light' given twice"),
    ):
        table.write_text(text)
        with pytest.raises(ValueError, match=match):
            CsvPrior(table)
    with pytest.raises(FileNotFoundError, match="gone.csv: file not found"):
        make_prior(f"csv:{tmp_path / 'gone.csv'}")
