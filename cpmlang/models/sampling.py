"""Reverse diffusion: the one sampling loop of every diffusion model in the project.

A sampler is a :class:`SamplerSpec`: an update rule, a number of steps and, optionally,
Langevin corrector steps. The loop, :func:`reverse_diffusion`, asks a ``predict_noise(x, t)``
callable for the noise at each step; the composed sampler passes its weighted, pulled-back
sum of primitives (:mod:`cpmlang.compose.sampler`), a single model passes itself. Every rule
is stateless in the sense diffusers' schedulers are not: the loop holds the little history a
multistep rule needs (the previous x0 prediction), so any sum of noise predictions can drive it.

Update rules (``x`` in a model's normalised coordinates, ``ab_t`` the cumulative alpha):

* ``ddpm``: ancestral sampling (Ho et al. 2020; the paper's update). With all of the
  schedule's steps it is :meth:`NoiseSchedule.ddpm_step`; with fewer it is the respaced
  chain of Nichol & Dhariwal (2021), whose posterior is DDIM's step with ``eta = 1``.
* ``ddim``: Song et al. (2021), deterministic at ``eta = 0``, stochastic for ``eta > 0``.
* ``dpmpp-2m`` and ``dpmpp-2m-sde``: DPM-Solver++(2M) of Lu et al. (2022), the ODE and the
  SDE variant (as diffusers' ``DPMSolverMultistepScheduler`` with ``algorithm_type``
  ``dpmsolver++``/``sde-dpmsolver++``, midpoint, first order at the last step).
* Correctors: after the step to a level ``s >= 0``, ``corrector_steps`` steps of the
  unadjusted Langevin algorithm at that level, ``x <- x + h grad log p_s(x) + sqrt(2 h) z``
  with ``grad log p_s = -eps / sigma_s`` and ``h = corrector_size * sigma_s^2``
  (Du et al. 2023, "Reduce, Reuse, Recycle": summed noise predictions are only approximately
  the composed score, and MCMC at each level corrects the samples towards the product).

Clipping (``SamplerSpec.clip``): every step's data prediction ``x0`` is clamped to
``[-clip, clip]`` in the models' normalised coordinates and the noise recomputed from it, so the
update never moves towards poses far outside the data (diffusers' ``clip_sample``). It matters
for composed skills: at high noise the primitives of the non-reference constraints see their
inputs scaled by the map between part frames (several times their training spread), their
pulled-back noise is large and the unclipped data prediction lands tens of standard deviations
out; a few-step update then jumps there. The data of the shipped primitives lie within about
+-3 in these coordinates.

Timesteps: ``steps`` spaced over ``[0, T - 1]`` including both ends, evenly by default
(:func:`spaced_timesteps`, :meth:`NoiseSchedule.ddim_timesteps`), the last one followed by the
data (``t = -1``).

Which sampler to use when is measured in ``results/sampler.md`` and written in the README
("Choosing a sampler"): on composed skills the DPM-Solver++ rules and deterministic DDIM with
few steps lose much of the composition's quality; the default, ``ddpm-fast`` (respaced DDPM,
30 steps, spacing 1.5, clip 3), matched DDPM-200 on validation at under a fifth of its time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

from cpmlang.errors import CpmError, did_you_mean

if TYPE_CHECKING:  # the CLI lists the samplers without importing torch
    from torch import Tensor

__all__ = ["SAMPLERS", "UPDATES", "SamplerSpec", "get_sampler", "reverse_diffusion", "spaced_timesteps"]

UPDATES = ("ddpm", "ddim", "dpmpp-2m", "dpmpp-2m-sde")


@dataclass(frozen=True)
class SamplerSpec:
    """One way to run the reverse diffusion.

    Attributes:
        name: a label (the preset's name in :data:`SAMPLERS`).
        update: one of :data:`UPDATES`.
        steps: denoising steps; ``None`` means all of the schedule's.
        eta: DDIM's noise scale (``update == "ddim"`` only).
        corrector_steps: Langevin steps after each predictor step (0: none).
        corrector_size: ``h / sigma_s^2`` of those steps.
        spacing: the timesteps are ``(T - 1) x^spacing`` for ``x`` evenly spaced in [0, 1]:
            1 is even, 2 (DDIM's "quadratic") spends more steps at low noise, below 1 more
            at high noise.
        oversample: draw ``oversample`` times the samples asked for and keep the best ranked
            (:func:`cpmlang.compose.pipeline.run_skill`); 1 draws exactly what is asked.
        tail: the last ``tail`` steps are the schedule's own (t = tail - 1, ..., 0), the others
            spaced over ``[tail, T - 1]``: a few-step sampler that ends like the full chain.
        clip: if set, every step's data prediction ``x0`` is clamped to ``[-clip, clip]`` in
            the models' normalised coordinates (where the data has unit spread) and the noise
            is recomputed from it (diffusers' ``clip_sample``); ``None`` leaves it free.
        description: one line for ``--help`` and the README.
    """

    name: str
    update: str
    steps: int | None = None
    eta: float = 0.0
    corrector_steps: int = 0
    corrector_size: float = 0.0
    spacing: float = 1.0
    oversample: int = 1
    tail: int = 0
    clip: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if self.update not in UPDATES:
            raise CpmError(f"sampler '{self.name}': unknown update '{self.update}'; expected one of {', '.join(UPDATES)}")
        if self.steps is not None and self.steps < 1:
            raise CpmError(f"sampler '{self.name}': steps must be at least 1, got {self.steps}")
        if self.eta < 0 or self.corrector_steps < 0 or self.corrector_size < 0:
            raise CpmError(f"sampler '{self.name}': eta, corrector_steps and corrector_size must be at least 0")
        if self.oversample < 1:
            raise CpmError(f"sampler '{self.name}': oversample must be at least 1, got {self.oversample}")
        if self.spacing <= 0:
            raise CpmError(f"sampler '{self.name}': spacing must be positive, got {self.spacing}")
        if self.tail < 0 or (self.steps is not None and self.tail >= self.steps):
            raise CpmError(f"sampler '{self.name}': tail must be at least 0 and below steps, got {self.tail}")
        if self.clip is not None and self.clip <= 0:
            raise CpmError(f"sampler '{self.name}': clip must be positive, got {self.clip}")
        if self.eta and self.update != "ddim":
            raise CpmError(f"sampler '{self.name}': eta applies to the ddim update only")

    def with_steps(self, steps: int | None) -> SamplerSpec:
        """The same sampler with another step count (``None`` keeps this one's).

        Raises:
            CpmError: ``steps`` below 1.
        """
        if steps is not None and steps < 1:
            raise CpmError(f"sampler '{self.name}': steps must be at least 1, got {steps}")
        return self if steps is None else replace(self, steps=steps)

    def evaluations(self, num_steps: int) -> int:
        """Noise predictions one run makes with a schedule of ``num_steps`` steps."""
        steps = self.steps or num_steps
        return steps + self.corrector_steps * (steps - 1)

    def to_dict(self) -> dict:
        """The fields that define the sampler; those added after the first results were
        recorded (:data:`_ADDED_LATER`) are left out at their defaults, so a sampler that does
        not use them keeps the keys (and the timing-cache key) it always had."""
        return {k: v for k, v in asdict(self).items() if k != "description" and not (k in _ADDED_LATER and v == _ADDED_LATER[k])}


_ADDED_LATER = {"oversample": 1, "tail": 0, "clip": None}


# The named samplers of `cpmlang run --sampler`. The default was chosen on validation
# demonstrations by a rule fixed before the timing pass (results/sampler-val.md): the best mean
# score over both tasks among the samplers measured at no more than one fifth of DDPM-200's
# time per run; results/sampler.md reports it on the test cases.
SAMPLERS: dict[str, SamplerSpec] = {
    spec.name: spec
    for spec in (
        SamplerSpec(
            "ddpm-fast",
            "ddpm",
            30,
            spacing=1.5,
            clip=3.0,
            description="respaced DDPM, 30 steps, finer at low noise, data predictions clipped at 3 (the default: "
            "as good as ddpm on validation at under a fifth of its time)",
        ),
        SamplerSpec("ddpm", "ddpm", None, description="the paper's ancestral DDPM, all 200 steps (fewer with --steps: respaced)"),
        SamplerSpec(
            "ddpm-clip",
            "ddpm",
            None,
            clip=3.0,
            description="the paper's DDPM, 200 steps, data predictions clipped at 3 (the best samples, ddpm's time)",
        ),
        SamplerSpec("ddim-eta", "ddim", 35, eta=0.5, description="DDIM with eta = 0.5, 35 steps (the default before ddpm-fast)"),
        SamplerSpec("ddim", "ddim", 20, description="deterministic DDIM, 20 steps (fastest; worst on composed skills)"),
        SamplerSpec("dpmpp-2m", "dpmpp-2m", 20, description="DPM-Solver++(2M), 20 steps (poor on composed skills)"),
        SamplerSpec("dpmpp-2m-sde", "dpmpp-2m-sde", 20, description="SDE-DPM-Solver++(2M), 20 steps (poor on composed skills)"),
    )
}

DEFAULT_SAMPLER = "ddpm-fast"


def get_sampler(sampler: str | SamplerSpec, steps: int | None = None) -> SamplerSpec:
    """The named sampler (or the given spec), with ``steps`` replacing its step count if given.

    Raises:
        CpmError: for an unknown name, listing the known ones.
    """
    if isinstance(sampler, SamplerSpec):
        return sampler.with_steps(steps)
    if sampler not in SAMPLERS:
        hint = did_you_mean(sampler, SAMPLERS)
        close = f"{hint} " if hint.startswith("did you mean") else ""
        raise CpmError(f"unknown sampler '{sampler}'; {close}expected one of {', '.join(SAMPLERS)}")
    return SAMPLERS[sampler].with_steps(steps)


def spaced_timesteps(num_train_steps: int, count: int, spacing: float = 1.0, tail: int = 0) -> list[int]:
    """``count`` descending timesteps from ``T - 1`` to 0, at ``(T - 1) x^spacing``.

    ``spacing == 1`` is :meth:`NoiseSchedule.ddim_timesteps`. Rounded values that would
    repeat are pushed up by one, so the steps stay distinct. With ``tail`` the last ``tail``
    steps are ``tail - 1, ..., 0`` and the others are spaced over ``[tail, T - 1]``.
    """
    if tail:
        head = spaced_timesteps(num_train_steps - tail, count - tail, spacing)
        return [tail + t for t in head] + list(range(tail - 1, -1, -1))
    if not 1 <= count <= num_train_steps:
        raise ValueError(f"count must be in [1, {num_train_steps}], got {count}")
    if count == 1:
        return [num_train_steps - 1]
    last = num_train_steps - 1
    if spacing == 1.0:
        step = last / (count - 1)
        return [int(round(i * step)) for i in range(count - 1, -1, -1)]
    values: list[int] = []
    for i in range(count):
        t = int(round(last * (i / (count - 1)) ** spacing))
        # distinct, and leave room for the remaining steps below T - 1
        t = max(t, values[-1] + 1 if values else 0)
        values.append(min(t, last - (count - 1 - i)))
    return values[::-1]


def reverse_diffusion(
    schedule,
    predict_noise: Callable[[Tensor, int], Tensor],
    shape: tuple[int, ...],
    seed: int,
    sampler: str | SamplerSpec = DEFAULT_SAMPLER,
    steps: int | None = None,
) -> Tensor:
    """Run a reverse diffusion from unit noise of ``shape``.

    Args:
        schedule: the :class:`~cpmlang.models.schedule.NoiseSchedule` the models were trained with.
        predict_noise: ``(x (shape) float64, t int) -> eps (shape)``.
        shape: the state's shape, e.g. (K, 2, 6).
        seed: seeds the initial noise and every noise the sampler adds.
        sampler: a name of :data:`SAMPLERS` or a :class:`SamplerSpec`.
        steps: overrides the sampler's step count.

    Returns:
        The final state (float64, ``shape``), in the models' normalised coordinates.
    """
    import torch

    spec = get_sampler(sampler, steps)
    count = spec.steps or schedule.num_steps
    if count > schedule.num_steps:
        raise CpmError(
            f"sampler '{spec.name}': {count} steps asked, but the primitives were trained with "
            f"{schedule.num_steps}; ask for 1 to {schedule.num_steps} (--steps)"
        )
    timesteps = spaced_timesteps(schedule.num_steps, count, spec.spacing, spec.tail)
    generator = torch.Generator().manual_seed(seed)

    def fresh() -> Tensor:
        return torch.randn(shape, generator=generator, dtype=torch.float64)

    # 1. unit noise
    x = fresh()
    previous: tuple[int, Tensor] | None = None  # (t, x0) of the last step, for the multistep rules
    with torch.no_grad():
        for position, t in enumerate(timesteps):
            t_next = timesteps[position + 1] if position + 1 < len(timesteps) else -1
            # 2. the (composed) noise prediction
            eps = predict_noise(x, t)
            if spec.clip is not None:
                eps = _clipped_noise(schedule, x, eps, t, spec.clip)
            # 3. one reverse step
            if spec.update == "ddpm" and count == schedule.num_steps:
                x = schedule.ddpm_step(x, eps, t, fresh())
            elif spec.update == "ddpm":
                x = schedule.ddim_step(x, eps, t, t_next, eta=1.0, noise=fresh())
            elif spec.update == "ddim":
                x = schedule.ddim_step(x, eps, t, t_next, eta=spec.eta, noise=fresh() if spec.eta > 0 else None)
            else:
                x0 = schedule.predict_x0(x, eps, t)
                sde = spec.update == "dpmpp-2m-sde"
                x = schedule.dpmpp_2m_step(x, x0, t, t_next, previous, noise=fresh() if sde else None)
                previous = (t, x0)
            # 4. Langevin correctors at the level just reached
            if t_next >= 0:
                sigma = math.sqrt(1.0 - float(schedule.alpha_bars[t_next]))
                for _ in range(spec.corrector_steps):
                    h = spec.corrector_size * sigma * sigma
                    x = x - h / sigma * predict_noise(x, t_next) + math.sqrt(2 * h) * fresh()
    return x


def _clipped_noise(schedule, x: Tensor, eps: Tensor, t: int, clip: float) -> Tensor:
    """The noise that makes the data prediction at ``t`` the clamped one (``SamplerSpec.clip``)."""
    ab = float(schedule.alpha_bars[t])
    x0 = schedule.predict_x0(x, eps, t).clamp(-clip, clip)
    return (x - math.sqrt(ab) * x0) / math.sqrt(1.0 - ab)
