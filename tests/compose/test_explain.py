"""``cpmlang run --explain``: the picture of each primitive alone beside the composition.

The primitives are tiny untrained models, so the test checks that the picture is drawn (with
its captions and legend), not what the samples look like.
"""

import pytest
import torch

from cpmlang.compose.explain import _caption, explain
from cpmlang.compose.pipeline import build_terms
from cpmlang.geometry import se3_exp
from cpmlang.lang import load_skill, select_constraints
from cpmlang.models.config import preset
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.io import LoadedPrimitive
from cpmlang.models.normalization import TangentNormalizer
from cpmlang.paths import REPO_ROOT
from cpmlang.sim import make_scene


def _primitive(seed: int, relation: str) -> LoadedPrimitive:
    torch.manual_seed(seed)
    config = preset("tiny")
    poses = se3_exp(0.3 * torch.randn(64, 2, 6, dtype=torch.float64))
    return LoadedPrimitive(
        PrimitiveDenoiser(config).eval(), TangentNormalizer.from_poses(poses), config.make_schedule(), config, relation, None
    )


@pytest.fixture(scope="module")
def pour():
    scene = make_scene("mug", "bowl", 0)
    graph = load_skill(REPO_ROOT / "skills/pour.cpm")
    used, _ = select_constraints(graph, scene.function.part_names, scene.anchor.part_names)
    primitives = {c.relation: _primitive(k, c.relation) for k, c in enumerate(used)}
    return scene, graph, used, build_terms(used, scene, primitives)


def test_explain_with_captions_and_legend_writes_a_png(tmp_path, pour):
    scene, graph, used, terms = pour
    out = tmp_path / "explain.png"
    explain(terms, scene, str(out), num_samples=2, sampler="ddim", steps=2, constraints=used, skill=graph.skill)
    assert out.stat().st_size > 10_000
    assert _caption(terms[0], used[0]) == "align(rim(F), rim(A))\nweight 1, sampled alone"


def test_explain_keeps_the_old_call(tmp_path, pour):
    scene, _, _, terms = pour
    out = tmp_path / "explain.png"
    explain(terms[:1], scene, str(out), num_samples=2, seed=1, sampler="ddim", steps=2)
    assert out.stat().st_size > 10_000


def test_explain_refuses_constraints_that_do_not_match_the_terms(tmp_path, pour):
    scene, _, used, terms = pour
    with pytest.raises(ValueError, match="2 constraints for 3 terms"):
        explain(terms, scene, str(tmp_path / "x.png"), num_samples=1, sampler="ddim", steps=1, constraints=used[:2])
