"""Analytic relations: hand-written energies of the key poses, composed as guidance.

A learned primitive scores a pose through its noise prediction; an analytic relation scores it
through an energy ``E >= 0`` that is zero where the relation holds (``clear(body(F), body(B))
margin 0.02``: no point of F's body within 2 cm of B's along the path). Both kinds are
registered alike (``primitives/<name>/spec.yaml``, ``kind: analytic``, :mod:`cpmlang.registry`)
and written alike in a ``.cpm`` file.

**The energies.** Each is a function ``energy(transforms, function_points, object_points,
options) -> (K,)`` of

* ``transforms`` (K, M, 4, 4): F's trajectory transforms (docs/formats.md, Poses) at the M
  fractions of its phase: 0 for ``start``, 1 for ``end``, :data:`PATH_FRACTIONS` evenly
  spaced fractions from 0 to 1 for ``path``, interpolated as the trajectory file's waypoints
  are (:func:`interpolate_transforms`);
* ``function_points`` (P, 3): the observed points of F's part (world frame, float64);
* ``object_points`` (Q, 3) or ``None``: the points of the other object's part;
* ``options``: the relation's numbers (``margin``, ``by``), defaults filled in.

Energies are written to be about 1 at a violation of one length scale (:data:`LENGTH_SCALE`),
so one guidance scale fits them all. The shipped ones: :func:`clear`, :func:`above`,
:func:`upright`. An energy may carry a ``reach``, ``energy.reach(options) -> metres`` (clear's
is its margin): it promises to be 0 wherever every point of F's part is farther than that from
the other part's bounding box, and the guidance then skips, before interpolating any path, the
samples that cannot come that near (:meth:`GuidanceTerm.may_violate`).

**Guidance** (:class:`Guidance`). The composed sampler's state ``u`` (K, 2, 6) is noisy; the
energy is taken at its denoised estimate ``x0(u) = (u - sqrt(1 - abar_t) eps) / sqrt(abar_t)``
(``eps`` the composed noise prediction, held fixed), and the noise is moved along the energy's
gradient, as classifier guidance moves it along a classifier's log-likelihood:

    eps <- eps + scale * weight * sqrt(1 - abar_t) * grad_u E(x0(u))

so each step of any sampler built on the noise prediction (DDPM, DDIM) also descends the
energy, by an amount that shrinks with the noise level as the score's own scale does. A scale
(or every weight) of 0 leaves the noise, and so the samples, exactly unchanged.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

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
    "load_energy",
    "phase_fractions",
    "upright",
]

LENGTH_SCALE = 0.01  # m: an energy is ~1 at a violation of this size
PATH_FRACTIONS = 8  # fractions of the path where a ``path`` energy is evaluated
GUIDANCE_SCALE = 1.0  # the default scale of every analytic constraint's guidance
OBJECT_POINTS = 256  # at most this many points of the other object's part enter a distance
FUNCTION_POINTS = 64  # ... and of F's part


def phase_fractions(phase: str) -> Tensor:
    """The fractions (M,) of the path where an energy of ``phase`` is evaluated."""
    if phase == "start":
        return torch.zeros(1, dtype=torch.float64)
    if phase == "end":
        return torch.ones(1, dtype=torch.float64)
    if phase == "path":
        return torch.linspace(0.0, 1.0, PATH_FRACTIONS, dtype=torch.float64)
    raise CpmError(f"unknown phase '{phase}': expected start, end or path")


def interpolate_transforms(poses: Tensor, fractions: Tensor, centre: Tensor) -> Tensor:
    """Differentiable waypoints (K, M, 4, 4) between the key poses ``poses`` (K, 2, 4, 4), as
    the trajectory file's waypoints are placed (:func:`cpmlang.geometry.geodesic_path`)."""
    from cpmlang.geometry import geodesic_path

    return geodesic_path(poses, fractions, centre)


def _moved(transforms: Tensor, points: Tensor) -> Tensor:
    """``points`` (P, 3) moved by each transform: (K, M, P, 3)."""
    return torch.einsum("kmij,pj->kmpi", transforms[..., :3, :3], points) + transforms[..., None, :3, 3]


def clear(transforms: Tensor, function_points: Tensor, object_points: Tensor | None, options: dict) -> Tensor:
    """``clear(part(F), part(B)) margin M``: every point of F's part stays at least ``margin``
    from the other part's points. Energy: the mean over evaluated poses of the sum over F's
    points of ``(max(0, margin - d) / LENGTH_SCALE)^2``, ``d`` the distance to the nearest point
    of the other part."""
    if object_points is None:
        raise CpmError("clear needs a part of the other object")
    margin = float(options.get("margin", 0.01))
    with torch.no_grad():
        # Which of F's points are too close, and to which point of the other part, found without
        # the graph: only F's points inside the other part's box widened by the margin can be,
        # and the distance to the nearest point has the gradient of the distance to the part
        # (almost everywhere). Only those points then enter the graph, few once sampling is under way.
        moved = _moved(transforms.detach(), function_points).reshape(-1, 3)  # (K M P, 3)
        low, high = object_points.amin(dim=0) - margin, object_points.amax(dim=0) + margin
        near = ((moved >= low) & (moved <= high)).all(dim=-1).nonzero()[:, 0]
        nearest = torch.cdist(moved[near][None].float(), object_points[None].float())[0].argmin(dim=-1)
        close = (moved[near] - object_points[nearest]).norm(dim=-1) < margin
        near, nearest = near[close], nearest[close]
    num_poses, num_points = transforms.shape[1], len(function_points)
    sample, pose = near // (num_poses * num_points), near // num_points % num_poses
    points = function_points[near % num_points]
    chosen = transforms[sample, pose]  # (n, 4, 4)
    distance = ((chosen[:, :3, :3] @ points[:, :, None])[..., 0] + chosen[:, :3, 3] - object_points[nearest]).norm(dim=-1)
    violation = (torch.relu(margin - distance) / LENGTH_SCALE) ** 2
    return transforms.new_zeros(len(transforms)).index_add(0, sample, violation) / num_poses


