"""The composed sampler: single-constraint equality, weight 0, determinism, the Jacobian pull-back."""

import pytest
import torch
from sampler_testkit import _primitive, _term

from cpmlang.compose.frames import part_to_world
from cpmlang.compose.sampler import ComposedSampler, ConstraintTerm
from cpmlang.geometry import se3_exp


@pytest.fixture(scope="module")
def primitives():
    return _primitive(0, "align"), _primitive(1, "tilt")


def _sample_alone(term: ConstraintTerm, num: int, seed: int, timesteps) -> torch.Tensor:
    """A plain DDIM loop on one primitive in its own part frames (no composition code)."""
    p = term.primitive
    generator = torch.Generator().manual_seed(seed)
    z = torch.randn(num, 2, 6, generator=generator, dtype=torch.float64)
    with torch.no_grad():
        anchor = p.denoiser.encode_points(term.anchor_points[None]).expand(num, -1)
        function = p.denoiser.encode_points(term.function_points[None]).expand(num, -1)
        for i, t in enumerate(timesteps):
            eps = p.denoiser.denoise(z.float(), torch.full((num,), t, dtype=torch.long), anchor, function).double()
            z = p.schedule.ddim_step(z, eps, t, timesteps[i + 1] if i + 1 < len(timesteps) else -1)
        pose = se3_exp(p.normalizer.denormalize(z))
    return part_to_world(pose, term.anchor_centroid, term.function_centroid)


def test_single_constraint_equals_primitive_alone(primitives):
    term = _term(primitives[0], seed=3)
    composed = ComposedSampler([term]).sample(4, seed=7, sampler="ddim", steps=8)
    alone = _sample_alone(term, 4, 7, primitives[0].schedule.ddim_timesteps(8))
    torch.testing.assert_close(composed, alone, atol=1e-9, rtol=0)


def test_weight_zero_removes_a_constraint(primitives):
    a, b = _term(primitives[0], seed=3), _term(primitives[1], seed=4, weight=0.0)
    with_zero = ComposedSampler([a, b]).sample(3, seed=1, steps=6)
    without = ComposedSampler([a]).sample(3, seed=1, steps=6)
    torch.testing.assert_close(with_zero, without, atol=0, rtol=0)
    # and a non-zero weight does change the samples
    b.weight = 1.0
    assert not torch.allclose(ComposedSampler([a, b]).sample(3, seed=1, steps=6), without)


@pytest.mark.parametrize("sampler,steps", [("ddim", 5), ("ddpm", None)])
def test_same_seed_same_samples(primitives, sampler, steps):
    terms = [_term(primitives[0], seed=3), _term(primitives[1], seed=4)]
    first = ComposedSampler(terms).sample(3, seed=5, sampler=sampler, steps=steps)
    again = ComposedSampler(terms).sample(3, seed=5, sampler=sampler, steps=steps)
    other = ComposedSampler(terms).sample(3, seed=6, sampler=sampler, steps=steps)
    torch.testing.assert_close(first, again, atol=0, rtol=0)
    assert not torch.allclose(first, other)
    rotations = first[..., :3, :3]
    identity = torch.eye(3, dtype=torch.float64).expand_as(rotations)
    torch.testing.assert_close(rotations @ rotations.transpose(-1, -2), identity, atol=1e-9, rtol=0)


