"""Analytic relations: hand-written energies of the key poses, composed as guidance.

A learned primitive scores a pose through its noise prediction; an analytic relation scores it
through an energy ``E >= 0`` that is zero where the relation holds (``clear(body(F), body(B))
margin 0.02``: no point of F's body within 2 cm of B's along the path). Both kinds are
registered alike (``primitives/<name>/spec.yaml``, ``kind: analytic``, :mod:`cpmlang.registry`)
and written alike in a ``.cpm`` file.

**The energies** live in :mod:`cpmlang.compose.energies` (their signature, units and the
shipped ones); a spec names one as ``module:function`` (:func:`load_energy`). The path they
see: :data:`PATH_FRACTIONS` evenly spaced fractions per segment between key poses for ``path``
(up to ``until``), 0 for ``start``, 1 for ``end``, the middle key poses' fractions for
``middle``, interpolated as the trajectory file's waypoints are (:func:`interpolate_transforms`). An energy's optional ``reach`` lets the guidance skip the
samples far from the other part (:meth:`GuidanceTerm.may_violate`); its optional ``prepare``
runs once per run on the other part's points.

**Guidance** (:class:`Guidance`). The composed sampler's state ``u`` (K, D, 6) is noisy; the
energy is taken at its denoised estimate ``x0(u) = (u - sqrt(1 - abar_t) eps) / sqrt(abar_t)``
(``eps`` the composed noise prediction, held fixed), and the noise is moved along the energy's
gradient, as classifier guidance moves it along a classifier's log-likelihood:

    eps <- eps + scale * weight * sqrt(1 - abar_t) * grad_u E(x0(u))

so each step of any sampler built on the noise prediction (DDPM, DDIM) also descends the
energy, by an amount that shrinks with the noise level as the score's own scale does. A scale
(or every weight) of 0 leaves the noise, and so the samples, exactly unchanged.

**Projection** (:func:`project`). Because the push fades with the noise, the last denoising
steps can leave a sample a few millimetres inside B (and with the default scale, 0, there is
no push at all); after sampling, each sample that still
breaks a relation takes up to :data:`PROJECTION_STEPS` steps of :data:`PROJECTION_STEP` down
the energy's gradient. Samples that keep every relation are not moved. Chosen on the obstacle
benchmark's 20 validation pour scenes (`studies/clear_validation.py`): of 100 samples, 26 of
the plain skill's touched B; with ``clear`` as guidance alone (scale 1) 11, guidance and 8
projection steps 3, 8 projection steps alone 7, 16 steps alone on 256 of F's points 1, at the
best mean score of them all.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from cpmlang.compose.energies import LENGTH_SCALE, above, clear, level, solid_hull, upright
from cpmlang.errors import CpmError

__all__ = [
    "GUIDANCE_SCALE",
    "LENGTH_SCALE",
    "PATH_FRACTIONS",
    "Guidance",
    "GuidanceTerm",
    "above",
    "clear",
    "interpolate_transforms",
    "level",
    "load_energy",
    "phase_fractions",
    "project",
    "solid_hull",
    "upright",
]

PATH_FRACTIONS = 8  # fractions of each segment of the path where a ``path`` energy is evaluated
# The default scale of every analytic constraint's guidance while sampling: 0, chosen on the
# obstacle benchmark's validation scenes (results/obstacles.md): with the projection after
# sampling, every scale above 0 lowered the mean score on both tasks (pour 86.5 at 0 against
# 77.4 at 0.3 and 70.9 at 1; placing 78.9 against 61.3 and 54.6). `run --guidance-scale S` turns it on.
GUIDANCE_SCALE = 0.0
OBJECT_POINTS = 256  # at most this many points of the other object's part enter a distance
FUNCTION_POINTS = 256  # ... and of F's part
PROJECTION_STEPS = 16  # at most this many steps of the final projection (Guidance.project)
PROJECTION_STEP = 0.005  # m: how far one projection step moves F's farthest point


def phase_fractions(phase: str, until: float = 1.0, keyposes: int = 2) -> Tensor:
    """The fractions (M,) of the path through ``keyposes`` key poses where an energy of
    ``phase`` is evaluated; ``until`` ends a ``path`` phase early (``level(F) until 0.5``: the
    first half of the path). ``path`` takes :data:`PATH_FRACTIONS` per segment (the key poses
    among them), ``middle`` the key poses between start and end."""
    if phase == "start":
        return torch.zeros(1, dtype=torch.float64)
    if phase == "end":
        return torch.ones(1, dtype=torch.float64)
    if phase == "path":
        return torch.linspace(0.0, float(until), (PATH_FRACTIONS - 1) * (keyposes - 1) + 1, dtype=torch.float64)
    if phase == "middle":
        if keyposes < 3:
            raise CpmError("the phase 'middle' needs a skill of 3 or more key poses (keyposes 3)")
        return torch.linspace(0.0, 1.0, keyposes, dtype=torch.float64)[1:-1]
    raise CpmError(f"unknown phase '{phase}': expected start, end, path or middle")


def interpolate_transforms(poses: Tensor, fractions: Tensor, centre: Tensor) -> Tensor:
    """Differentiable waypoints (K, M, 4, 4) through the key poses ``poses`` (K, N, 4, 4), as
    the trajectory file's waypoints are placed (:func:`cpmlang.geometry.geodesic_path`)."""
    from cpmlang.geometry import geodesic_path

    return geodesic_path(poses, fractions, centre)


