"""Analytic relations: energies against finite differences, the waypoints they see, guidance."""

import numpy as np
import pytest
import torch
from sampler_testkit import _primitive, _term

from cpmlang.compose import analytic
from cpmlang.compose.sampler import ComposedSampler
from cpmlang.geometry import interpolate, se3_exp


def _poses(seed: int, count: int = 3) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    xi = torch.randn(count, 2, 6, generator=generator, dtype=torch.float64)
    xi[..., :3] *= 0.05  # translations of a few cm
    return se3_exp(xi)


def test_waypoints_match_the_trajectory_files():
    poses, centre = _poses(0), torch.tensor([0.1, -0.2, 0.05], dtype=torch.float64)
    fractions = torch.linspace(0, 1, 6, dtype=torch.float64)
    batched = analytic.interpolate_transforms(poses, fractions, centre)
    for k in range(len(poses)):
        expected = interpolate(poses[k, 0].numpy(), poses[k, 1].numpy(), fractions.numpy(), center=centre.numpy())
        np.testing.assert_allclose(batched[k].numpy(), expected, atol=1e-12)


def _energy_of_tangent(term, xi, centre):
    return term(se3_exp(xi), centre).sum()


@pytest.mark.parametrize(
    "relation,options,phase",
    [("clear", {"margin": 0.05}, "path"), ("above", {"by": 0.1}, "start"), ("upright", {}, "end"), ("level", {}, "path")],
)
def test_energy_gradient_matches_finite_differences(relation, options, phase):
    generator = torch.Generator().manual_seed(1)
    function_points = 0.03 * torch.randn(40, 3, generator=generator, dtype=torch.float64)
    object_points = 0.03 * torch.randn(60, 3, generator=generator, dtype=torch.float64) + torch.tensor([0.02, 0.0, 0.01])
    term = analytic.GuidanceTerm(
        relation,
        1.0,
        getattr(analytic, relation),
        analytic.phase_fractions(phase),
        function_points,
        None if relation in ("upright", "level") else object_points,
        options,
    )
    centre = function_points.mean(dim=0)
    xi = 0.3 * torch.randn(3, 2, 6, generator=generator, dtype=torch.float64)
    xi[..., :3] *= 0.1
    value = _energy_of_tangent(term, xi, centre)
    assert value > 0  # the test poses violate the relation, so the gradient is not trivially 0
    state = xi.clone().requires_grad_(True)
    (gradient,) = torch.autograd.grad(_energy_of_tangent(term, state, centre), state)
    step = 1e-6
    numeric = torch.zeros_like(xi)
    for index in np.ndindex(*xi.shape):
        plus, minus = xi.clone(), xi.clone()
        plus[index] += step
        minus[index] -= step
        numeric[index] = (_energy_of_tangent(term, plus, centre) - _energy_of_tangent(term, minus, centre)) / (2 * step)
    torch.testing.assert_close(gradient, numeric, atol=1e-4 * max(1.0, float(numeric.abs().max())), rtol=1e-4)


def test_reach_rules_out_only_samples_whose_clear_energy_is_zero():
    generator = torch.Generator().manual_seed(4)
    function_points = 0.03 * torch.randn(40, 3, generator=generator, dtype=torch.float64)
    object_points = 0.03 * torch.randn(60, 3, generator=generator, dtype=torch.float64)
    term = analytic.GuidanceTerm(
        "clear", 1.0, analytic.clear, analytic.phase_fractions("path"), function_points, object_points, {"margin": 0.02}
    )
    centre = function_points.mean(dim=0)
    xi = torch.randn(64, 2, 6, generator=generator, dtype=torch.float64)
    xi[..., :3] *= 0.15  # some paths pass the other part, some stay far from it
    poses = se3_exp(xi)
    possible, energy = term.may_violate(poses, centre), term(poses, centre)
    assert bool((energy[~possible] == 0).all())  # ruled out: exactly zero
    assert bool((~possible).any()) and bool((energy[possible] > 0).any())  # the test means something


def _sphere(radius: float, count: int = 200) -> torch.Tensor:
    generator = torch.Generator().manual_seed(7)
    directions = torch.randn(count, 3, generator=generator, dtype=torch.float64)
    return radius * directions / directions.norm(dim=-1, keepdim=True)


def test_clear_takes_the_other_part_as_a_solid():
    shell = _sphere(0.05)  # a hollow ball's surface: its centre is 5 cm from every point
    term = analytic.GuidanceTerm(
        "clear",
        1.0,
        analytic.clear,
        analytic.phase_fractions("start"),
        torch.zeros(1, 3, dtype=torch.float64),
        shell,
        {"margin": 0.02},
    )
    poses = torch.eye(4, dtype=torch.float64).repeat(2, 2, 1, 1)
    poses[1, :, 0, 3] = 0.08  # 3 cm outside the ball: clear by more than the margin
    energy = term(poses, torch.zeros(3, dtype=torch.float64))
    assert float(energy[0]) > 40  # inside the solid: 7 cm short of the margin, (7 cm / 1 cm)^2 = 49
    assert float(energy[1]) == 0.0


