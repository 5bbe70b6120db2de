"""The RGB encoder's architecture (``model.rgb.arch``): building, training, configs, checkpoints."""

import pytest
import torch
import torchvision

from masslift.cli import build_parser
from masslift.envs.view_priors import checkpoint_variant
from masslift.estimator.checkpoint import load_checkpoint, model_from_checkpoint, save_checkpoint
from masslift.estimator.cli import train_options
from masslift.estimator.config import TrainConfig, with_overrides
from masslift.estimator.model import ModelConfig, build_model
from masslift.estimator.rgb import (
    FEATURE_DIMS,
    RGB_ARCHS,
    RGBEncoder,
    RGBEncoderConfig,
    imagenet_weights_path,
)
from masslift.estimator.train_config import train_config

# The torchvision class each architecture's backbone is.
BACKBONES = {
    "densenet121": torchvision.models.DenseNet,
    "resnet18": torchvision.models.ResNet,
    "mobilenet_v3_small": torchvision.models.MobileNetV3,
    "mobilenet_v3_large": torchvision.models.MobileNetV3,
    "efficientnet_b0": torchvision.models.EfficientNet,
}
# Small heads and embedding: the RGB network is what is under test, and it stays full size.
EMBED_DIM = 32


def _config(arch: str) -> TrainConfig:
    return TrainConfig(model=ModelConfig(embed_dim=EMBED_DIM, rgb=RGBEncoderConfig(arch=arch)))