def load_energy(entry: str) -> Callable:
    """The energy function of a spec's ``energy: module:function`` entry."""
    module_name, _, name = entry.partition(":")
    try:
        module = importlib.import_module(module_name)
        energy = getattr(module, name)
    except (ImportError, AttributeError) as error:
        raise CpmError(f"cannot load the energy '{entry}': {error}") from None
    if not callable(energy):
        raise CpmError(f"the energy '{entry}' is not a function")
    return energy


@dataclass
class GuidanceTerm:
    """One used analytic constraint, ready to guide the sampler.

    Attributes:
        relation: its name.
        weight: the constraint's weight (0 removes it exactly).
        energy: the energy function (module docstring).
        fractions: (M,) where along the path it is evaluated.
        function_points: (P, 3) float64 world points of F's part.
        object_points: (Q, 3) float64 world points of the other part, or ``None``.
        options: its numbers.
    """

    relation: str
    weight: float
    energy: Callable
    fractions: Tensor
    function_points: Tensor
    object_points: Tensor | None
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        prepare = getattr(self.energy, "prepare", None)
        self._prepared = prepare(self.object_points) if prepare is not None and self.object_points is not None else None
        # The other part's bounding box, for may_violate at every step
        self._box = None if self.object_points is None else (self.object_points.amin(dim=0), self.object_points.amax(dim=0))

    def __call__(self, poses: Tensor, centre: Tensor) -> Tensor:
        """The energy (K,) of world key poses ``poses`` (K, N, 4, 4), differentiable."""
        transforms = interpolate_transforms(poses, self.fractions, centre)
        other = self.object_points if self._prepared is None else self._prepared
        return self.energy(transforms, self.function_points, other, self.options)

    def may_violate(self, poses: Tensor, centre: Tensor) -> Tensor:
        """Which samples (K,) of world key poses (K, N, 4, 4) can have a positive energy.

        Only an energy with a ``reach`` (module docstring) rules any out: F's part lies within
        its radius about the observed centre, which each segment of the path moves on a straight line, so a
        sample whose centre stays farther than radius + reach from the other part's bounding
        box at every evaluated fraction has energy exactly 0."""
        reach = getattr(self.energy, "reach", None)
        if reach is None or self.object_points is None:
            return torch.ones(len(poses), dtype=torch.bool)
        radius = (self.function_points - centre).norm(dim=-1).max()
        from cpmlang.geometry import path_segments

        ends = poses[:, :, :3, :3] @ centre + poses[:, :, :3, 3]  # (K, N, 3): the centre at each key pose
        segment, local = path_segments(poses.shape[1], self.fractions.to(poses))
        path = ends[:, segment] + local[None, :, None] * (ends[:, segment + 1] - ends[:, segment])  # (K, M, 3)
        low, high = self._box
        outside = torch.maximum(low - path, path - high).clamp(min=0.0).norm(dim=-1)  # distance to the box
        return (outside < radius + reach(self.options)).any(dim=-1)


