"""Point-cloud encoders and the primitive denoiser (built for every registered encoder)."""

from __future__ import annotations

import pytest
import torch
from models_testkit import TINY_ENCODER_OPTIONS

from cpmlang.errors import CpmError
from cpmlang.models.config import preset
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.encoders import ENCODERS, build_encoder


def clouds(B: int, P: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(B, P, 3, generator=g) - 0.5) * 0.1


def test_every_encoder_of_the_models_has_tiny_test_options():
    # Other packages (the baselines' mask-channel encoders) may register more encoders.
    own = {name for name, cls in ENCODERS.items() if cls.__module__ == "cpmlang.models.encoders"}
    assert own == set(TINY_ENCODER_OPTIONS) and {"pointnet", "pct"} <= own


@pytest.mark.parametrize("name", sorted(TINY_ENCODER_OPTIONS))
def test_encoder_shapes_and_gradients(name):
    encoder = build_encoder(name, 10, **TINY_ENCODER_OPTIONS[name])
    points = clouds(3, 40).requires_grad_()
    features = encoder(points)
    assert features.shape == (3, 10)
    features.sum().backward()
    assert torch.isfinite(points.grad).all()
    with pytest.raises(ValueError, match=r"\(B, P, 3\)"):
        encoder(torch.zeros(3, 40, 2))


def test_pointnet_is_permutation_invariant():
    encoder = build_encoder("pointnet", 8, widths=[8, 16]).eval()
    points = clouds(2, 50)
    perm = torch.randperm(50)
    assert torch.allclose(encoder(points), encoder(points[:, perm]), atol=1e-6)


def test_build_encoder_errors():
    with pytest.raises(CpmError, match="did you mean 'pointnet'"):
        build_encoder("pointnt", 8)
    with pytest.raises(CpmError, match="unknown option 'width'"):
        build_encoder("pointnet", 8, width=[8])


@pytest.mark.parametrize("encoder", sorted(ENCODERS))
def test_forward_equals_encode_then_denoise(tiny_config, encoder):
    config = tiny_config(encoder)
    model = PrimitiveDenoiser(config).eval()
    B = 5
    a, f = clouds(B, config.num_points, 1), clouds(B, config.num_points, 2)
    x_t = torch.randn(B, 2, 6)
    t = torch.randint(0, config.diffusion_steps, (B,))
    with torch.no_grad():
        eps = model(x_t, t, a, f)
        split = model.denoise(x_t, t, model.encode_points(a), model.encode_points(f))
    assert eps.shape == (B, 2, 6)
    assert torch.allclose(eps, split, atol=1e-5)


def test_denoise_broadcasts_one_scene_over_samples(tiny_config):
    config = tiny_config()
    model = PrimitiveDenoiser(config).eval()
    a, f = clouds(1, config.num_points, 1), clouds(1, config.num_points, 2)
    x_t = torch.randn(7, 2, 6)
    with torch.no_grad():
        fa, ff = model.encode_points(a), model.encode_points(f)
        assert fa.shape == (1, model.feature_dim)
        once = model.denoise(x_t, torch.full((7,), 3), fa, ff)
        each = model.denoise(x_t, torch.full((7,), 3), fa.expand(7, -1), ff.expand(7, -1))
        scalar_t = model.denoise(x_t, torch.tensor(3), fa, ff)
    assert torch.allclose(once, each) and torch.allclose(once, scalar_t)


def test_denoise_keeps_float64_and_gradients(tiny_config):
    model = PrimitiveDenoiser(tiny_config()).eval()
    fa = model.encode_points(clouds(1, 32)).detach()
    x_t = torch.randn(3, 2, 6, dtype=torch.float64, requires_grad=True)
    eps = model.denoise(x_t, torch.tensor([0, 1, 2]), fa, fa)
    assert eps.dtype == torch.float64
    eps.sum().backward()
    assert torch.isfinite(x_t.grad).all() and x_t.grad.abs().sum() > 0


def test_denoise_shape_checks(tiny_config):
    model = PrimitiveDenoiser(tiny_config())
    fa = torch.zeros(2, model.feature_dim)
    with pytest.raises(ValueError, match="x_t"):
        model.denoise(torch.zeros(2, 3, 6), torch.zeros(2, dtype=torch.long), fa, fa)
    with pytest.raises(ValueError, match="t must"):
        model.denoise(torch.zeros(2, 2, 6), torch.zeros(3, dtype=torch.long), fa, fa)


def test_paper_preset_matches_the_appendix_table():
    config = preset("paper")
    model = PrimitiveDenoiser(config)
    assert config.encoder == "pct" and config.num_points == 512
    assert model.point_encoder.out_dim == 200
    assert model.pose_encoder[-1].out_features == 200
    assert model.position.embedding_dim == 16
    assert model.time[0](torch.tensor([0])).shape == (1, 40)
    layers = model.transformer.layers
    assert len(layers) == 4
    assert layers[0].self_attn.num_heads == 4
    assert layers[0].self_attn.embed_dim == 200 + 16 + 40
    assert layers[0].linear1.out_features == 128  # "Transformer hidden dim"
    assert layers[0].dropout.p == 0.0
    assert (config.diffusion_steps, config.beta_start, config.beta_end, config.beta_schedule) == (200, 1e-4, 0.02, "linear")
    assert (config.loss, config.max_epochs, config.lr, config.grad_clip) == ("huber", 2000, 1e-4, 1.0)


