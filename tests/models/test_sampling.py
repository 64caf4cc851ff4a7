"""The reverse-diffusion loop and its samplers: exact on a point mass, right on a Gaussian."""

import math

import pytest
import torch

from cpmlang.errors import CpmError
from cpmlang.models.sampling import SAMPLERS, SamplerSpec, get_sampler, reverse_diffusion
from cpmlang.models.schedule import NoiseSchedule

VARIANTS = [*SAMPLERS, "ddpm-25", "ddim-eta-20"]


def _spec(name: str) -> SamplerSpec:
    if name == "ddpm-25":
        return get_sampler("ddpm", 25)
    if name == "ddim-eta-20":
        return SamplerSpec("ddim-eta-20", "ddim", 20, eta=0.5)
    return get_sampler(name)


@pytest.fixture(scope="module")
def schedule():
    return NoiseSchedule()


@pytest.mark.parametrize("name", VARIANTS)
def test_point_mass_oracle_lands_on_the_target(schedule, name):
    """With the exact noise of a point mass at x*, every sampler ends on x*."""
    target = torch.tensor([[1.0, -2.0, 0.5]], dtype=torch.float64)

    def oracle(x, t):
        ab = schedule.alpha_bars[t]
        return (x - ab.sqrt() * target) / (1 - ab).sqrt()

    out = reverse_diffusion(schedule, oracle, (4, 1, 3), seed=0, sampler=_spec(name))
    torch.testing.assert_close(out, target.expand(4, 1, 3), atol=1e-6, rtol=0)


@pytest.mark.parametrize(
    "spec",
    [
        SamplerSpec("ddpm", "ddpm"),
        SamplerSpec("ddim", "ddim", 200),
        SamplerSpec("ddim-eta", "ddim", 200, eta=0.5),
        SamplerSpec("dpmpp-2m", "dpmpp-2m", 200),
        SamplerSpec("dpmpp-2m-sde", "dpmpp-2m-sde", 200),
        SamplerSpec("corrected", "ddpm", 100, corrector_steps=4, corrector_size=0.5),
    ],
    ids=lambda spec: spec.name,
)
def test_gaussian_oracle_samples_the_gaussian(spec):
    """With the exact noise of N(mu, s^2) data and many steps, every update rule samples
    mean mu and deviation s (with few steps they err: results/sampler.md measures by how much).

    The schedule here ends near pure noise (alpha_bar_T ~ 0.007); the shipped one (the paper's,
    alpha_bar_T ~ 0.13) does not, and a deterministic sampler keeps that prior mismatch.
    """
    schedule = NoiseSchedule(beta_end=0.05)
    mu, s = 0.7, 0.3

    def oracle(x, t):
        ab = float(schedule.alpha_bars[t])
        # x_t ~ N(sqrt(ab) mu, ab s^2 + 1 - ab); eps = -sqrt(1 - ab) grad log p_t
        return math.sqrt(1 - ab) * (x - math.sqrt(ab) * mu) / (ab * s * s + 1 - ab)

    out = reverse_diffusion(schedule, oracle, (6000, 1, 1), seed=1, sampler=spec).flatten()
    assert abs(out.mean().item() - mu) < 0.02
    assert abs(out.std().item() - s) < 0.015


def test_respaced_ddpm_at_every_step_is_the_ddpm_posterior(schedule):
    """DDIM with eta = 1 to the next step equals the ancestral step: respacing is exact."""
    generator = torch.Generator().manual_seed(0)
    x = torch.randn(5, 2, 6, generator=generator, dtype=torch.float64)
    eps = torch.randn(5, 2, 6, generator=generator, dtype=torch.float64)
    noise = torch.randn(5, 2, 6, generator=generator, dtype=torch.float64)
    for t in (199, 120, 3, 1):
        torch.testing.assert_close(
            schedule.ddim_step(x, eps, t, t - 1, eta=1.0, noise=noise), schedule.ddpm_step(x, eps, t, noise), atol=1e-12, rtol=0
        )