def test_projection_moves_breakers_out_and_keepers_not_at_all():
    generator = torch.Generator().manual_seed(8)
    function_points = 0.02 * torch.randn(30, 3, generator=generator, dtype=torch.float64)
    term = analytic.GuidanceTerm(
        "clear", 1.0, analytic.clear, analytic.phase_fractions("path"), function_points, _sphere(0.04), {"margin": 0.01}
    )
    guidance = analytic.Guidance([term], function_points.mean(dim=0), 1.0)
    poses = torch.eye(4, dtype=torch.float64).repeat(4, 2, 1, 1)
    poses[:, :, 0, 3] = torch.tensor([0.06, 0.07, 0.2, 0.3], dtype=torch.float64)[:, None]  # the first two graze the ball
    before = guidance.energy(poses)
    assert bool((before[:2] > 0).all()) and bool((before[2:] == 0).all())
    projected = guidance.project(poses)
    assert bool((guidance.energy(projected) == 0).all())
    torch.testing.assert_close(projected[2:], poses[2:], atol=0, rtol=0)
    centre = guidance.centre
    moved = (projected[:2, :, :3, :3] @ centre + projected[:2, :, :3, 3]) - (poses[:2, :, :3, :3] @ centre + poses[:2, :, :3, 3])
    assert float(moved.norm(dim=-1).max()) <= analytic.PROJECTION_STEPS * analytic.PROJECTION_STEP + 1e-9  # F's centre


def _guidance(scale: float, weight: float = 1.0) -> analytic.Guidance:
    generator = torch.Generator().manual_seed(5)
    term = analytic.GuidanceTerm(
        "above",
        weight,
        analytic.above,
        analytic.phase_fractions("start"),
        0.03 * torch.randn(30, 3, generator=generator, dtype=torch.float64),
        0.03 * torch.randn(30, 3, generator=generator, dtype=torch.float64),
        {"by": 0.2},
    )
    return analytic.Guidance([term], torch.zeros(3, dtype=torch.float64), scale)


def test_zero_guidance_leaves_the_samples_exactly():
    primitive = _primitive(0, "align")
    term = _term(primitive, seed=3)
    plain = ComposedSampler([term]).sample(4, seed=2, steps=6)
    for guidance in (_guidance(0.0), _guidance(5.0, weight=0.0)):
        assert not guidance.active
        guided = ComposedSampler([term], guidance=guidance).sample(4, seed=2, steps=6)
        torch.testing.assert_close(guided, plain, atol=0, rtol=0)


def test_guidance_lowers_the_energy():
    primitive = _primitive(0, "align")
    term = _term(primitive, seed=3)
    guidance = _guidance(1.0)
    plain = ComposedSampler([term]).sample(16, seed=2, steps=10)
    guided = ComposedSampler([term], guidance=_guidance(1.0)).sample(16, seed=2, steps=10)
    assert float(guidance.energy(guided).mean()) < 0.5 * float(guidance.energy(plain).mean())


@pytest.mark.slow  # the shipped primitives on a rendered three-object scene (~10 s)
def test_run_ranks_samples_that_keep_the_analytic_relations_first():
    from cpmlang.compose.pipeline import run_skill
    from cpmlang.lang import load_skill
    from cpmlang.paths import skills_dir
    from cpmlang.sim import make_scene

    scene = make_scene("pan", "mug", 870002, obstacle="wine_glass")
    both = False  # some seed gives keepers and breakers (which one moves with round-off)
    for seed in range(2, 14):
        result = run_skill(
            load_skill(str(skills_dir() / "pour_past.cpm")), scene, 8, seed=seed, guidance_scale=10.0, projection_steps=0
        )
        assert result.sampler.guidance is not None and result.sampler.guidance.active
        breaks = (result.sampler.guidance.energy(torch.from_numpy(result.poses)) > 0).tolist()
        assert breaks == sorted(breaks)  # keepers first
        both = False in breaks and True in breaks
        if both:
            break
    assert both
    plain = run_skill(load_skill(str(skills_dir() / "pour_past.cpm")), scene, 8, seed=1, guidance_scale=0.0)
    assert plain.sampler.guidance is None or not plain.sampler.guidance.active


def test_specs_written_before_the_energies_module_still_load():
    old, new = analytic.load_energy("cpmlang.compose.analytic:clear"), analytic.load_energy("cpmlang.compose.energies:clear")
    assert old is new and new.prepare is analytic.solid_hull


def test_a_flat_part_still_makes_a_solid():
    generator = torch.Generator().manual_seed(9)
    flat = torch.randn(50, 3, generator=generator, dtype=torch.float64) * torch.tensor([0.05, 0.05, 0.0], dtype=torch.float64)
    solid = analytic.solid_hull(flat)  # coplanar points: Qhull joggles them into a thin solid
    assert solid.planes.shape[1] == 4 and bool(torch.isfinite(solid.planes).all())
    above, on = torch.tensor([[0.0, 0.0, 0.1]], dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64)
    distance = lambda p: float((p @ solid.planes[:, :3].T + solid.planes[:, 3]).amax())  # noqa: E731
    assert distance(on) < 1e-6 and distance(above) > 0.08  # inside (on the plane); 10 cm above it