def test_noise_is_pulled_back_with_the_transposed_jacobian(primitives):
    """eps(u) = sum_j w_j J_j(u)^T eps_j, J_j the Jacobian of u -> z_j, checked by finite differences."""
    a, b = _term(primitives[0], seed=3), _term(primitives[1], seed=4, weight=0.7)
    sampler = ComposedSampler([a, b])
    sampler._prepare()
    u = 0.5 * torch.randn(1, 2, 6, dtype=torch.float64)
    noise, predictions = sampler.composed_noise(u, t=50)
    step = 1e-6
    jacobian = torch.zeros(12, 12, dtype=torch.float64)
    for k in range(12):
        delta = torch.zeros(12, dtype=torch.float64)
        delta[k] = step
        plus = sampler._constraint_inputs(u + delta.reshape(1, 2, 6))[1]
        minus = sampler._constraint_inputs(u - delta.reshape(1, 2, 6))[1]
        jacobian[:, k] = ((plus - minus) / (2 * step)).reshape(12)
    expected = predictions[0].reshape(12) + 0.7 * jacobian.T @ predictions[1].reshape(12)
    torch.testing.assert_close(noise.reshape(12), expected, atol=1e-6, rtol=1e-6)
    # the map is not the identity: raw summing would be wrong here
    assert (jacobian - torch.eye(12, dtype=torch.float64)).abs().max() > 1e-3


def test_unknown_sampler_is_a_clear_error(primitives):
    from cpmlang.errors import CpmError

    with pytest.raises(CpmError, match="unknown sampler"):
        ComposedSampler([_term(primitives[0], seed=3)]).sample(1, sampler="euler")


def _wide_sampler(primitives, weights=(1.0, 0.7, 1.3), seed=0, composition="pullback"):
    """Three constraints with centimetre-to-decimetre offsets and an identity normaliser on the
    reference, so that u reaches rotation angles past pi (the principal log re-charts there)."""
    terms = [_term(primitives[i % 2], seed=seed + i, weight=w) for i, w in enumerate(weights)]
    sampler = ComposedSampler(terms, composition=composition)
    sampler._prepare()
    return sampler


@pytest.mark.parametrize("composition", ["pullback", "ratio"])
@pytest.mark.parametrize("scale", [0.05, 1.0, 3.0, 8.0])
def test_closed_form_pull_back_equals_autograd(primitives, scale, composition):
    generator = torch.Generator().manual_seed(int(scale * 10))
    for seed in range(3):
        sampler = _wide_sampler(primitives, weights=(1.0, 0.3 + seed, 2.0 - 0.5 * seed), seed=seed, composition=composition)
        u = scale * torch.randn(6, 2, 6, generator=generator, dtype=torch.float64)
        for t in (0, 120, 199):
            closed, _ = sampler.composed_noise(u, t)
            oracle, _ = sampler.composed_noise_autograd(u, t)
            torch.testing.assert_close(closed, oracle, atol=1e-9, rtol=0)


def test_frame_change_has_unit_determinant_below_pi():
    from cpmlang.compose.frames import change_part_frame, frame_change_jacobian
    from cpmlang.geometry import se3_log

    generator = torch.Generator().manual_seed(0)
    xi = torch.randn(200, 6, generator=generator, dtype=torch.float64)
    xi[:, 3:] *= 3.0 * torch.rand(200, 1, generator=generator, dtype=torch.float64) / xi[:, 3:].norm(dim=-1, keepdim=True)
    a, f = (
        0.2 * torch.randn(3, generator=generator, dtype=torch.float64),
        0.2 * torch.randn(3, generator=generator, dtype=torch.float64),
    )
    changed = se3_log(change_part_frame(se3_exp(xi), a, f))
    jacobian = frame_change_jacobian(xi, changed, a)
    torch.testing.assert_close(torch.linalg.det(jacobian), torch.ones(200, dtype=torch.float64), atol=1e-10, rtol=0)
    # unit upper-triangular: only the translation-by-rotation block dv'/dw is not trivial
    eye = torch.eye(3, dtype=torch.float64).expand(200, 3, 3)
    torch.testing.assert_close(jacobian[:, :3, :3], eye, atol=1e-10, rtol=0)
    torch.testing.assert_close(jacobian[:, 3:, 3:], eye, atol=1e-10, rtol=0)
    torch.testing.assert_close(jacobian[:, 3:, :3], torch.zeros_like(eye), atol=1e-12, rtol=0)
    assert jacobian[:, :3, 3:].abs().max() > 0.05