@pytest.mark.parametrize("name", VARIANTS)
def test_each_sampler_is_deterministic_for_a_seed(schedule, name):
    def noise(x, t):
        return torch.tanh(x) * 0.5

    first = reverse_diffusion(schedule, noise, (3, 2, 6), seed=4, sampler=_spec(name))
    again = reverse_diffusion(schedule, noise, (3, 2, 6), seed=4, sampler=_spec(name))
    other = reverse_diffusion(schedule, noise, (3, 2, 6), seed=5, sampler=_spec(name))
    torch.testing.assert_close(first, again, atol=0, rtol=0)
    assert not torch.allclose(first, other)


def test_unknown_sampler_names_the_choices():
    with pytest.raises(
        CpmError, match="unknown sampler 'ddpn'; did you mean 'ddpm'.*expected one of ddpm-fast, ddpm, ddpm-clip, ddim-eta, ddim"
    ):
        get_sampler("ddpn")
    with pytest.raises(CpmError, match="expected one of"):
        get_sampler("euler")


def test_bad_specs_are_clear_errors(schedule):
    with pytest.raises(CpmError, match="unknown update"):
        SamplerSpec("x", "heun")
    with pytest.raises(CpmError, match="eta applies to the ddim update only"):
        SamplerSpec("x", "ddpm", eta=0.5)
    with pytest.raises(CpmError, match="201 steps asked"):
        reverse_diffusion(schedule, lambda x, t: x, (1, 1), seed=0, sampler="ddpm", steps=201)


def test_evaluations_count_correctors():
    assert get_sampler("ddpm").evaluations(200) == 200
    assert SamplerSpec("c", "ddpm", 25, corrector_steps=2, corrector_size=0.1).evaluations(200) == 25 + 2 * 24


@pytest.mark.parametrize("update,steps", [("ddpm", None), ("ddpm", 30), ("ddim", 30)])
def test_clip_bounds_every_data_prediction(schedule, update, steps):
    """A noise that points far out of the data's range: clipped samplers end inside [-c, c],
    unclipped ones far outside; every data prediction the update sees is clamped."""

    def outward(x, t):
        return -3.0 * x - 5.0  # x0 = (x + sqrt(1 - ab)(3x + 5)) / sqrt(ab): far past 2

    spec = SamplerSpec("c", update, steps, clip=2.0)
    clipped = reverse_diffusion(schedule, outward, (4, 2, 6), seed=0, sampler=spec)
    free = reverse_diffusion(schedule, outward, (4, 2, 6), seed=0, sampler=SamplerSpec("f", update, steps))
    assert clipped.abs().max() <= 2.0 + 1e-9
    assert free.abs().max() > 4.0


def test_clip_leaves_predictions_inside_the_range_unchanged(schedule):
    """The point-mass oracle's data predictions stay inside the clip: the samples are the same."""
    target = torch.tensor([[1.0, -2.0, 0.5]], dtype=torch.float64)

    def oracle(x, t):
        ab = schedule.alpha_bars[t]
        return (x - ab.sqrt() * target) / (1 - ab).sqrt()

    for update, steps in (("ddpm", None), ("ddpm", 40), ("ddim", 20)):
        free = reverse_diffusion(schedule, oracle, (3, 1, 3), seed=2, sampler=SamplerSpec("f", update, steps))
        clipped = reverse_diffusion(schedule, oracle, (3, 1, 3), seed=2, sampler=SamplerSpec("c", update, steps, clip=4.0))
        torch.testing.assert_close(clipped, free, atol=1e-9, rtol=0)


def test_clip_must_be_positive():
    with pytest.raises(CpmError, match="clip must be positive"):
        SamplerSpec("x", "ddpm", clip=0.0)
    assert "clip" not in SamplerSpec("x", "ddpm").to_dict()
    assert SamplerSpec("x", "ddpm", clip=4.0).to_dict()["clip"] == 4.0


def test_tail_ends_with_the_schedules_own_steps(schedule):
    seen = []

    def record(x, t):
        seen.append(t)
        return torch.zeros_like(x)

    spec = SamplerSpec("t", "ddpm", 36, tail=8)
    reverse_diffusion(schedule, record, (1, 1), seed=0, sampler=spec)
    assert len(seen) == 36 == spec.evaluations(200)
    assert seen[0] == 199 and seen[-8:] == list(range(7, -1, -1)) and seen[-9] == 8
    assert seen == sorted(set(seen), reverse=True)
    with pytest.raises(CpmError, match="tail must be at least 0 and below steps"):
        SamplerSpec("t", "ddpm", 10, tail=10)
