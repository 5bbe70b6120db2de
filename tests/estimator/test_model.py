import math

import pytest
import torch

from masslift.estimator.heads import DensityActivationConfig, HeadConfig, MassHeads
from masslift.estimator.model import (
    VARIANTS,
    MassModel,
    ModelConfig,
    build_model,
    recalibrate_batchnorm,
)


def _inputs(b=4, s=32, n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, 3, s, s, generator=g), 0.3 * torch.randn(b, n, 3, generator=g)


@pytest.fixture(scope="module")
def small_models():
    """One model per variant with the paper's architecture (built once; DenseNet is heavy)."""
    return {
        v: build_model(ModelConfig(variant=v, foldingnet=_small_fold()), seed=0) for v in VARIANTS
    }


def _small_fold():
    from masslift.estimator.foldingnet import FoldingNetConfig

    return FoldingNetConfig(grid_size=8, hidden=64)


def test_forward_contract_for_every_variant(small_models):
    images, points = _inputs()
    mass = torch.tensor([0.1, 1.0, 2.0, 5.0])
    for model in small_models.values():
        model.eval()
        pred, loss = model(images, points)
        assert loss is None and pred.mass_kg.shape == (4,) and pred.alde is None
        torch.testing.assert_close(
            pred.mass_kg, pred.density_kg_m3 * pred.volume_m3, rtol=1e-4, atol=0
        )
        pred, loss = model(images, points, mass_kg=mass)
        torch.testing.assert_close(
            loss, (pred.mass_kg.log() - mass.log()).abs().mean(), rtol=1e-4, atol=1e-5
        )
        if model.config.reconstruction:
            assert pred.reconstruction.shape == (4, 64, 3)
            target = 0.3 * torch.randn(4, 50, 3)
            pred, loss = model(images, points, mass_kg=mass, surface=target)
            torch.testing.assert_close(loss, pred.alde.mean() + pred.chamfer.mean())
        else:
            assert pred.reconstruction is None
        if model.points is not None:
            with pytest.raises(ValueError, match="needs a point cloud"):
                model(images)


def test_seed_code_reconstruction_batches_train_chamfer_only():
    model = MassModel(
        ModelConfig(
            variant="densenet+pointnet+foldingnet",
            foldingnet=_small_fold(),
            mass_loss_on_recon_batches=False,
            chamfer_weight=0.5,
        )
    ).eval()
    images, points = _inputs()
    pred, loss = model(images, points, torch.ones(4), 0.3 * torch.randn(4, 20, 3))
    torch.testing.assert_close(loss, 0.5 * pred.chamfer.mean())
    pred, loss = model(images, points, torch.ones(4))  # no complete cloud: ALDE only
    torch.testing.assert_close(loss, pred.alde.mean())


def test_variant_widths_follow_the_paper(small_models):
    assert small_models["densenet"].rgb.project[0].out_features == 1024  # 2E without points
    assert small_models["densenet+pointnet"].rgb.project[0].out_features == 512
    assert small_models["densenet"].points is None and small_models["densenet"].decoder is None
    first = small_models["densenet+dgcnn"].heads.density[0]
    assert (first.in_features, first.out_features, first.bias) == (1024, 512, None)
    with pytest.raises(ValueError, match="variant="):
        ModelConfig(variant="densenet+pointnet2")


def test_density_activation_paper_constants():
    act = DensityActivationConfig()
    x = torch.tensor([0.0, 0.5, 1.0])
    rho = act.log_density(x).exp()
    expected = [math.exp(act.b * (v - act.c)) / act.a for v in (0.0, 0.5, 1.0)]
    torch.testing.assert_close(rho, torch.tensor(expected), rtol=1e-5, atol=0)
    assert 10 < float(rho[0]) < 20 and 900 < float(rho[2]) < 1100  # image2mass's density range
    with pytest.raises(ValueError, match="a > 0"):
        DensityActivationConfig(a=0.0)


