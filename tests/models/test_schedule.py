"""The noise schedule: forward process, DDPM and DDIM steps, serialisation."""

from __future__ import annotations

import pytest
import torch

from cpmlang.errors import CpmError
from cpmlang.models.schedule import NoiseSchedule, ScheduleConfig


@pytest.fixture
def schedule() -> NoiseSchedule:
    return NoiseSchedule()  # the paper's: T = 200, linear 1e-4..0.02


def test_paper_schedule_values(schedule):
    assert schedule.num_steps == 200
    assert schedule.betas.shape == (200,)
    assert schedule.betas[0].item() == pytest.approx(1e-4)
    assert schedule.betas[-1].item() == pytest.approx(0.02)
    assert torch.allclose(schedule.alphas, 1 - schedule.betas)
    assert torch.all(schedule.alpha_bars[1:] < schedule.alpha_bars[:-1])
    assert torch.allclose(schedule.alpha_bars, torch.cumprod(schedule.alphas, 0))
    assert schedule.alpha_bars_prev[0] == 1
    assert torch.all(schedule.posterior_variance <= schedule.betas)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_add_noise_then_predict_x0_recovers_x0(schedule, dtype):
    x0 = torch.randn(16, 2, 6, dtype=dtype)
    noise = torch.randn_like(x0)
    t = torch.randint(0, 200, (16,))
    x_t = schedule.add_noise(x0, noise, t)
    assert x_t.dtype == dtype
    tol = 1e-4 if dtype == torch.float32 else 1e-10
    assert torch.allclose(schedule.predict_x0(x_t, noise, t), x0, atol=tol * 100, rtol=tol)


def test_int_and_tensor_timesteps_agree(schedule):
    x0, noise = torch.randn(4, 2, 6), torch.randn(4, 2, 6)
    a = schedule.add_noise(x0, noise, 57)
    b = schedule.add_noise(x0, noise, torch.full((4,), 57))
    assert torch.allclose(a, b)


def test_timestep_out_of_range(schedule):
    with pytest.raises(ValueError):
        schedule.add_noise(torch.zeros(1, 2, 6), torch.zeros(1, 2, 6), 200)


def test_ddpm_step_mean_is_the_posterior_mean(schedule):
    x0, noise = torch.randn(8, 2, 6, dtype=torch.float64), torch.randn(8, 2, 6, dtype=torch.float64)
    t = torch.randint(1, 200, (8,))
    x_t = schedule.add_noise(x0, noise, t)
    out = schedule.ddpm_step(x_t, noise, t, noise=torch.zeros_like(x0))
    ab, ab_prev = schedule.alpha_bars[t][:, None, None], schedule.alpha_bars_prev[t][:, None, None]
    beta, alpha = schedule.betas[t][:, None, None], schedule.alphas[t][:, None, None]
    mean = ab_prev.sqrt() * beta / (1 - ab) * x0 + alpha.sqrt() * (1 - ab_prev) / (1 - ab) * x_t
    assert torch.allclose(out, mean, atol=1e-10)


def test_ddpm_last_step_with_true_noise_returns_x0(schedule):
    x0, noise = torch.randn(8, 2, 6, dtype=torch.float64), torch.randn(8, 2, 6, dtype=torch.float64)
    x_t = schedule.add_noise(x0, noise, 0)
    assert torch.allclose(schedule.ddpm_step(x_t, noise, 0, noise=torch.randn_like(x0)), x0, atol=1e-10)


@pytest.mark.parametrize("variance", ["posterior", "beta"])
def test_ddpm_step_noise_scale(variance):
    schedule = NoiseSchedule(variance=variance)
    x = torch.zeros(1, 2, 6)
    z = torch.ones(1, 2, 6)
    t = 100
    expected = schedule.posterior_variance[t] if variance == "posterior" else schedule.betas[t]
    step = schedule.ddpm_step(x, torch.zeros_like(x), t, noise=z) - schedule.ddpm_step(x, torch.zeros_like(x), t, noise=0 * z)
    assert torch.allclose(step, torch.full_like(x, expected.sqrt().item()))


def test_ddim_with_true_noise_is_exact(schedule):
    x0, noise = torch.randn(8, 2, 6, dtype=torch.float64), torch.randn(8, 2, 6, dtype=torch.float64)
    t, t_prev = 150, 90
    x_t = schedule.add_noise(x0, noise, t)
    out = schedule.ddim_step(x_t, noise, t, t_prev)
    assert torch.allclose(out, schedule.add_noise(x0, noise, t_prev), atol=1e-10)
    assert torch.allclose(schedule.ddim_step(x_t, noise, t, -1), x0, atol=1e-10)


def test_ddim_eta_one_single_step_equals_ddpm(schedule):
    # With t_prev = t - 1, DDIM's eta = 1 variance is the DDPM posterior variance, and the two
    # updates coincide (Song et al. 2021, sec. 4.1).
    x_t, eps, z = (torch.randn(4, 2, 6, dtype=torch.float64) for _ in range(3))
    for t in (199, 120, 7, 1):
        ddim = schedule.ddim_step(x_t, eps, t, t - 1, eta=1.0, noise=z)
        ddpm = schedule.ddpm_step(x_t, eps, t, noise=z)
        assert torch.allclose(ddim, ddpm, atol=1e-9)


def test_ddim_timesteps(schedule):
    assert schedule.ddim_timesteps(200) == list(range(199, -1, -1))
    steps = schedule.ddim_timesteps(10)
    assert len(steps) == 10 and steps[0] == 199 and steps[-1] == 0
    assert all(a > b for a, b in zip(steps, steps[1:]))
    assert schedule.ddim_timesteps(1) == [199]
    with pytest.raises(ValueError):
        schedule.ddim_timesteps(0)


def test_steps_are_differentiable(schedule):
    x_t = torch.randn(2, 2, 6, requires_grad=True)
    eps = torch.randn(2, 2, 6)
    (schedule.ddpm_step(x_t, eps, 50, noise=torch.zeros(2, 2, 6)).sum() + schedule.ddim_step(x_t, eps, 50, 10).sum()).backward()
    assert torch.isfinite(x_t.grad).all() and x_t.grad.abs().sum() > 0


def test_config_round_trip_and_errors():
    schedule = NoiseSchedule(ScheduleConfig(num_steps=50, beta_schedule="cosine", variance="beta"))
    again = NoiseSchedule.from_config(schedule.to_config())
    assert again.config == schedule.config
    assert torch.equal(again.betas, schedule.betas)
    with pytest.raises(CpmError, match="unknown key 'num_step'"):
        NoiseSchedule.from_config({"num_step": 10})
    with pytest.raises(CpmError, match="variance"):
        ScheduleConfig(variance="large")
    with pytest.raises(CpmError, match="beta_start"):
        ScheduleConfig(beta_start=0.5, beta_end=0.1)
