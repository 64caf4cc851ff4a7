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
from cpmlang.geometry import interpolate
from cpmlang.models.sampling import DEFAULT_SAMPLER, get_sampler

NUM_WAYPOINTS = 20


@dataclass
class RunResult:
    """What one call of :func:`run_skill` produced."""

    graph: object
    used: list
    dropped: list  # (constraint, reason)
    sampler: ComposedSampler
    poses: np.ndarray  # (K, 2, 4, 4) world frame, best first
    rank_scores: np.ndarray  # (K,) lower is better
    seconds: float
    settings: dict = field(default_factory=dict)

    def waypoints(self, index: int, scene) -> np.ndarray:
        """Interpolated trajectory (NUM_WAYPOINTS, 4, 4) of sample ``index``."""
        centre = scene.function.points.astype(np.float64).mean(axis=0)
        return interpolate(self.poses[index, 0], self.poses[index, 1], np.linspace(0, 1, NUM_WAYPOINTS), center=centre)


def load_primitives(relations, registry=None) -> dict:
    """Load the trained primitives for ``relations``; a clear error for one that is not trained."""
    from cpmlang.models.io import load_primitive
    from cpmlang.registry import Registry

    registry = registry or Registry.discover()
    loaded = {}
    for relation in sorted(set(relations)):
        spec = registry.get(relation)
        if not spec.is_trained:
            raise CpmError(
                f"primitive '{relation}' is not trained (no weights in {spec.directory}); "
                f"train it with `cpmlang train primitive {relation}`"
            )
        loaded[relation] = load_primitive(spec.directory)
    return loaded


def build_terms(used, scene, primitives: dict, seed: int = 0) -> list[ConstraintTerm]:
    """One :class:`ConstraintTerm` per used constraint: its part clouds, centroids and model."""
    rng = np.random.default_rng(seed)
    terms = []
    for constraint in used:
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
) -> RunResult:
    """Sample ``num_samples`` trajectories of a compiled skill in a scene, best first.

    ``sampler`` names one of :data:`cpmlang.models.sampling.SAMPLERS` (or is a ``SamplerSpec``);
    ``steps`` replaces its step count. ``composition="sum"`` is the paper's direct sum (ablation); ``ranking`` is the contact
    term of :func:`cpmlang.compose.ranking.rank_samples` (``"start"`` or ``"path"``).
    """
    from cpmlang.lang import select_constraints

    used, dropped = select_constraints(graph, scene.function.part_names, scene.anchor.part_names)
    primitives = primitives or load_primitives([c.relation for c in used])
    torch.manual_seed(seed)
    start = time.perf_counter()
    spec = get_sampler(sampler, steps)
    composed = ComposedSampler(build_terms(used, scene, primitives, seed), composition=composition)
    poses = composed.sample(num_samples * spec.oversample, seed=seed, sampler=spec, naive=naive)
    if rank or spec.oversample > 1:  # an oversampling sampler keeps the best ranked
        order, scores = rank_samples(composed, poses, scene.function.points, scene.anchor.points, seed=seed, contact=ranking)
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