class Guidance:
    """The analytic constraints of a run, as a correction of the composed noise (module docstring).

    Args:
        terms: the used analytic constraints.
        centre: (3,) F's observed centroid, about which the path turns.
        scale: the guidance scale (0: no guidance, exactly).
    """

    def __init__(
        self, terms: list[GuidanceTerm], centre: Tensor, scale: float = GUIDANCE_SCALE, projection_steps: int = PROJECTION_STEPS
    ):
        self.terms = [term for term in terms if term.weight != 0]
        self.centre = centre.double()
        self.scale = float(scale)
        self.projection_steps = int(projection_steps)

    @property
    def active(self) -> bool:
        """Whether the guidance moves the sampler's noise (terms and a scale other than 0)."""
        return bool(self.terms) and self.scale != 0

    @property
    def enabled(self) -> bool:
        """Whether the analytic constraints act at all: by guidance, by projection or both."""
        return bool(self.terms) and (self.scale != 0 or self.projection_steps > 0)

    def energy(self, poses: Tensor) -> Tensor:
        """The weighted energy (K,) of world key poses (K, N, 4, 4)."""
        return sum(term.weight * term(poses, self.centre) for term in self.terms)

    def energy_where_possible(self, poses: Tensor) -> Tensor:
        """:meth:`energy`, evaluated only for the samples that some term may violate (the
        others' energy is exactly 0, and so is its gradient)."""
        total = poses.new_zeros(len(poses))
        for term in self.terms:
            possible = term.may_violate(poses.detach(), self.centre)
            if bool(possible.all()):
                total = total + term.weight * term(poses, self.centre)
            elif bool(possible.any()):
                total = total.index_add(0, possible.nonzero()[:, 0], term.weight * term(poses[possible], self.centre))
        return total

    def correct(self, u: Tensor, eps: Tensor, alpha_bar: Tensor, to_world: Callable[[Tensor], Tensor]) -> Tensor:
        """The guided noise at state ``u`` (K, D, 6) with composed noise ``eps`` and the
        schedule's ``abar_t``; ``to_world`` maps a state to world key poses, differentiably."""
        if not self.active:
            return eps
        alpha_bar = torch.as_tensor(alpha_bar, dtype=torch.float64)
        sigma = (1.0 - alpha_bar).sqrt()
        u, eps = u.detach().double(), eps.detach().double()
        # One pass with the graph: the energies are hinges, so samples that satisfy every
        # relation have zero gradient; a term with a reach (clear) skips, before any path is
        # interpolated, the samples whose F cannot come near the other part; and when no
        # energy is positive (late in sampling, usually) there is no backward pass at all.
        with torch.enable_grad():
            state = u.requires_grad_(True)
            energy = self.energy_where_possible(to_world((state - sigma * eps) / alpha_bar.sqrt()))
            if not bool((energy > 0).any()):
                return eps
            (gradient,) = torch.autograd.grad(energy.sum(), state)
        return eps + self.scale * sigma * torch.nan_to_num(gradient)

    def project(self, poses: Tensor) -> Tensor:
        """:func:`project` of sampled key poses (K, N, 4, 4) with this run's ``projection_steps``."""
        return project(self, poses, self.projection_steps)


def _about_centres(delta: Tensor, poses: Tensor, centre: Tensor) -> Tensor:
    """Key poses (K, N, 4, 4) moved by world twists ``delta`` (K, N, 6) = (translation,
    rotation) taken about F's observed centre where each key pose puts it."""
    from cpmlang.geometry import se3_exp, translation

    where = poses[..., :3, :3] @ centre + poses[..., :3, 3]
    return translation(where) @ se3_exp(delta) @ translation(-where) @ poses


def project(guidance: Guidance, poses: Tensor, steps: int = PROJECTION_STEPS, step: float = PROJECTION_STEP) -> Tensor:
    """Samples moved out of violation after sampling: key poses (K, N, 4, 4) float64.

    Guidance fades with the noise (its push is ``scale * sqrt(1 - abar_t)``), so the last
    denoising steps can leave a sample slightly inside B. Each projection step moves every
    sample that still breaks a relation against the energy's gradient, by ``step`` at F's
    farthest point (a twist about F's centre; a rotation counted by the arc it sweeps at F's
    radius), until no energy is positive or ``steps`` are done. Samples that keep every
    relation are returned unchanged, exactly."""
    if not guidance.terms or steps <= 0:
        return poses
    radius = max(float((term.function_points - guidance.centre).norm(dim=-1).max()) for term in guidance.terms)
    radius = max(radius, step)
    current = poses.detach().double().clone()
    for _ in range(steps):
        with torch.enable_grad():
            delta = torch.zeros(*current.shape[:2], 6, dtype=torch.float64, requires_grad=True)
            energy = guidance.energy_where_possible(_about_centres(delta, current, guidance.centre))
            violating = energy.detach() > 0
            if not bool(violating.any()):
                break
            (gradient,) = torch.autograd.grad(energy.sum(), delta)
        # one step of length `step` (at F's farthest point) along the steepest descent
        scaled = torch.cat([gradient[..., :3], gradient[..., 3:] / radius], dim=-1)
        length = scaled.norm(dim=-1).amax(dim=-1).clamp(min=1e-12)[:, None, None]  # (K, 1, 1)
        move = -step * scaled / length
        move = torch.cat([move[..., :3], move[..., 3:] / radius], dim=-1)
        moved = _about_centres(move[violating], current[violating], guidance.centre)
        current[violating] = moved
    return current
