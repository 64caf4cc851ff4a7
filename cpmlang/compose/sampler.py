"""The composed sampler: reverse diffusion whose noise is the weighted sum of the primitives'.

Paper, section 3.3: at every step each constraint's primitive predicts the noise of the pose
expressed in *its own* pair of part frames, and the predictions are summed. How a prediction
made in one frame is brought back to the common frame (our derivation, see also the README):

* The sampler's state ``u`` (K, D, 6) is the normalised tangent vector of the poses between the
  part frames of a *reference* constraint (the first with a non-zero weight that models all D
  diffused key poses), in that primitive's normalisation. For constraint j the same poses are
  ``z_j(u) = normalise_j(log(Trans(-a_j) exp(denormalise_ref(u)) Trans(f_j)))``
  (:func:`cpmlang.compose.frames.change_part_frame`), a smooth map that is *not* the identity:
  the translation offsets ``a_j, f_j`` between part centroids couple with the rotation in
  SE(3)'s tangent coordinates, and the normalisations differ.
* A primitive's noise prediction is a scaled score, ``eps_j = -sqrt(1 - abar_t) grad_z log p_j``.
  Scores are covectors, so they pull back through the map with the transposed Jacobian:
  ``grad_u log p_j(z_j(u)) = J_j(u)^T grad_z log p_j``. The composed noise is therefore
  ``eps(u) = sum_j w_j J_j(u)^T eps_j(z_j(u))``, with
  ``J_j = diag(1 / std_j) J_l(xi_j)^-1 Ad_{Trans(-a_j)} J_l(xi) diag(std_ref)`` in closed form
  (:func:`cpmlang.compose.frames.frame_change_jacobian`), batched over samples and constraints
  and applied as products of its blocks with vectors (:func:`~cpmlang.compose.frames.pull_back_covector`);
  the map itself is taken in tangent coordinates too (:func:`~cpmlang.compose.frames.change_part_frame_tangent`).
  :meth:`ComposedSampler.composed_noise_autograd` computes the same product with autograd; it
  is the tests' oracle (agreement to 1e-9 in float64) and the paper-style ``naive`` loop's.
* No log-determinant term is missing: while the rotation angle stays below pi the map's
  Jacobian in the exponential coordinates is unit upper-triangular, of determinant exactly 1
  (the normalisations only scale it by a constant). Past pi the principal log re-charts the
  rotation; that changes the coordinates, not the frames, and is left out.
* For the reference constraint the map is the identity, so a skill with one constraint samples
  exactly that primitive alone, and a weight of 0 removes a constraint exactly.
* ``composition="sum"`` is the paper's literal update for the ablation: the predictions are
  added as they are, with no pull-back (each in its own constraint's coordinates).

Key poses (a skill's ``keyposes N``, docs/formats.md). A primitive models 2 key poses (start,
end) or N. The sampler diffuses D = N key poses when some learned constraint models N, else
D = 2; a two-pose primitive in an N-pose skill reads and scores the start and end only (its
noise has no component on the middle ones). When D = 2 < N, the middle key poses are filled in
after sampling (and inside the guidance) on the geodesic from start to end, at their shares of
the path, about F's observed centre; the analytic constraints (guidance, projection) then move
them like any key pose.

Speed (beyond the paper's 200-step DDPM): every part cloud is encoded once per call, all K
samples and every constraint that shares a primitive go through one forward pass per step, the
pull-back is closed-form, and the few-step samplers of :mod:`cpmlang.models.sampling` are
available. ``naive=True`` reproduces the paper-style loop (re-encoding the clouds at every
step, one sample and one constraint per forward pass, the autograd pull-back) for the benchmark.

Length (~310 lines, over the project's ~300): the composed reverse diffusion loop with its pull-
back into each constraint's part frames; the loop and its per-step pieces are read together.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from cpmlang.compose.frames import change_part_frame, change_part_frame_tangent, part_to_world, pull_back_covector, world_to_part
from cpmlang.errors import CpmError
from cpmlang.geometry import se3_exp, se3_log
from cpmlang.geometry.points import resample_centred
from cpmlang.models.sampling import DEFAULT_SAMPLER, SamplerSpec, get_sampler, reverse_diffusion


@dataclass
class ConstraintTerm:
    """One used constraint of a skill, ready for sampling (its primitive models
    ``primitive.config.num_poses`` key poses).

    Attributes:
        relation: the primitive's name.
        weight: the constraint's weight in the sum.
        primitive: a loaded primitive (``cpmlang.models.io.LoadedPrimitive``): denoiser,
            normalizer, schedule, config.
        anchor_points: (P, 3) float32 points of the anchor's part, centred on their centroid.
        function_points: (P, 3) float32 points of the function object's part, centred.
        anchor_centroid: (3,) float64 world-frame centroid of the anchor's part.
        function_centroid: (3,) float64 world-frame centroid of the function object's part.
    """

    relation: str
    weight: float
    primitive: object
    anchor_points: Tensor
    function_points: Tensor
    anchor_centroid: Tensor
    function_centroid: Tensor


COMPOSITIONS = ("pullback", "ratio", "sum")


class ComposedSampler:
    """Samples the key poses that satisfy all of a skill's constraints at once.

    Args:
        terms: the used constraints of learned primitives.
        composition: ``"pullback"`` (this project's, exact) or ``"sum"`` (the paper's direct
            sum of noise predictions, for the ablation).
        guidance: the used analytic constraints (:class:`cpmlang.compose.analytic.Guidance`),
            which move every step's noise along their energies' gradient; ``None`` for none.
    """

    def __init__(
        self,
        terms: list[ConstraintTerm],
        composition: str = "pullback",
        guidance=None,
        keyposes: int | None = None,
        centre: Tensor | None = None,
    ):
        if composition not in COMPOSITIONS:
            raise CpmError(f"unknown composition '{composition}': expected one of {', '.join(COMPOSITIONS)}")
        self.composition = composition
        if not terms:
            raise CpmError("nothing to sample: the skill has no used constraint")
        active = [term for term in terms if term.weight != 0]
        if not active:
            raise CpmError("nothing to sample: every used constraint has weight 0")
        counts = [_num_poses(term) for term in active]
        self.keyposes = int(keyposes) if keyposes is not None else max(counts)
        bad = [term.relation for term, n in zip(active, counts) if n not in (2, self.keyposes)]
        if self.keyposes < 2 or bad:
            raise CpmError(
                f"a skill of {self.keyposes} key poses composes primitives of 2 or {self.keyposes} key poses; "
                f"{', '.join(repr(b) for b in bad) or 'none'} model{'s' if len(bad) == 1 else ''} another number"
            )
        self.diffused = self.keyposes if self.keyposes in counts else 2
        if self.diffused < self.keyposes and centre is None:
            raise CpmError("the middle key poses are filled about F's observed centre: pass centre=")
        self.centre = None if centre is None else torch.as_tensor(centre, dtype=torch.float64)
        # The reference models every diffused key pose: the first such term goes first.
        first = counts.index(self.diffused)
        active = [active[first], *active[:first], *active[first + 1 :]]
        # Which diffused tokens each term reads: all, or the start and end only.
        self._tokens = [None if _num_poses(term) == self.diffused else [0, self.diffused - 1] for term in active]
        self.terms = active
        self.guidance = guidance
        self.reference = active[0]
        self.schedule = self.reference.primitive.schedule
        for term in active[1:]:
            if term.primitive.schedule.num_steps != self.schedule.num_steps or not torch.allclose(
                term.primitive.schedule.betas, self.schedule.betas
            ):
                raise CpmError(
                    f"primitives '{self.reference.relation}' and '{term.relation}' were trained "
                    "with different noise schedules and cannot be composed"
                )
        ref = self.reference
        self._offsets = [
            (
                (term.anchor_centroid - ref.anchor_centroid).double(),
                (term.function_centroid - ref.function_centroid).double(),
            )
            for term in active
        ]
        self._features: list[tuple[Tensor, Tensor]] | None = None
        self._stacked: list | None = None
        if len(active) > 1:  # what every step needs of the other constraints, stacked once
            others = active[1:]
            self._anchor_offsets = torch.stack([offset[0] for offset in self._offsets[1:]])[:, None, None]  # (C-1, 1, 1, 3)
            self._function_offsets = torch.stack([offset[1] for offset in self._offsets[1:]])[:, None, None]
            self._weights = torch.tensor([term.weight for term in others], dtype=torch.float64)[:, None, None, None]
            self._stds = torch.stack([self._full_std(j) for j in range(1, len(active))])[:, None]  # (C-1, 1, D, 6)

    # -- the composed noise ------------------------------------------------------------------

    def _full_std(self, index: int) -> Tensor:
        """Term ``index``'s normaliser std over the D diffused tokens (1 where it reads none)."""
        std = self.terms[index].primitive.normalizer.std
        tokens = self._tokens[index]
        if tokens is None:
            return std
        full = torch.ones(self.diffused, 6, dtype=std.dtype)
        full[tokens] = std
        return full

    def _read(self, index: int, tangents: Tensor) -> Tensor:
        """Term ``index``'s normalised input (K, P_j, 6) from its principal tangents (K, D, 6)."""
        tokens = self._tokens[index]
        return self.terms[index].primitive.normalizer.normalize(tangents if tokens is None else tangents[:, tokens])

    def _spread(self, index: int, eps: Tensor) -> Tensor:
        """Term ``index``'s covector (K, P_j, 6) over the D diffused tokens (zero where it reads none)."""
        tokens = self._tokens[index]
        if tokens is None:
            return eps
        full = eps.new_zeros(eps.shape[0], self.diffused, 6)
        full[:, tokens] = eps
        return full

    def _encode(self, index: int) -> tuple[Tensor, Tensor]:
        term = self.terms[index]
        denoiser = term.primitive.denoiser
        return (
            denoiser.encode_points(term.anchor_points[None]),
            denoiser.encode_points(term.function_points[None]),
        )

    def _constraint_tangents(self, u: Tensor, matrices: bool = False) -> tuple[Tensor, Tensor | None]:
        """The reference tangents ``xi`` (K, D, 6) and, stacked, every other constraint's
        principal tangents (C - 1, K, D, 6) (``None`` for a single constraint).

        ``matrices=True`` takes the long way, through 4x4 matrices (exp, the frame change,
        log): the autograd oracle's and the paper-style loop's, independent of the closed form.
        """
        xi = self.reference.primitive.normalizer.denormalize(u)
        if len(self.terms) == 1:
            return xi, None
        if matrices:
            return xi, se3_log(change_part_frame(se3_exp(xi), self._anchor_offsets, self._function_offsets))
        return xi, change_part_frame_tangent(xi, self._anchor_offsets, self._function_offsets)

    def _constraint_inputs(self, u: Tensor) -> list[Tensor]:
        """Each constraint's normalised tangent vectors (K, P_j, 6) as functions of ``u``, the
        long way (:meth:`_constraint_tangents` with ``matrices=True``), differentiable."""
        _, others = self._constraint_tangents(u, matrices=True)
        return [u] + [self._read(j, others[j - 1]) for j in range(1, len(self.terms))]

    def _prepare(self) -> None:
        """Encode every part cloud once; stack the denoisers that share an architecture (all of
        them, usually; a primitive of more key poses goes apart from the two-pose ones)."""
        from cpmlang.models.denoiser import StackedDenoisers

        with torch.no_grad():
            self._features = [self._encode(i) for i in range(len(self.terms))]
            self._stacked = []  # (the terms' indices, their StackedDenoisers)
            left = list(range(len(self.terms)))
            while left:
                first = self.terms[left[0]].primitive.denoiser
                # the first always makes a group (alone, when it cannot be stacked at all)
                group = [left[0]] + [
                    i for i in left[1:] if StackedDenoisers.compatible([first, self.terms[i].primitive.denoiser])
                ]
                left = [i for i in left if i not in group]
                if len(group) > 1:
                    stacked = StackedDenoisers(
                        [self.terms[i].primitive.denoiser for i in group],
                        torch.cat([self._features[i][0] for i in group]),
                        torch.cat([self._features[i][1] for i in group]),
                    )
                    self._stacked.append((group, stacked))

    def _predict_all(self, inputs: list[Tensor], t: int) -> list[Tensor]:
        """Each constraint's noise prediction (float64) for its inputs (B, P_j, 6), equal B."""
        predictions: list[Tensor | None] = [None] * len(inputs)
        for group, stacked in self._stacked or []:
            for i, eps in zip(group, stacked.denoise(torch.stack([inputs[i] for i in group]), t).double().unbind(0)):
                predictions[i] = eps
        return [
            eps if eps is not None else self._predict(i, inputs[i], t, naive=False).double() for i, eps in enumerate(predictions)
        ]

    def _predict(self, index: int, z: Tensor, t: int, naive: bool) -> Tensor:
        term = self.terms[index]
        denoiser = term.primitive.denoiser
        num = z.shape[0]
        if naive:  # paper-style: re-encode the clouds, one sample per pass, torch's own modules
            outputs = []
            for k in range(num):
                anchor, function = self._encode(index)
                steps = torch.full((1,), t, dtype=torch.long)
                outputs.append(denoiser.denoise(z[k : k + 1].float(), steps, anchor, function, module_forward=True))
            return torch.cat(outputs)
        anchor, function = self._features[index]
        steps = torch.full((num,), t, dtype=torch.long)
        return denoiser.denoise(z.float(), steps, anchor.expand(num, -1), function.expand(num, -1))

    def composed_noise(self, u: Tensor, t: int, naive: bool = False) -> tuple[Tensor, list[Tensor]]:
        """The composed noise prediction at state ``u`` (K, D, 6) and step ``t``.

        The pull-back is closed-form; ``naive=True`` runs the paper-style loop, whose pull-back
        is :meth:`composed_noise_autograd`'s.

        Returns:
            ``sum_j w_j J_j^T eps_j`` (K, D, 6) float64, and each constraint's own prediction.
        """
        if naive:
            return self.composed_noise_autograd(u, t, naive=True)
        u = u.detach().double()
        with torch.no_grad():
            xi, others = self._constraint_tangents(u)
            ref = self.reference.primitive.normalizer
            inputs = [u] + [self._read(j, others[j - 1]) for j in range(1, len(self.terms))]
            predictions = self._predict_all(inputs, t)
            own = self.reference.weight * predictions[0]
            if others is None:
                return own, predictions
            prior = self._prior_scale(t)
            # "ratio": each constraint's prior noise out (one prior's back in, below)
            eps = torch.stack(
                [self._spread(j, predictions[j] - prior * inputs[j]) for j in range(1, len(self.terms))]
            )  # (C - 1, K, D, 6)
            if self.composition == "sum":
                return own + (self._weights * eps).sum(0), predictions
            noise = own
            if prior:
                noise = own + (1.0 - self.reference.weight) * prior * u
            # z_j = (xi_j - mean_j) / std_j and xi = std_ref u + mean_ref: the chain rule scales
            # the covector by 1 / std_j before and by std_ref after the SE(3) part.
            pulled = pull_back_covector(xi, others, self._anchor_offsets, eps / self._stds)
            noise = noise + ref.std * (self._weights * pulled).sum(0)
        return noise, predictions

    def composed_noise_autograd(self, u: Tensor, t: int, naive: bool = False) -> tuple[Tensor, list[Tensor]]:
        """:meth:`composed_noise` with the pull-back by autograd (one vector-Jacobian product
        through the SE(3) maps): the oracle of the closed form, and the naive loop's."""
        u = u.detach().double().requires_grad_(True)
        with torch.enable_grad():
            inputs = self._constraint_inputs(u)
        with torch.no_grad():
            if naive:
                predictions = [self._predict(i, z.detach(), t, naive=True).double() for i, z in enumerate(inputs)]
            else:
                predictions = self._predict_all([z.detach() for z in inputs], t)
        if self.composition == "sum":
            return sum(term.weight * eps for term, eps in zip(self.terms, predictions)), predictions
        prior = self._prior_scale(t) if len(self.terms) > 1 else 0.0
        with torch.enable_grad():
            total = sum(
                term.weight * (z * (eps - prior * z.detach())).sum() for term, z, eps in zip(self.terms, inputs, predictions)
            )
            (noise,) = torch.autograd.grad(total, u)
        return noise + prior * u.detach(), predictions

    def _prior_scale(self, t: int) -> float:
        """``sqrt(1 - abar_t)`` for the ``ratio`` composition, 0 otherwise: the noise prediction of
        the standard normal, ``sqrt(1 - abar_t) z``, is that factor times the state."""
        if self.composition != "ratio":
            return 0.0
        return float((1.0 - self.schedule.alpha_bars[t]).sqrt())

    # -- sampling ----------------------------------------------------------------------------

    def sample(
        self,
        num_samples: int,
        seed: int = 0,
        sampler: str | SamplerSpec = DEFAULT_SAMPLER,
        steps: int | None = None,
        naive: bool = False,
    ) -> Tensor:
        """Draw ``num_samples`` pairs of key poses.

        Args:
            num_samples: K.
            seed: seeds the initial noise and the sampler's noise.
            sampler: a name of :data:`cpmlang.models.sampling.SAMPLERS` (``"ddpm"`` is the
                paper's 200-step update) or a :class:`~cpmlang.models.sampling.SamplerSpec`.
            steps: number of denoising steps, replacing the sampler's own.
            naive: the paper-style loop without caching, batching or the closed-form
                pull-back (for benchmarks).

        Returns:
            World-frame key poses (K, N, 4, 4) float64 (docs/formats.md, Conventions), N the
            skill's key poses.
        """
        spec = get_sampler(sampler, steps)
        if not naive:
            self._prepare()
        # Start from unit noise in the reference constraint's normalised tangent space; at each
        # step compose the primitives' predictions, each made in its own part frames, and let
        # the analytic constraints correct them (cpmlang.compose.analytic, Guidance).
        u = reverse_diffusion(
            self.schedule, lambda x, t: self.guided_noise(x, t, naive=naive), (num_samples, self.diffused, 6), seed, spec
        )
        return self.to_world(u)

    def guided_noise(self, u: Tensor, t: int, naive: bool = False) -> Tensor:
        """The composed noise at ``u`` (K, D, 6) and step ``t``, corrected by the guidance of the
        analytic constraints when there are any (exactly the composed noise otherwise)."""
        noise = self.composed_noise(u, t, naive=naive)[0]
        if self.guidance is None or not self.guidance.active:
            return noise
        return self.guidance.correct(u, noise, self.schedule.alpha_bars[t], self.world_poses)

    def world_poses(self, u: Tensor) -> Tensor:
        """World-frame key poses (K, N, 4, 4) float64 from reference-frame states (K, D, 6),
        differentiable in ``u`` (the middle ones filled in when D < N: module docstring)."""
        ref = self.reference
        pose = se3_exp(ref.primitive.normalizer.denormalize(u.double()).double())
        world = part_to_world(pose, ref.anchor_centroid.double(), ref.function_centroid.double())
        if self.diffused == self.keyposes:
            return world
        from cpmlang.geometry import geodesic_path

        middles = geodesic_path(world, torch.linspace(0, 1, self.keyposes, dtype=torch.float64)[1:-1], self.centre)
        return torch.cat([world[:, :1], middles, world[:, 1:]], dim=1)

    def to_world(self, u: Tensor) -> Tensor:
        """World-frame key poses (K, N, 4, 4) float64 from reference-frame states (K, D, 6)."""
        with torch.no_grad():
            return self.world_poses(u)

    def to_state(self, world_poses: Tensor) -> Tensor:
        """Reference-frame states (K, D, 6) from world-frame key poses (K, N, 4, 4) (the diffused
        ones: all, or the start and end)."""
        ref = self.reference
        if self.diffused < world_poses.shape[1]:
            world_poses = world_poses[:, [0, -1]]
        pose = world_to_part(world_poses.double(), ref.anchor_centroid.double(), ref.function_centroid.double())
        return ref.primitive.normalizer.normalize(se3_log(pose))

    def denoising_error(self, world_poses: Tensor, t: int, draws: int = 4, seed: int = 0) -> Tensor:
        """Weighted sum over constraints of each primitive's denoising error (K,) at step t.

        Each sample is noised in each constraint's own normalised frame and denoised by that
        constraint's primitive; a low error means every primitive finds the sample likely. Used
        for ranking (:mod:`cpmlang.compose.ranking`).
        """
        generator = torch.Generator().manual_seed(seed)
        if self._features is None:
            self._prepare()
        with torch.no_grad():
            inputs = self._constraint_inputs(self.to_state(world_poses))
            # every draw of every constraint goes through the primitives in one batch
            noises, noised = [], []
            for z0 in inputs:
                eps = torch.stack([torch.randn(z0.shape, generator=generator, dtype=torch.float64) for _ in range(draws)])
                noises.append(eps)
                noised.append(self.schedule.add_noise(z0.expand(draws, *z0.shape), eps, t).reshape(-1, *z0.shape[1:]))
            total = torch.zeros(world_poses.shape[0], dtype=torch.float64)
            for term, eps, predicted in zip(self.terms, noises, self._predict_all(noised, t)):
                total += abs(term.weight) * ((predicted.reshape(eps.shape) - eps) ** 2).mean(dim=(2, 3)).mean(dim=0)
        return total


def _num_poses(term: ConstraintTerm) -> int:
    return int(term.primitive.config.num_poses)


def centred_part_points(points: np.ndarray, num_points: int, generator: np.random.Generator) -> tuple[Tensor, Tensor]:
    """Resample a part's points to ``num_points`` and centre them on the part's centroid.

    Returns:
        (num_points, 3) float32 centred points and the (3,) float64 centroid of *all* the
        part's points (the part frame's origin).
    """
    centred, centroid = resample_centred(points, num_points, generator)
    return torch.from_numpy(centred), torch.from_numpy(centroid)
