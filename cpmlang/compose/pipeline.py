"""``cpmlang run``: from a skill file and a scene to ranked trajectories (docs/formats.md, Trajectory file)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

import cpmlang
from cpmlang.compose.ranking import rank_samples
from cpmlang.compose.sampler import ComposedSampler, ConstraintTerm, centred_part_points
from cpmlang.errors import CpmError
from cpmlang.geometry import keypose_path, waypoint_fractions
from cpmlang.models.sampling import DEFAULT_SAMPLER, get_sampler

NUM_WAYPOINTS = 20  # of a two-key-pose trajectory; 19 more per further key pose (waypoint_fractions)


@dataclass
class RunResult:
    """What one call of :func:`run_skill` produced."""

    graph: object
    used: list
    dropped: list  # (constraint, reason)
    sampler: ComposedSampler
    poses: np.ndarray  # (K, N, 4, 4) world frame, best first
    rank_scores: np.ndarray  # (K,) lower is better
    seconds: float
    settings: dict = field(default_factory=dict)

    def waypoints(self, index: int, scene) -> np.ndarray:
        """Interpolated trajectory (W, 4, 4) of sample ``index`` through its key poses, every key
        pose one of the waypoints (W = 20 for two key poses, :func:`~cpmlang.geometry.waypoint_fractions`)."""
        centre = scene.function.points.astype(np.float64).mean(axis=0)
        fractions = waypoint_fractions(self.poses.shape[1], NUM_WAYPOINTS - 1)
        return keypose_path(self.poses[index], fractions, center=centre)


def load_primitives(relations, registry=None, keyposes: int = 2) -> dict:
    """Load the trained primitives for ``relations``; a clear error for one that is not trained.

    For a skill of ``keyposes`` N > 2, a primitive with an N-pose model
    (:meth:`cpmlang.registry.Registry.keyposes_model`; ``cpmlang train primitive NAME --data DIR``
    on N-pose demonstrations writes one) loads that one; else its two-pose model, which then
    constrains the start and end (:mod:`cpmlang.compose.sampler`)."""
    from cpmlang.models.io import load_primitive
    from cpmlang.registry import Registry

    registry = registry or Registry.discover()
    loaded = {}
    for relation in sorted(set(relations)):
        spec = registry.get(relation)
        if spec.is_analytic:  # an energy, loaded by build_guidance
            continue
        if not spec.is_trained:
            raise CpmError(
                f"primitive '{relation}' is not trained (no weights in {spec.directory}); "
                f"train it with `cpmlang train primitive {relation}`"
            )
        variant = registry.keyposes_model(relation, keyposes) if keyposes > 2 else None
        loaded[relation] = load_primitive(variant or spec.directory)
    return loaded


def build_terms(used, scene, primitives: dict, seed: int = 0) -> list[ConstraintTerm]:
    """One :class:`ConstraintTerm` per used learned constraint: its part clouds, centroids and model."""
    rng = np.random.default_rng(seed)
    terms = []
    for constraint in used:
        if constraint.is_analytic:
            continue
        primitive = primitives[constraint.relation]
        count = primitive.config.num_points
        anchor, anchor_centroid = centred_part_points(scene.anchor.part_points(constraint.anchor_part), count, rng)
        function, function_centroid = centred_part_points(scene.function.part_points(constraint.function_part), count, rng)
        terms.append(
            ConstraintTerm(
                constraint.relation, constraint.weight, primitive, anchor, function, anchor_centroid, function_centroid
            )
        )
    return terms


def build_guidance(
    used,
    scene,
    registry=None,
    scale: float | None = None,
    seed: int = 0,
    projection_steps: int | None = None,
    keyposes: int = 2,
):
    """The :class:`~cpmlang.compose.analytic.Guidance` of the used analytic constraints (``None``
    when there are none): each one's energy, phase and part points (at most
    :data:`~cpmlang.compose.analytic.FUNCTION_POINTS` of F's part and
    :data:`~cpmlang.compose.analytic.OBJECT_POINTS` of the other's)."""
    from cpmlang.compose import analytic
    from cpmlang.geometry.points import resample_indices
    from cpmlang.lang.graph import UNTIL, WHOLE
    from cpmlang.registry import Registry

    chosen = [c for c in used if c.is_analytic]
    if not chosen:
        return None
    registry = registry or Registry.discover()
    rng = np.random.default_rng(seed)

    def points(observation, part: str, most: int) -> torch.Tensor:
        cloud = (observation.points if part == WHOLE else observation.part_points(part)).astype(np.float64)
        if len(cloud) > most:
            cloud = cloud[np.sort(resample_indices(len(cloud), most, rng))]
        return torch.from_numpy(cloud)

    terms = []
    for constraint in chosen:
        spec = registry.get(constraint.relation)
        other = None
        if constraint.anchor_part:
            holder = scene.extras[constraint.object_role] if constraint.object_role else scene.anchor
            other = points(holder, constraint.anchor_part, analytic.OBJECT_POINTS)
        terms.append(
            analytic.GuidanceTerm(
                constraint.relation,
                constraint.weight,
                analytic.load_energy(spec.energy),
                analytic.phase_fractions(constraint.phase, dict(constraint.options).get(UNTIL, 1.0), keyposes),
                points(scene.function, constraint.function_part, analytic.FUNCTION_POINTS),
                other,
                dict(constraint.options),
            )
        )
    centre = torch.from_numpy(scene.function.points.astype(np.float64).mean(axis=0))
    return analytic.Guidance(
        terms,
        centre,
        analytic.GUIDANCE_SCALE if scale is None else scale,
        analytic.PROJECTION_STEPS if projection_steps is None else projection_steps,
    )


