"""More than two key poses: the composed sampler with two-pose and N-pose primitives, the
phases and paths the analytic relations see, and a whole run of a ``keyposes 3`` skill."""

import numpy as np
import pytest
import torch
from sampler_testkit import _primitive, _term

from cpmlang.compose import analytic
from cpmlang.compose.sampler import ComposedSampler
from cpmlang.errors import CpmError
from cpmlang.geometry import geodesic_path, interpolate, keypose_path, se3_exp, waypoint_fractions

CENTRE = torch.tensor([0.01, -0.02, 0.03], dtype=torch.float64)


def test_two_pose_primitives_in_a_three_pose_skill_put_the_middle_on_the_geodesic():
    terms = [_term(_primitive(0), 0), _term(_primitive(1, "tilt"), 1)]
    two = ComposedSampler(terms).sample(4, seed=3, steps=5)
    sampler = ComposedSampler(terms, keyposes=3, centre=CENTRE)
    three = sampler.sample(4, seed=3, steps=5)
    assert sampler.diffused == 2 and three.shape == (4, 3, 4, 4)
    torch.testing.assert_close(three[:, [0, 2]], two, atol=0, rtol=0)  # the same start and end, exactly
    middle = geodesic_path(two, torch.tensor([0.5], dtype=torch.float64), CENTRE)[:, 0]
    torch.testing.assert_close(three[:, 1], middle, atol=1e-12, rtol=0)
    # ranking reads the start and end back
    torch.testing.assert_close(sampler.to_state(three), ComposedSampler(terms).to_state(two), atol=1e-9, rtol=0)


