"""The DDPM noise schedule: one small object shared by training and every sampler.

Modelled on diffusers' ``DDPMScheduler`` / ``DDIMScheduler`` but stateless: every method takes
the timestep it works on, so the composed sampler can interleave several primitives (and sum
their noise predictions) without a scheduler object remembering "the current step".

Conventions:
    * Timesteps are integers ``t`` in ``[0, T - 1]`` (diffusers' convention). ``t = 0`` is the
      least noisy step; ``alpha_bars[t] = prod_{s <= t} (1 - betas[s])``.
    * ``t`` may be a Python int (the same step for the whole batch) or a long tensor (B,) giving
      one step per batch element; coefficients broadcast over the trailing dimensions of ``x``.
    * Coefficients are stored in float64 and cast to ``x``'s dtype and device at use, so the
      schedule never lowers a float64 sampler's precision.

Two notes on the paper's formulas (sec. 3.2, 3.3):
    * Its training loss writes the noised input as ``sqrt(1 - beta_t) x0 + sqrt(beta_t) eps``;
      it cites Ho et al. (2020), whose forward process (and the sampler update the paper gives)
      uses the cumulative ``alpha_bar_t``. :meth:`NoiseSchedule.add_noise` implements Ho et al.
    * Its sampler update writes ``1 / alpha_t``; Ho et al.'s (and ours) is ``1 / sqrt(alpha_t)``.

Length (~320 lines, over the project's ~300): the one noise schedule and every sampler's step rule
on it (DDPM, DDIM on respaced timesteps, DPM-Solver++ 2M); the samplers share its arrays.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import Tensor

from cpmlang.errors import CpmError

__all__ = ["NoiseSchedule", "ScheduleConfig"]

_VARIANCES = ("posterior", "beta")
_BETA_SCHEDULES = ("linear", "scaled_linear", "cosine")


@dataclass(frozen=True)
class ScheduleConfig:
    """Serialisable parameters of a :class:`NoiseSchedule` (stored in ``config.json``).

    Attributes:
        num_steps: T, the number of diffusion steps (paper: 200).
        beta_start: beta of the first step (paper: 1e-4).
        beta_end: beta of the last step (paper: 0.02).
        beta_schedule: ``"linear"`` (paper), ``"scaled_linear"`` or ``"cosine"``.
        variance: sigma_t^2 of the DDPM sampler: ``"posterior"`` (the variance of
            q(x_{t-1} | x_t, x_0), diffusers' ``fixed_small``, the default) or ``"beta"``
            (sigma_t^2 = beta_t, diffusers' ``fixed_large``). Ho et al. found both equally good
            on images; ``posterior`` is the right one when the data distribution is narrow
            (a pose distribution given two part clouds is), and it adds no noise at t = 0.
    """

    num_steps: int = 200
    beta_start: float = 1e-4
    beta_end: float = 0.02
    beta_schedule: str = "linear"
    variance: str = "posterior"

    def __post_init__(self) -> None:
        if self.num_steps < 1:
            raise CpmError(f"schedule: num_steps must be at least 1, got {self.num_steps}")
        if self.beta_schedule not in _BETA_SCHEDULES:
            raise CpmError(f"schedule: unknown beta_schedule {self.beta_schedule!r}; known: {', '.join(_BETA_SCHEDULES)}")
        if self.variance not in _VARIANCES:
            raise CpmError(f"schedule: unknown variance {self.variance!r}; known: {', '.join(_VARIANCES)}")
        if not 0 < self.beta_start <= self.beta_end < 1:
            raise CpmError(f"schedule: need 0 < beta_start <= beta_end < 1, got {self.beta_start}, {self.beta_end}")


class NoiseSchedule:
    """Betas, alphas and cumulative alphas of a DDPM, with the forward and reverse steps.

    Attributes:
        config: the :class:`ScheduleConfig` it was built from.
        num_steps: T.
        betas, alphas, alpha_bars, alpha_bars_prev, posterior_variance: float64 tensors (T,).
            ``alpha_bars_prev[t] = alpha_bars[t - 1]`` with ``alpha_bars_prev[0] = 1``.
    """

    def __init__(self, config: ScheduleConfig | None = None, **overrides) -> None:
        config = config or ScheduleConfig()
        if overrides:
            config = ScheduleConfig(**{**asdict(config), **overrides})
        self.config = config
        self.num_steps = config.num_steps
        self.betas = _make_betas(config)
        self.alphas = 1.0 - self.betas
        self.alpha_bars = torch.cumprod(self.alphas, dim=0)
        self.alpha_bars_prev = torch.cat([torch.ones(1, dtype=torch.float64), self.alpha_bars[:-1]])
        self.posterior_variance = self.betas * (1 - self.alpha_bars_prev) / (1 - self.alpha_bars)

    # -- serialisation -----------------------------------------------------------------------

    def to_config(self) -> dict:
        """The JSON-serialisable parameters (``NoiseSchedule.from_config`` inverts this)."""
        return {"class_name": type(self).__name__, **asdict(self.config)}

    @classmethod
    def from_config(cls, data: dict) -> NoiseSchedule:
        """Build from :meth:`to_config`'s output; unknown keys raise :class:`CpmError`."""
        data = {k: v for k, v in data.items() if k != "class_name"}
        known = set(ScheduleConfig.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise CpmError(f"schedule: unknown key {unknown[0]!r}; known keys: {', '.join(sorted(known))}")
        return cls(ScheduleConfig(**data))

    def __repr__(self) -> str:
        c = self.config
        return f"NoiseSchedule(T={c.num_steps}, {c.beta_schedule} {c.beta_start:g}..{c.beta_end:g}, variance={c.variance})"

    # -- helpers -----------------------------------------------------------------------------

    def _at(self, values: Tensor, t: int | Tensor, x: Tensor) -> Tensor:
        """``values[t]`` cast to ``x`` and shaped to broadcast against ``x`` (B, ...)."""
        if isinstance(t, Tensor) and t.ndim > 0:
            out = values[t.to(device=values.device, dtype=torch.long)]
            return out.to(device=x.device, dtype=x.dtype).reshape(-1, *([1] * (x.ndim - 1)))
        return values[int(t)].to(device=x.device, dtype=x.dtype)

    def _check_t(self, t: int | Tensor) -> None:
        lo, hi = (int(t.min()), int(t.max())) if isinstance(t, Tensor) and t.numel() else (int(t), int(t))
        if lo < 0 or hi >= self.num_steps:
            raise ValueError(f"timestep out of range [0, {self.num_steps - 1}]: {lo}..{hi}")

    def sample_timesteps(self, batch_size: int, generator: torch.Generator | None = None, device=None) -> Tensor:
        """Uniform training timesteps, a long tensor (batch_size,) in [0, T - 1]."""
        return torch.randint(0, self.num_steps, (batch_size,), generator=generator, device=device)

    # -- forward process ---------------------------------------------------------------------

    def add_noise(self, x0: Tensor, noise: Tensor, t: int | Tensor) -> Tensor:
        """Sample q(x_t | x_0): ``sqrt(alpha_bar_t) x0 + sqrt(1 - alpha_bar_t) noise``.

        Args:
            x0: clean samples (B, ...).
            noise: standard normal noise, same shape.
            t: int or long tensor (B,).

        Returns:
            x_t, same shape and dtype as ``x0``.
        """
        self._check_t(t)
        ab = self._at(self.alpha_bars, t, x0)
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def predict_x0(self, x_t: Tensor, eps: Tensor, t: int | Tensor) -> Tensor:
        """Invert :meth:`add_noise` given the noise: ``(x_t - sqrt(1 - ab_t) eps) / sqrt(ab_t)``."""
        self._check_t(t)
        ab = self._at(self.alpha_bars, t, x_t)
        return (x_t - (1 - ab).sqrt() * eps) / ab.sqrt()

    # -- DDPM reverse step -------------------------------------------------------------------

    def sigma(self, t: int | Tensor, like: Tensor) -> Tensor:
        """The DDPM sampler's standard deviation sigma_t (see ``ScheduleConfig.variance``)."""
        var = self.posterior_variance if self.config.variance == "posterior" else self.betas
        return self._at(var, t, like).sqrt()

    def ddpm_step(self, x_t: Tensor, eps: Tensor, t: int | Tensor, noise: Tensor | None = None) -> Tensor:
        """One ancestral step x_t -> x_{t-1} (Ho et al. 2020, Algorithm 2; paper eq. in 3.3).

        ``x_{t-1} = (x_t - beta_t / sqrt(1 - alpha_bar_t) * eps) / sqrt(alpha_t) + sigma_t * noise``,
        with no noise added at t = 0. ``eps`` may be a sum of several models' predictions (the
        composed sampler).

        Args:
            x_t: current samples (B, ...).
            eps: predicted noise, same shape.
            t: int or long tensor (B,).
            noise: standard normal noise of ``x_t``'s shape; ``None`` draws it with torch's
                global generator (pass it to make sampling reproducible).

        Returns:
            x_{t-1}, same shape as ``x_t``.
        """
        self._check_t(t)
        if isinstance(t, int):  # the samplers' case: plain floats, a handful of tensor operations
            beta, alpha, ab = float(self.betas[t]), float(self.alphas[t]), float(self.alpha_bars[t])
            mean = (x_t - beta / math.sqrt(1 - ab) * eps) / math.sqrt(alpha)
            if t == 0:
                return mean
            sigma = math.sqrt(float(self.posterior_variance[t] if self.config.variance == "posterior" else self.betas[t]))
            return mean + sigma * (torch.randn_like(x_t) if noise is None else noise)
        beta = self._at(self.betas, t, x_t)
        alpha = self._at(self.alphas, t, x_t)
        ab = self._at(self.alpha_bars, t, x_t)
        mean = (x_t - beta / (1 - ab).sqrt() * eps) / alpha.sqrt()
        if noise is None:
            noise = torch.randn_like(x_t)
        sigma = self.sigma(t, x_t)
        # t = 0 is the last step: return the mean (sigma is 0 there for "posterior" anyway).
        nonzero = (torch.as_tensor(t, device=x_t.device) > 0).to(x_t.dtype)
        if nonzero.ndim:
            nonzero = nonzero.reshape(-1, *([1] * (x_t.ndim - 1)))
        return mean + nonzero * sigma * noise

    # -- DDIM --------------------------------------------------------------------------------

    def ddim_timesteps(self, num_steps: int) -> list[int]:
        """Descending timesteps for a DDIM sampler of ``num_steps`` steps.

        Evenly spaced over [0, T - 1] and always including T - 1 (start from pure noise) and 0
        (finish at the data), so ``num_steps == T`` gives every step. Pair each element with the
        next one as ``t_prev`` and the last one with ``-1`` (see :meth:`ddim_step`).
        """
        if not 1 <= num_steps <= self.num_steps:
            raise ValueError(f"num_steps must be in [1, {self.num_steps}], got {num_steps}")
        if num_steps == 1:
            return [self.num_steps - 1]
        step = (self.num_steps - 1) / (num_steps - 1)
        return [int(round(i * step)) for i in range(num_steps - 1, -1, -1)]

    def ddim_step(
        self,
        x_t: Tensor,
        eps: Tensor,
        t: int,
        t_prev: int,
        eta: float = 0.0,
        noise: Tensor | None = None,
    ) -> Tensor:
        """One DDIM step x_t -> x_{t_prev} (Song et al. 2021, eq. 12).

        Args:
            x_t: current samples (B, ...).
            eps: predicted noise, same shape.
            t: the current timestep.
            t_prev: the next (smaller) timestep, or -1 for the final step to the data
                (alpha_bar = 1).
            eta: 0 is deterministic DDIM; 1 matches the DDPM posterior variance when
                ``t_prev == t - 1``.
            noise: standard normal noise for ``eta > 0``; ``None`` draws it.

        Returns:
            x_{t_prev}, same shape as ``x_t``.
        """
        self._check_t(t)
        if not -1 <= t_prev < t:
            raise ValueError(f"need -1 <= t_prev < t, got t={t}, t_prev={t_prev}")
        # The coefficients are plain floats: t is one step for the whole batch.
        ab = float(self.alpha_bars[t])
        ab_prev = float(self.alpha_bars[t_prev]) if t_prev >= 0 else 1.0
        x0 = (x_t - math.sqrt(1 - ab) * eps) / math.sqrt(ab)
        var = eta**2 * (1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)
        out = math.sqrt(ab_prev) * x0 + math.sqrt(max(1 - ab_prev - var, 0.0)) * eps
        if eta > 0:
            if noise is None:
                noise = torch.randn_like(x_t)
            out = out + math.sqrt(var) * noise
        return out

    # -- DPM-Solver++ ------------------------------------------------------------------------

    def _log_snr(self, t: int) -> float:
        """lambda_t = log(alpha_t / sigma_t) with alpha_t^2 = alpha_bar_t (half the log-SNR)."""
        ab = float(self.alpha_bars[t])
        return 0.5 * math.log(ab / (1.0 - ab))

    def dpmpp_2m_step(
        self,
        x_t: Tensor,
        x0: Tensor,
        t: int,
        t_prev: int,
        previous: tuple[int, Tensor] | None = None,
        noise: Tensor | None = None,
    ) -> Tensor:
        """One DPM-Solver++(2M) step x_t -> x_{t_prev} (Lu et al. 2022, algorithm 2, midpoint).

        Args:
            x_t: current samples (B, ...).
            x0: the data prediction at ``t`` (:meth:`predict_x0`).
            t, t_prev: the current timestep and the next one (-1: the data; the step returns
                ``x0`` there, first order as diffusers' ``lower_order_final``).
            previous: ``(t_last, x0_last)`` of the step before, for the second-order term;
                ``None`` at the first step (first order).
            noise: standard normal noise for the SDE variant (SDE-DPM-Solver++(2M)); ``None``
                gives the ODE variant.
        """
        self._check_t(t)
        if not -1 <= t_prev < t:
            raise ValueError(f"need -1 <= t_prev < t, got t={t}, t_prev={t_prev}")
        if t_prev < 0:
            return x0
        ab_s = float(self.alpha_bars[t_prev])
        alpha_s, sigma_s = math.sqrt(ab_s), math.sqrt(1.0 - ab_s)
        sigma_t = math.sqrt(1.0 - float(self.alpha_bars[t]))
        h = self._log_snr(t_prev) - self._log_snr(t)
        data = x0
        if previous is not None:
            t_last, x0_last = previous
            ratio = (self._log_snr(t) - self._log_snr(t_last)) / h
            data = x0 + (x0 - x0_last) / (2 * ratio)
        if noise is None:
            return (sigma_s / sigma_t) * x_t - alpha_s * math.expm1(-h) * data
        decay = math.exp(-h)
        return (
            (sigma_s / sigma_t) * decay * x_t
            - alpha_s * math.expm1(-2 * h) * data
            + sigma_s * math.sqrt(-math.expm1(-2 * h)) * noise
        )


def _make_betas(config: ScheduleConfig) -> Tensor:
    T = config.num_steps
    if config.beta_schedule == "linear":
        return torch.linspace(config.beta_start, config.beta_end, T, dtype=torch.float64)
    if config.beta_schedule == "scaled_linear":
        return torch.linspace(config.beta_start**0.5, config.beta_end**0.5, T, dtype=torch.float64) ** 2
    # Nichol & Dhariwal (2021) cosine schedule, betas clipped at 0.999.
    s = 0.008
    steps = torch.arange(T + 1, dtype=torch.float64) / T
    f = torch.cos((steps + s) / (1 + s) * math.pi / 2) ** 2
    return (1 - f[1:] / f[:-1]).clamp(max=0.999)