@pytest.mark.parametrize("norm", ["none", "batch"])
def test_sample_and_group_equals_the_direct_formula(norm):
    """PCT's neighbour embedding projects points before gathering; it must equal
    LBR(LBR([f_neighbour - f_centre; f_centre])) max-pooled, as written in Guo et al."""
    from cpmlang.models.encoders import SampleAndGroup, farthest_point_sample, index_points

    torch.manual_seed(0)
    group = SampleAndGroup(8, 16, num_centres=10, num_neighbours=5, norm=norm)
    xyz, features = torch.randn(2, 40, 3), torch.randn(2, 40, 8)
    centres, out = group(xyz, features)
    centre_idx = farthest_point_sample(xyz, 10)
    neighbour_idx = torch.cdist(index_points(xyz, centre_idx), xyz).topk(5, largest=False).indices
    neighbours = index_points(features, neighbour_idx)
    centre = index_points(features, centre_idx)[:, :, None].expand_as(neighbours)
    expected = group.mlp(torch.cat([neighbours - centre, centre], dim=-1)).amax(dim=2)
    assert torch.equal(centres, index_points(xyz, centre_idx))
    assert torch.allclose(out, expected, atol=1e-5)


def test_inference_encoder_equals_the_module():
    """The sampler's hand-written eval path computes what nn.TransformerEncoder does."""
    from cpmlang.models.config import preset
    from cpmlang.models.denoiser import PrimitiveDenoiser, _encoder_inference

    for name in ("tiny", "small"):
        model = PrimitiveDenoiser(preset(name)).eval()
        tokens = torch.randn(5, 4, model.config.width)
        with torch.no_grad():
            torch.testing.assert_close(
                _encoder_inference(model.transformer, tokens), model.transformer(tokens), atol=1e-5, rtol=1e-5
            )


def test_stacked_denoisers_equal_each_denoiser():
    """Three primitives evaluated as one batched network predict what each predicts alone."""
    from cpmlang.models.config import preset
    from cpmlang.models.denoiser import PrimitiveDenoiser, StackedDenoisers

    for name in ("tiny", "small"):
        models = []
        for seed in range(3):
            torch.manual_seed(seed)
            models.append(PrimitiveDenoiser(preset(name)).eval())
        points = [torch.randn(2, models[0].config.num_points, 3) * 0.05 for _ in models]
        with torch.no_grad():
            features = [m.encode_points(p) for m, p in zip(models, points)]
            stacked = StackedDenoisers(models, torch.stack([f[0] for f in features]), torch.stack([f[1] for f in features]))
            x = torch.randn(3, 5, 2, 6, dtype=torch.float64)
            for t in (0, 77, 199):
                together = stacked.denoise(x, t)
                for c, model in enumerate(models):
                    alone = model.denoise(x[c].float(), torch.full((5,), t), features[c][0:1], features[c][1:2]).double()
                    torch.testing.assert_close(together[c], alone, atol=2e-5, rtol=1e-4)
    assert not StackedDenoisers.compatible([models[0], PrimitiveDenoiser(preset("tiny")).eval()])


def test_stacked_weights_follow_an_in_place_update():
    """The stacked weights are cached per set of networks; changing a weight in place (an
    optimiser step) is seen by the next stack, not hidden by the cache."""
    from cpmlang.models.config import preset
    from cpmlang.models.denoiser import PrimitiveDenoiser, StackedDenoisers

    torch.manual_seed(0)
    models = [PrimitiveDenoiser(preset("tiny")).eval() for _ in range(2)]
    points = torch.randn(2, models[0].config.num_points, 3) * 0.05  # an anchor and a function cloud
    x = torch.randn(2, 3, 2, 6, dtype=torch.float64)
    with torch.no_grad():
        features = [m.encode_points(points) for m in models]
        anchors, functions = torch.stack([f[0] for f in features]), torch.stack([f[1] for f in features])
        before = StackedDenoisers(models, anchors, functions).denoise(x, 50)
        again = StackedDenoisers(models, anchors, functions).denoise(x, 50)
        models[1].head[2].bias.add_(1.0)
        after = StackedDenoisers(models, anchors, functions).denoise(x, 50)
        alone = models[1].denoise(x[1].float(), torch.full((3,), 50), features[1][0:1], features[1][1:2]).double()
    torch.testing.assert_close(again, before, atol=0, rtol=0)
    torch.testing.assert_close(after[0], before[0], atol=0, rtol=0)
    torch.testing.assert_close(after[1], alone, atol=2e-5, rtol=1e-4)
    assert (after[1] - before[1]).abs().min() > 0.5