def _inputs(b: int = 2, s: int = 64, n: int = 64, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    images = torch.randn(b, 3, s, s, generator=g)  # (B, 3, S, S)
    points = 0.3 * torch.randn(b, n, 3, generator=g)  # (B, N, 3)
    return images, points, torch.tensor([0.2, 3.0])[:b]


def test_every_arch_is_listed_with_its_backbone():
    assert RGB_ARCHS[0] == "densenet121" and set(RGB_ARCHS) == set(BACKBONES) == set(FEATURE_DIMS)
    assert RGBEncoderConfig().arch == "densenet121"  # today's model unless asked otherwise


@pytest.mark.parametrize("arch", RGB_ARCHS)
def test_each_arch_trains_one_step_at_64_px(arch):
    model = build_model(_config(arch).model, seed=0, load_weights=False)
    assert isinstance(model.rgb.backbone, BACKBONES[arch])
    assert model.rgb.project[0].in_features == FEATURE_DIMS[arch]
    images, points, mass = _inputs()
    with torch.no_grad():  # the head's input contract: (B, E) from the RGB branch
        assert model.rgb(images).shape == (2, EMBED_DIM)
    stem = next(model.rgb.backbone.parameters())
    watched = {"stem": stem, "project": model.rgb.project[0].weight}
    before = {k: v.detach().clone() for k, v in watched.items()}
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()
    _, loss = model(images, points, mass_kg=mass)
    assert loss is not None and torch.isfinite(loss)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    for name, value in watched.items():
        assert not torch.equal(value, before[name]), f"{arch}: {name} did not change"


@pytest.mark.parametrize("arch", [a for a in RGB_ARCHS if a != "densenet121"])
def test_cheaper_archs_encode_32_and_112_px_crops(arch):
    # 32 px is the preprocessing's floor (a 1 x 1 final map), 112 px a larger crop (4 x 4).
    encoder = RGBEncoder(RGBEncoderConfig(arch=arch), 8).eval()
    with torch.no_grad():
        for size_px in (32, 112):
            assert encoder(torch.randn(2, 3, size_px, size_px)).shape == (2, 8)


def _train_args(*extra: str):
    argv = ["train", "--data", "d", "--model", "densenet+pointnet", "--out", "o", *extra]
    return build_parser().parse_args(argv)


def test_the_set_override_of_masslift_train_reaches_the_model():
    args = _train_args("--set", "model.rgb.arch=resnet18")
    config = train_config(args.model, args.preset, **train_options(args))
    assert config.model.rgb.arch == "resnet18" and config.model.label == "resnet18+pointnet"
    assert isinstance(build_model(config.model, 0).rgb.backbone, torchvision.models.ResNet)
    preset_config = train_config(args.model, args.preset)
    assert config.preprocess == preset_config.preprocess  # the rest of the preset is untouched
    assert preset_config.model.rgb.arch == "mobilenet_v3_small"  # the frontier's cpu choice
    rgb_only = with_overrides(
        TrainConfig(model=ModelConfig(variant="densenet")), **{"model.rgb.arch": "efficientnet_b0"}
    )
    assert rgb_only.model.label == "efficientnet_b0"
    assert TrainConfig().model.label == "densenet+pointnet"


def test_an_unknown_arch_names_the_field_and_the_choices():
    message = r"model\.rgb\.arch='vgg16'.*densenet121, resnet18, mobilenet_v3_small"
    with pytest.raises(ValueError, match=message):
        RGBEncoderConfig(arch="vgg16")
    args = _train_args("--set", "model.rgb.arch=vgg16")
    with pytest.raises(ValueError, match=message):
        train_config(args.model, args.preset, **train_options(args))


def test_a_resnet18_checkpoint_reloads_as_resnet18(tmp_path):
    config = _config("resnet18")
    model = build_model(config.model, seed=1, load_weights=False).eval()
    path = save_checkpoint(tmp_path / "final.pt", model, config, step=0, epoch=0)
    state = load_checkpoint(path)
    assert state["config"].model.rgb.arch == "resnet18"
    assert state["variant"] == "resnet18+pointnet" == checkpoint_variant(path)
    loaded = model_from_checkpoint(state).eval()
    assert isinstance(loaded.rgb.backbone, torchvision.models.ResNet)
    images, points, _ = _inputs(seed=2)
    with torch.no_grad():
        a, b = model(images, points)[0], loaded(images, points)[0]
    assert torch.equal(a.mass_kg, b.mass_kg) and torch.equal(a.log_mass, b.log_mass)


def test_a_checkpoint_from_before_the_arch_field_loads_as_densenet121(tmp_path):
    config = _config("densenet121")
    model = build_model(config.model, seed=1, load_weights=False).eval()
    path = save_checkpoint(tmp_path / "final.pt", model, config, step=0, epoch=0)
    state = torch.load(path, weights_only=True)
    del state["config"]["model"]["rgb"]["arch"]  # what the code before the field wrote
    torch.save(state, tmp_path / "old.pt")
    old = load_checkpoint(tmp_path / "old.pt")
    assert old["config"] == config
    assert checkpoint_variant(tmp_path / "old.pt") == "densenet+pointnet"
    loaded = model_from_checkpoint(old).eval()
    assert isinstance(loaded.rgb.backbone, torchvision.models.DenseNet)
    images, points, _ = _inputs(seed=2)
    with torch.no_grad():
        assert torch.equal(model(images, points)[0].mass_kg, loaded(images, points)[0].mass_kg)


def test_a_checkpoint_naming_an_unknown_arch_is_refused(tmp_path):
    config = _config("mobilenet_v3_small")
    model = build_model(config.model, seed=1, load_weights=False)
    path = save_checkpoint(tmp_path / "final.pt", model, config, step=0, epoch=0)
    state = torch.load(path, weights_only=True)
    state["config"]["model"]["rgb"]["arch"] = "resnet9000"  # code newer than this one
    torch.save(state, tmp_path / "future.pt")
    with pytest.raises(ValueError, match=r"future\.pt: config\.model\.rgb: model\.rgb\.arch='res"):
        load_checkpoint(tmp_path / "future.pt")


def test_other_archs_load_torchvision_state_dicts_and_never_download(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    cached = imagenet_weights_path("mobilenet_v3_small")
    assert cached == tmp_path / "hub" / "checkpoints" / "mobilenet_v3_small-047dcff4.pth"
    with pytest.raises(FileNotFoundError, match="mobilenet_v3_small weights not found.*never"):
        RGBEncoder(RGBEncoderConfig(arch="mobilenet_v3_small", weights="imagenet"), 8)
    torch.manual_seed(0)
    reference = torchvision.models.mobilenet_v3_small(weights=None)
    cached.parent.mkdir(parents=True)
    torch.save(reference.state_dict(), cached)  # as torchvision's download would leave it
    for weights in ("imagenet", str(cached)):
        encoder = RGBEncoder(RGBEncoderConfig(arch="mobilenet_v3_small", weights=weights), 8)
        loaded = encoder.backbone.state_dict()
        # The classifier is dropped after loading; everything else is the file's.
        assert not any(key.startswith("classifier.") for key in loaded)
        for key, value in reference.state_dict().items():
            if not key.startswith("classifier."):
                assert torch.equal(loaded[key], value)
    with pytest.raises(ValueError, match="not a state dict of torchvision's resnet18"):
        RGBEncoder(RGBEncoderConfig(arch="resnet18", weights=str(cached)), 8)
