"""Tiny random primitives and constraint terms for the composed sampler's tests (imported as
``sampler_testkit``: pytest puts a test file's folder on the path, tests/compose having no __init__)."""

import torch

from cpmlang.compose.sampler import ConstraintTerm
from cpmlang.geometry import se3_exp
from cpmlang.models.config import preset
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.io import LoadedPrimitive
from cpmlang.models.normalization import TangentNormalizer


def _primitive(seed: int, relation: str = "align", num_poses: int = 2) -> LoadedPrimitive:
    torch.manual_seed(seed)
    config = preset("tiny").replace(num_poses=num_poses)
    poses = se3_exp(0.3 * torch.randn(64, num_poses, 6, dtype=torch.float64))
    return LoadedPrimitive(
        denoiser=PrimitiveDenoiser(config).eval(),
        normalizer=TangentNormalizer.from_poses(poses),
        schedule=config.make_schedule(),
        config=config,
        relation=relation,
        directory=None,
    )


def _term(primitive, seed: int, weight: float = 1.0) -> ConstraintTerm:
    generator = torch.Generator().manual_seed(seed)
    points = lambda: 0.03 * torch.randn(primitive.config.num_points, 3, generator=generator)  # noqa: E731
    return ConstraintTerm(
        primitive.relation,
        weight,
        primitive,
        points(),
        points(),
        0.1 * torch.randn(3, generator=generator, dtype=torch.float64),
        0.1 * torch.randn(3, generator=generator, dtype=torch.float64),
    )