clear.reach = lambda options: float(options.get("margin", 0.01))


def above(transforms: Tensor, function_points: Tensor, object_points: Tensor | None, options: dict) -> Tensor:
    """``above(part(F), part(A)) by H``: the lowest point of F's part is at least ``by`` higher
    than the highest point of the other part. Energy: ``(max(0, by - gap) / LENGTH_SCALE)^2``
    averaged over the evaluated poses."""
    if object_points is None:
        raise CpmError("above needs a part of the other object")
    height = float(options.get("by", 0.0))
    lowest = _moved(transforms, function_points)[..., 2].amin(dim=-1)  # (K, M)
    gap = lowest - object_points[:, 2].max()
    return ((torch.relu(height - gap) / LENGTH_SCALE) ** 2).mean(dim=-1)


def upright(transforms: Tensor, function_points: Tensor, object_points: Tensor | None, options: dict) -> Tensor:
    """``upright(part(F))``: F keeps the orientation it was observed in about the vertical (its
    observed up stays up; it may turn about the vertical). Energy: ``(1 - cos(tilt)) / (1 -
    cos(10 degrees))``, the tilt of the transform's rotation away from the vertical, averaged
    over the evaluated poses: 1 at a 10-degree tilt."""
    import math

    cosine = transforms[..., 2, 2]  # the vertical's image, projected on the vertical
    return ((1.0 - cosine) / (1.0 - math.cos(math.radians(10.0)))).mean(dim=-1)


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

    def __call__(self, poses: Tensor, centre: Tensor) -> Tensor:
        """The energy (K,) of world key poses ``poses`` (K, 2, 4, 4), differentiable."""
        transforms = interpolate_transforms(poses, self.fractions, centre)
        return self.energy(transforms, self.function_points, self.object_points, self.options)

    def may_violate(self, poses: Tensor, centre: Tensor) -> Tensor:
        """Which samples (K,) of world key poses (K, 2, 4, 4) can have a positive energy.

        Only an energy with a ``reach`` (module docstring) rules any out: F's part lies within
        its radius about the observed centre, which the path moves on a straight line, so a
        sample whose centre stays farther than radius + reach from the other part's bounding
        box at every evaluated fraction has energy exactly 0."""
        reach = getattr(self.energy, "reach", None)
        if reach is None or self.object_points is None:
            return torch.ones(len(poses), dtype=torch.bool)
        radius = (self.function_points - centre).norm(dim=-1).max()
        ends = poses[:, :, :3, :3] @ centre + poses[:, :, :3, 3]  # (K, 2, 3): the centre at start, end
        f = self.fractions.to(poses)[None, :, None]
        path = ends[:, :1] + f * (ends[:, 1:] - ends[:, :1])  # (K, M, 3)
        low, high = self.object_points.amin(dim=0), self.object_points.amax(dim=0)
        outside = torch.maximum(low - path, path - high).clamp(min=0.0).norm(dim=-1)  # distance to the box
        return (outside < radius + reach(self.options)).any(dim=-1)


class Guidance:
    """The analytic constraints of a run, as a correction of the composed noise (module docstring).

    Args:
        terms: the used analytic constraints.
        centre: (3,) F's observed centroid, about which the path turns.
        scale: the guidance scale (0: no guidance, exactly).
    """

    def __init__(self, terms: list[GuidanceTerm], centre: Tensor, scale: float = GUIDANCE_SCALE):
        self.terms = [term for term in terms if term.weight != 0]
        self.centre = centre.double()
        self.scale = float(scale)

    @property
    def active(self) -> bool:
        return bool(self.terms) and self.scale != 0

    def energy(self, poses: Tensor) -> Tensor:
        """The weighted energy (K,) of world key poses (K, 2, 4, 4)."""
        return sum(term.weight * term(poses, self.centre) for term in self.terms)

    def _energy_where_possible(self, poses: Tensor) -> Tensor:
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
        """The guided noise at state ``u`` (K, 2, 6) with composed noise ``eps`` and the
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
            energy = self._energy_where_possible(to_world((state - sigma * eps) / alpha_bar.sqrt()))
            if not bool((energy > 0).any()):
                return eps
            (gradient,) = torch.autograd.grad(energy.sum(), state)
        return eps + self.scale * sigma * torch.nan_to_num(gradient)