def test_direct_sum_adds_the_raw_predictions(primitives):
    a, b = _term(primitives[0], seed=3), _term(primitives[1], seed=4, weight=0.7)
    pulled, summed = ComposedSampler([a, b]), ComposedSampler([a, b], composition="sum")
    for sampler in (pulled, summed):
        sampler._prepare()
    u = 0.5 * torch.randn(3, 2, 6, dtype=torch.float64)
    noise, predictions = summed.composed_noise(u, t=50)
    torch.testing.assert_close(noise, predictions[0] + 0.7 * predictions[1], atol=1e-12, rtol=0)
    assert not torch.allclose(noise, pulled.composed_noise(u, t=50)[0])
    with pytest.raises(Exception, match="unknown composition"):
        ComposedSampler([a], composition="product")


def test_ratio_composition_divides_by_one_shared_prior(primitives):
    """``ratio`` = pull-back minus each constraint's standard-normal noise, plus one prior's:
    ``sum_j w_j J_j^T (eps_j - s z_j) + s u`` with ``s = sqrt(1 - abar_t)``; one constraint is
    its primitive alone, as with the pull-back."""
    pulled = _wide_sampler(primitives, seed=5)
    ratio = _wide_sampler(primitives, seed=5, composition="ratio")
    u = 0.7 * torch.randn(4, 2, 6, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    for t in (3, 100, 199):
        s = float((1 - pulled.schedule.alpha_bars[t]).sqrt())
        # the prior part alone: the pull-back of covectors s z_j, through autograd
        u_leaf = u.clone().requires_grad_(True)
        inputs = pulled._constraint_inputs(u_leaf)
        total = sum(term.weight * (z * z.detach()).sum() for term, z in zip(pulled.terms, inputs))
        (prior_pulled,) = torch.autograd.grad(total, u_leaf)
        expected = pulled.composed_noise(u, t)[0] - s * prior_pulled + s * u
        torch.testing.assert_close(ratio.composed_noise(u, t)[0], expected, atol=1e-9, rtol=0)
    single = ComposedSampler([_term(primitives[0], seed=3)], composition="ratio")
    alone = ComposedSampler([_term(primitives[0], seed=3)])
    torch.testing.assert_close(single.sample(2, seed=1, sampler="ddim"), alone.sample(2, seed=1, sampler="ddim"), atol=0, rtol=0)


@pytest.mark.parametrize("name", ["ddpm-fast", "ddpm-clip", "ddim-eta", "ddpm", "ddim", "dpmpp-2m", "dpmpp-2m-sde"])
def test_every_named_sampler_is_deterministic_and_rigid(primitives, name):
    from cpmlang.models.sampling import SAMPLERS

    if name not in SAMPLERS:
        pytest.skip(f"{name} is not a named sampler")
    terms = [_term(primitives[0], seed=3), _term(primitives[1], seed=4)]
    first = ComposedSampler(terms).sample(2, seed=5, sampler=name, steps=6)
    again = ComposedSampler(terms).sample(2, seed=5, sampler=name, steps=6)
    torch.testing.assert_close(first, again, atol=0, rtol=0)
    rotations = first[..., :3, :3]
    torch.testing.assert_close(
        rotations @ rotations.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand_as(rotations), atol=1e-9, rtol=0
    )


@pytest.mark.slow  # over 2 s; CI runs it, `-m "not slow"` skips it
def test_naive_loop_draws_the_same_samples(primitives):
    """The paper-style loop (autograd pull-back, re-encoding, unbatched) and the fast one agree."""
    terms = [_term(primitives[0], seed=3), _term(primitives[1], seed=4, weight=0.6)]
    fast = ComposedSampler(terms).sample(3, seed=2, sampler="ddpm", steps=None)
    naive = ComposedSampler(terms).sample(3, seed=2, sampler="ddpm", steps=None, naive=True)
    torch.testing.assert_close(fast, naive, atol=1e-6, rtol=0)