@pytest.mark.parametrize("activation", ["relu", "softplus"])
def test_heads_start_at_the_requested_density_and_mass(activation):
    torch.manual_seed(0)
    heads = MassHeads(16, HeadConfig(volume_unit_m3=1e-3, volume_activation=activation)).eval()
    heads.init_outputs(density_kg_m3=800.0, mass_kg=2.0)
    out = heads(torch.randn(5, 16))
    torch.testing.assert_close(out.density_kg_m3, torch.full((5,), 800.0), rtol=1e-4, atol=0)
    torch.testing.assert_close(out.mass_kg, torch.full((5,), 2.0), rtol=1e-4, atol=0)


def test_batchnorm_and_dropout_really_train(small_models):
    model = small_models["densenet+pointnet"]
    images, points = _inputs(b=8)
    model.train()
    bn = model.heads.density[1]
    before = bn.running_mean.clone()
    with torch.no_grad():
        a = model(images, points)[0].log_mass
        b = model(images, points)[0].log_mass
    assert not torch.equal(bn.running_mean, before), "BatchNorm statistics update in train mode"
    assert not torch.allclose(a, b), "Dropout is active in train mode"
    model.eval()
    with torch.no_grad():
        assert torch.equal(model(images, points)[0].log_mass, model(images, points)[0].log_mass)


def test_recalibration_replaces_running_statistics(small_models):
    model = small_models["densenet+pointnet"]
    images, points = _inputs(b=8, seed=4)
    model.eval()
    n = recalibrate_batchnorm(model, [{"images": images, "points": points}])
    assert n == 1 and not model.training
    bn = model.points.mlp[1]  # first PointNet BatchNorm sees the raw features of these points
    feats = model.points.mlp[0](points.transpose(1, 2))  # (B, C, N)
    torch.testing.assert_close(bn.running_mean, feats.mean(dim=(0, 2)), atol=1e-5, rtol=1e-4)
    assert bn.momentum == 0.1  # restored


def test_build_model_is_deterministic_and_leaves_global_rng_alone():
    torch.manual_seed(123)
    state = torch.get_rng_state()
    a = build_model(ModelConfig(variant="densenet+pointnet"), seed=7)
    assert torch.equal(torch.get_rng_state(), state)
    b = build_model(ModelConfig(variant="densenet+pointnet"), seed=7)
    c = build_model(ModelConfig(variant="densenet+pointnet"), seed=8)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)


def test_bf16_precision_runs_densenet_in_bfloat16_and_trains():
    from dataclasses import replace

    from masslift.estimator.rgb import RGBEncoderConfig

    fp32 = build_model(ModelConfig(variant="densenet+pointnet"), seed=3).eval()
    config = replace(fp32.config, rgb=RGBEncoderConfig(precision="bf16"))
    bf16 = build_model(config, seed=3).eval()
    images, points = _inputs(b=4, seed=5)
    with torch.no_grad():
        a, b = fp32.rgb(images), bf16.rgb(images)
        again = bf16.rgb(images)
    assert b.dtype == torch.float32  # the heads see float32 whatever the backbone ran in
    assert torch.equal(b, again)  # deterministic
    assert not torch.equal(a, b), "autocast changed nothing: the backbone did not run in bf16"
    assert (a - b).abs().max() <= 0.05 * a.abs().max()  # bf16 keeps ~3 significant digits
    bf16.train()
    _, loss = bf16(images, points, mass_kg=torch.full((4,), 0.5))
    loss.backward()
    grad = bf16.rgb.backbone.features.conv0.weight.grad
    assert grad.dtype == torch.float32 and bool(torch.isfinite(grad).all())
    assert float(grad.abs().sum()) > 0


def test_unknown_precision_is_rejected_by_name():
    from masslift.estimator.rgb import RGBEncoderConfig

    with pytest.raises(ValueError, match="precision='fp16'"):
        RGBEncoderConfig(precision="fp16")