def select_for_scene(graph, scene):
    """:func:`cpmlang.lang.select_constraints` with the scene's objects: F, A and the extra
    objects bound to the skill's further roles by name (:class:`cpmlang.scene.Scene`)."""
    from cpmlang.lang import select_constraints

    extras = {role: scene.extras[role].part_names for role in graph.extra_roles if role in scene.extras}
    return select_constraints(graph, scene.function.part_names, scene.anchor.part_names, extras)


def run_skill(
    graph,
    scene,
    num_samples: int = 5,
    seed: int = 0,
    sampler: str = DEFAULT_SAMPLER,
    steps: int | None = None,
    naive: bool = False,
    primitives: dict | None = None,
    rank: bool = True,
    composition: str = "pullback",
    ranking: str = "start",
    guidance_scale: float | None = None,
    projection_steps: int | None = None,
) -> RunResult:
    """Sample ``num_samples`` trajectories of a compiled skill in a scene, best first.

    ``sampler`` names one of :data:`cpmlang.models.sampling.SAMPLERS` (or is a ``SamplerSpec``);
    ``steps`` replaces its step count. ``composition="sum"`` is the paper's direct sum (ablation); ``ranking`` is the contact
    term of :func:`cpmlang.compose.ranking.rank_samples` (``"start"`` or ``"path"``).
    ``guidance_scale`` scales the analytic constraints' guidance (default
    :data:`cpmlang.compose.analytic.GUIDANCE_SCALE`; 0 turns it off exactly) and
    ``projection_steps`` bounds the projection after sampling (default
    :data:`cpmlang.compose.analytic.PROJECTION_STEPS`; 0 turns it off).
    """
    used, dropped = select_for_scene(graph, scene)
    if all(c.is_analytic for c in used):
        raise CpmError(
            f"skill '{graph.skill}' uses only analytic relations on this scene: at least one learned primitive "
            "(align, tilt, ...) must propose the poses that the analytic ones guide"
        )
    registry = None
    if primitives is None or any(c.is_analytic for c in used):  # the specs, read once
        from cpmlang.registry import Registry

        registry = Registry.discover()
    keyposes = getattr(graph, "keyposes", 2)
    primitives = primitives or load_primitives([c.relation for c in used if not c.is_analytic], registry, keyposes)
    torch.manual_seed(seed)
    start = time.perf_counter()
    spec = get_sampler(sampler, steps)
    guidance = build_guidance(
        used, scene, registry, scale=guidance_scale, seed=seed, projection_steps=projection_steps, keyposes=keyposes
    )
    centre = torch.from_numpy(scene.function.points.astype(np.float64).mean(axis=0))
    composed = ComposedSampler(
        build_terms(used, scene, primitives, seed), composition=composition, guidance=guidance, keyposes=keyposes, centre=centre
    )
    poses = composed.sample(num_samples * spec.oversample, seed=seed, sampler=spec, naive=naive)
    if guidance is not None:
        poses = guidance.project(poses)
    if rank or spec.oversample > 1:  # an oversampling sampler keeps the best ranked
        order, scores = rank_samples(composed, poses, scene.function.points, scene.anchor.points, seed=seed, contact=ranking)
        if guidance is not None and guidance.enabled:
            # Samples that break an analytic relation (F touching B) go after those that keep
            # them all, each group in the learned ranking's order.
            with torch.no_grad():
                breaks = (guidance.energy(poses.double()) > 0).numpy()
            order = np.array(sorted(order, key=lambda k: bool(breaks[k])))
        order = order[:num_samples]
    else:
        order, scores = np.arange(num_samples), np.zeros(num_samples)
    seconds = time.perf_counter() - start
    return RunResult(
        graph,
        used,
        dropped,
        composed,
        poses.numpy()[order],
        scores[order],
        seconds,
        {"name": spec.name, "steps": spec.steps or composed.schedule.num_steps, "seed": seed},
    )


def primitive_provenance(primitive) -> dict:
    """``{"name", "sha256", "directory"}`` of a loaded primitive, for the trajectory file.

    The sha256 is the one its ``config.json`` records for its weights (``weights.sha256``,
    checked when it was loaded); without one, the weights file's own.
    """
    from cpmlang.files import file_sha256
    from cpmlang.models.io import WEIGHTS_NAME

    directory = Path(primitive.directory).resolve()
    weights = (primitive.info or {}).get("weights")
    sha256 = weights.get("sha256") if isinstance(weights, dict) else None
    if not isinstance(sha256, str) or not sha256:
        sha256 = file_sha256(directory / WEIGHTS_NAME)
    return {"name": str(primitive.relation), "sha256": sha256, "directory": str(directory)}


def trajectory_document(result: RunResult, scene, skill_file: str, scene_file: str) -> dict:
    """The trajectory file's content (docs/formats.md, Trajectory file; format_version 2)."""
    from cpmlang.lang.graph import selection_records
    from cpmlang.trajectory import FORMAT_VERSION

    constraints = selection_records(result.graph, result.used, result.dropped)
    samples = [
        {"rank": k, "poses": result.poses[k].tolist(), "waypoints": result.waypoints(k, scene).tolist()}
        for k in range(len(result.poses))
    ]
    used = {}
    for term in result.sampler.terms:  # one entry per primitive, however many constraints use it
        used.setdefault(term.relation, term.primitive)
    return {
        "format_version": FORMAT_VERSION,
        "cpmlang_version": cpmlang.__version__,
        "skill": result.graph.skill,
        "skill_file": str(skill_file),
        "scene": str(scene_file),
        "constraints": constraints,
        "sampler": result.settings,
        "primitives": [primitive_provenance(used[name]) for name in sorted(used)],
        "samples": samples,
    }


def default_output(skill_file: str) -> Path:
    return Path(Path(skill_file).stem + "-traj.json")
