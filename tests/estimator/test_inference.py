import numpy as np
import pytest
import torch

from masslift.estimator.checkpoint import load_checkpoint, save_checkpoint
from masslift.estimator.config import preset, with_overrides
from masslift.estimator.inference import MassEstimator
from masslift.estimator.model import build_model


@pytest.fixture(scope="module")
def estimator():
    config = with_overrides(
        preset("cpu", "densenet+pointnet"),
        **{"preprocess.image_size": 32, "preprocess.n_points": 128},
    )
    return MassEstimator(build_model(config.model, seed=3, load_weights=False), config)


@pytest.fixture
def view(synthetic):
    item = synthetic(n_objects=2)[0]
    return item["rgb"], item["depth_m"], item["K"], item["mask"]


def test_single_and_batched_predictions_agree(estimator, view, synthetic):
    est = estimator.predict(*view)
    mass = est.mass_kg
    assert isinstance(mass, float) and np.isfinite(mass) and mass > 0
    assert est.sigma_log > 0  # the cpu preset predicts sigma of ln(mass)
    other = synthetic(n_objects=2)[6]
    batch = [
        np.stack([a, b])
        for a, b in zip(
            view, (other["rgb"], other["depth_m"], other["K"], other["mask"]), strict=True
        )
    ]
    masses = estimator.predict(*batch).mass_kg
    assert masses.shape == (2,) and masses.dtype == np.float64
    assert masses[0] == pytest.approx(mass, rel=1e-5)
    assert masses[1] == pytest.approx(estimator.predict(*batch_item(batch, 1)).mass_kg, rel=1e-5)
    # One K for the whole batch is accepted too.
    np.testing.assert_allclose(
        estimator.predict(batch[0], batch[1], view[2], batch[3]).mass_kg, masses, rtol=1e-5
    )
    assert estimator.predict(*view).mass_kg == mass  # deterministic
    details = estimator.predict_details(*view)
    assert details["mass_kg"][0] == pytest.approx(
        details["density_kg_m3"][0] * details["volume_m3"][0], rel=1e-4
    )


def batch_item(batch, i):
    return [a[i] for a in batch]


def test_predictions_unchanged_after_save_and_load(estimator, view, tmp_path):
    before = estimator.predict(*view)
    path = save_checkpoint(
        tmp_path / "final.pt", estimator.model, estimator.config, step=0, epoch=0
    )
    loaded = MassEstimator.from_checkpoint(path)
    assert loaded.predict(*view).mass_kg == before.mass_kg
    assert loaded.config == estimator.config
    state = load_checkpoint(path)
    assert state["preprocess"]["image_size"] == 32
    assert state["variant"] == estimator.config.model.label == "mobilenet_v3_small+pointnet"
    assert set(state["density_activation"]) == {"a", "b", "c"}


def _broken(view, what):
    rgb, depth, K, mask = (a.copy() for a in view)
    if what == "empty mask":
        mask[:] = False
    elif what == "zero depth":
        depth[:] = 0
    elif what == "nan depth":
        depth[mask] = np.nan
    elif what == "float rgb":
        rgb = rgb.astype(np.float32)
    elif what == "depth shape":
        depth = depth[:-1]
    elif what == "mask dtype":
        mask = mask.astype(np.uint8)
    elif what == "bad K":
        K = np.zeros((3, 3))
    elif what == "few points":
        keep = np.zeros_like(mask)
        keep[np.unravel_index(np.flatnonzero(mask)[:3], mask.shape)] = True
        mask = keep
    return rgb, depth, K, mask


@pytest.mark.parametrize(
    "what, message",
    [
        ("empty mask", "mask is empty"),
        ("zero depth", "zero on every object pixel"),
        ("nan depth", "NaN"),
        ("float rgb", "rgb must be uint8"),
        ("depth shape", "depth_m must be float"),
        ("mask dtype", "mask must be bool"),
        ("bad K", "fx, fy > 0"),
        ("few points", "only 3 object pixels"),
    ],
)
def test_bad_views_raise_clear_errors(estimator, view, what, message):
    with pytest.raises(ValueError, match=message):
        estimator.predict(*_broken(view, what))


def test_bad_batches_raise_clear_errors(estimator, view):
    rgb, depth, K, mask = view
    with pytest.raises(ValueError, match="leading batch dim of 2"):
        estimator.predict(np.stack([rgb, rgb]), depth[None], K, np.stack([mask, mask]))
    with pytest.raises(ValueError, match="view 1: mask is empty"):
        estimator.predict(
            np.stack([rgb, rgb]), np.stack([depth, depth]), K, np.stack([mask, np.zeros_like(mask)])
        )
    with pytest.raises(ValueError, match="rgb must be"):
        estimator.predict(rgb[0], depth, K, mask)


def test_missing_or_foreign_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        MassEstimator.from_checkpoint(tmp_path / "nope.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        MassEstimator.from_checkpoint(tmp_path / "junk.pt")
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a masslift estimator checkpoint"):
        MassEstimator.from_checkpoint(tmp_path / "other.pt")


def test_a_checkpoint_without_a_field_is_refused_and_names_it(estimator, tmp_path):
    # No defaults fill in what a checkpoint lacks: it was written by other code.
    path = save_checkpoint(tmp_path / "final.pt", estimator.model, estimator.config, 0, 0)
    state = torch.load(path, weights_only=True)
    del state["elapsed_s"]
    torch.save(state, tmp_path / "no_clock.pt")
    with pytest.raises(ValueError, match=r"no_clock.pt: checkpoint lacks \['elapsed_s'\]"):
        load_checkpoint(tmp_path / "no_clock.pt")
    state = torch.load(path, weights_only=True)
    del state["config"]["calibration_fraction"]
    torch.save(state, tmp_path / "old_config.pt")
    with pytest.raises(ValueError, match=r"missing field\(s\) \['calibration_fraction'\] for Tr"):
        MassEstimator.from_checkpoint(tmp_path / "old_config.pt")
    state = torch.load(path, weights_only=True)
    del state["config"]["preprocess"]["crop"]
    torch.save(state, tmp_path / "old_crop.pt")
    with pytest.raises(ValueError, match=r"config.preprocess: missing field\(s\) \['crop'\]"):
        load_checkpoint(tmp_path / "old_crop.pt")