@pytest.mark.parametrize("composition", ["pullback", "ratio"])
def test_a_three_pose_primitive_composes_with_a_two_pose_one_exactly(composition):
    two, three = _term(_primitive(0), 0), _term(_primitive(2, "tilt", num_poses=3), 2)
    sampler = ComposedSampler([two, three], composition=composition, keyposes=3)
    assert sampler.reference is three and sampler.diffused == 3  # the reference models every key pose
    u = torch.randn(5, 3, 6, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    sampler._prepare()
    closed, _ = sampler.composed_noise(u, 50)
    oracle, _ = sampler.composed_noise_autograd(u, 50)
    torch.testing.assert_close(closed, oracle, atol=1e-9, rtol=0)
    # the two-pose primitive reads and scores the start and end only: the middle's noise is
    # the three-pose primitive's alone, the start's is not
    single = ComposedSampler([three], composition=composition)
    single._prepare()
    alone, _ = single.composed_noise(u, 50)
    if composition == "pullback":
        torch.testing.assert_close(closed[:, 1], alone[:, 1], atol=1e-12, rtol=0)
    assert not torch.allclose(closed[:, 0], alone[:, 0])
    poses = sampler.sample(3, seed=1, steps=4)
    assert poses.shape == (3, 3, 4, 4) and sampler.denoising_error(poses, 10).shape == (3,)


def test_primitives_of_another_number_of_key_poses_are_refused():
    three = _term(_primitive(2, "tilt", num_poses=3), 2)
    with pytest.raises(CpmError, match="2 or 4 key poses; 'tilt' models another number"):
        ComposedSampler([three], keyposes=4)
    with pytest.raises(CpmError, match="centre"):
        ComposedSampler([_term(_primitive(0), 0)], keyposes=3)


def test_the_path_goes_through_every_key_pose():
    generator = torch.Generator().manual_seed(0)
    xi = torch.randn(3, 6, generator=generator, dtype=torch.float64)
    keys = se3_exp(xi).numpy()
    fractions = waypoint_fractions(3)
    path = keypose_path(keys, fractions, center=CENTRE.numpy())
    assert len(fractions) == 39 and np.array_equal(path[[0, 19, 38]], keys)
    for k in range(2):  # each segment is the two-pose geodesic between its key poses
        segment = interpolate(keys[k], keys[k + 1], np.linspace(0, 1, 20), center=CENTRE.numpy())
        np.testing.assert_allclose(path[19 * k : 19 * k + 20], segment, atol=1e-12)


def test_phases_of_three_key_poses():
    np.testing.assert_array_equal(analytic.phase_fractions("middle", keyposes=3).numpy(), [0.5])
    np.testing.assert_allclose(analytic.phase_fractions("middle", keyposes=4).numpy(), [1 / 3, 2 / 3], atol=1e-15)
    path = analytic.phase_fractions("path", keyposes=3)
    assert len(path) == 2 * analytic.PATH_FRACTIONS - 1 and 0.5 in path.tolist()
    with pytest.raises(CpmError, match="keyposes 3"):
        analytic.phase_fractions("middle", keyposes=2)


def test_projection_at_the_middle_moves_the_middle_only():
    generator = torch.Generator().manual_seed(5)
    term = analytic.GuidanceTerm(
        "above",
        1.0,
        analytic.above,
        analytic.phase_fractions("middle", keyposes=3),
        0.005 * torch.randn(30, 3, generator=generator, dtype=torch.float64),
        0.005 * torch.randn(30, 3, generator=generator, dtype=torch.float64),
        {"by": 0.03},
    )
    guidance = analytic.Guidance([term], torch.zeros(3, dtype=torch.float64), 0.0)
    poses = torch.eye(4, dtype=torch.float64).repeat(2, 3, 1, 1)
    poses[1, 1, 2, 3] = 0.3  # the second sample's middle is already high
    assert bool(guidance.energy(poses)[0] > 0) and float(guidance.energy(poses)[1]) == 0.0
    projected = guidance.project(poses)
    assert float(guidance.energy(projected).max()) == 0.0
    torch.testing.assert_close(projected[:, [0, 2]], poses[:, [0, 2]], atol=0, rtol=0)
    torch.testing.assert_close(projected[1], poses[1], atol=0, rtol=0)
    assert float(projected[0, 1, 2, 3]) > 0.03  # lifted


def test_may_violate_follows_the_path_through_the_middle():
    # F's centre goes from x = -1 up over a box at the origin and down to x = +1: a straight
    # path would pass through the box, the path through a high middle key pose does not.
    box = torch.cartesian_prod(
        *[torch.tensor([-0.05, 0.05], dtype=torch.float64)] * 2, torch.tensor([0.0, 0.1], dtype=torch.float64)
    )
    function_points = 0.01 * torch.randn(20, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    fractions = analytic.phase_fractions("path", keyposes=3)
    term = analytic.GuidanceTerm("clear", 1.0, analytic.clear, fractions, function_points, box, {"margin": 0.01})
    poses = torch.eye(4, dtype=torch.float64).repeat(2, 3, 1, 1)
    poses[:, 0, 0, 3], poses[:, 2, 0, 3] = -1.0, 1.0
    poses[0, 1, 2, 3] = 1.0  # a high middle
    possible = term.may_violate(poses, function_points.mean(dim=0))
    assert possible.tolist() == [False, True]
    assert float(term(poses, function_points.mean(dim=0))[0]) == 0.0


def test_two_pose_denoisers_are_stacked_apart_from_a_three_pose_one():
    terms = [_term(_primitive(0), 0), _term(_primitive(2, "tilt", num_poses=3), 2), _term(_primitive(1, "facing_up"), 1)]
    sampler = ComposedSampler(terms, keyposes=3)
    sampler._prepare()
    assert [group for group, _ in sampler._stacked] == [[1, 2]]  # the two-pose pair; the reference alone
    u = torch.randn(4, 3, 6, generator=torch.Generator().manual_seed(7), dtype=torch.float64)
    _, others = sampler._constraint_tangents(u)
    inputs = [u] + [sampler._read(j, others[j - 1]) for j in range(1, 3)]
    stacked = sampler._predict_all(inputs, 30)
    for index, z in enumerate(inputs):
        torch.testing.assert_close(stacked[index], sampler._predict(index, z, 30, naive=False).double(), atol=1e-5, rtol=1e-5)


def test_a_denoiser_that_cannot_be_stacked_runs_alone():
    terms = [_term(_primitive(0), 0), _term(_primitive(1, "tilt"), 1)]
    terms[0].primitive.denoiser.train()  # a module in training mode is never stacked
    sampler = ComposedSampler(terms)
    sampler._prepare()
    assert sampler._stacked == []
    terms[0].primitive.denoiser.eval()
