"""Every registered method: builds, trains a step, samples rigid (K, 2, 4, 4) poses, reloads
exactly; and the pieces the baselines add (6D poses, Kabsch, masked encoders, the sampling
loop, the training-time composed objective)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cpmlang.baselines import build_method, method_names
from cpmlang.errors import CpmError

pytestmark = pytest.mark.slow  # trains every baseline method for real; `-m "not slow"` skips it

# Every registered method, so a new one is tested without editing this file; the parametrised
# `primitive` once per task (align is a pour relation, touch a safe_place one).
METHODS = [m for name in method_names() for m in (["primitive:align", "primitive:touch"] if name == "primitive" else [name])]


def _task(name: str) -> str:
    return "pour" if name == "primitive:align" else "safe_place"


def _assert_rigid(poses: np.ndarray, samples: int) -> None:
    assert poses.shape == (samples, 2, 4, 4) and poses.dtype == np.float64
    R = poses[..., :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-6)
    assert (np.linalg.det(R) > 0).all()
    np.testing.assert_allclose(poses[..., 3, :], np.broadcast_to([0, 0, 0, 1], poses[..., 3, :].shape))


def test_registry_lists_every_method_and_suggests_names():
    assert {
        "cpm",
        "primitive",
        "cpm_6d",
        "cpm_object_frames",
        "cpm_train_composed",
        "pc_ddpm",
        "part_aware_pc_ddpm",
        "transformer_bc",
        "taxpose",
    } <= set(method_names())
    with pytest.raises(CpmError, match="did you mean 'taxpose'"):
        build_method("taxpos")
    with pytest.raises(CpmError, match="primitive:<relation>"):
        build_method("primitive")
    with pytest.raises(CpmError, match="takes no parameter"):
        build_method("pc_ddpm:x")


@pytest.mark.parametrize("name", METHODS)
def test_method_trains_samples_and_reloads(name, smoke_data, tmp_path):
    """One training step, then K = 3 rigid samples; the reloaded artifacts sample the same."""
    from cpmlang.baselines.data import split_demonstrations
    from cpmlang.models.config import preset

    task = _task(name)
    method = build_method(name, sampler="ddim", sampler_steps=3)
    artifacts = method.train(smoke_data, "instance", task, preset("tiny"), tmp_path, max_steps=1)
    assert (artifacts / "method.json").is_file()
    scene = split_demonstrations(smoke_data, task, "instance")["train"][0].to_scene()
    assert method.applicable(scene)
    poses = method.sample(scene, 3, seed=5)
    _assert_rigid(poses, 3)
    again = build_method(name, sampler="ddim", sampler_steps=3).load(artifacts).sample(scene, 3, seed=5)
    np.testing.assert_allclose(again, poses, atol=1e-5)


def test_replay_returns_training_poses_in_the_scenes_object_frames(smoke_data, tmp_path):
    """Replayed on a training demonstration's own scene, a replayed pose is one of the
    training demonstrations' poses; the one drawn from that demonstration is its own pose."""
    from cpmlang.baselines.data import split_demonstrations
    from cpmlang.models.config import preset

    method = build_method("replay")
    method.train(smoke_data, "instance", "pour", preset("tiny"), tmp_path)
    train = split_demonstrations(smoke_data, "pour", "instance")["train"]
    assert len(method.poses) == len(train)
    demo = train[0]
    poses = method.sample(demo.to_scene(), 64, seed=0)
    _assert_rigid(poses, 64)
    # With 64 draws (seeded) from a handful of training poses, demo 0's own is among them and
    # maps back to its world-frame poses exactly.
    assert min(np.abs(p - demo.poses).max() for p in poses) < 1e-6


def test_six_d_vectors_round_trip_and_gram_schmidt_is_rigid():
    from cpmlang.baselines.rotation6d import pose_to_vector, vector_to_pose
    from cpmlang.geometry import se3_exp

    poses = se3_exp(torch.randn(7, 6, dtype=torch.float64))
    torch.testing.assert_close(vector_to_pose(pose_to_vector(poses)), poses)
    rigid = vector_to_pose(torch.randn(5, 9, dtype=torch.float64))
    R = rigid[..., :3, :3]
    torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(5, 3, 3))
    assert (torch.det(R) > 0).all()


def test_weighted_kabsch_recovers_a_pose_and_ignores_zero_weights():
    from cpmlang.baselines.taxpose import weighted_kabsch
    from cpmlang.geometry import se3_exp

    truth = se3_exp(torch.tensor([[0.1, -0.2, 0.05, 0.3, -1.0, 2.0]], dtype=torch.float64))
    source = torch.randn(1, 40, 3, dtype=torch.float64)
    target = source @ truth[:, :3, :3].transpose(1, 2) + truth[:, None, :3, 3]
    target[:, :5] += 10.0  # outliers, given zero weight
    weights = torch.ones(1, 40, dtype=torch.float64)
    weights[:, :5] = 0
    torch.testing.assert_close(weighted_kabsch(source, target, weights), truth)


def test_masked_encoders_read_masks():
    from cpmlang.models.encoders import build_encoder

    points = torch.randn(2, 32, 9)
    for name, options in (
        ("masked_pointnet", {"widths": [8, 16]}),
        ("masked_pct", {"widths": [8, 8, 16], "centres": [16, 8], "neighbours": [4, 4], "attention_layers": 1, "fuse_dim": 16}),
    ):
        encoder = build_encoder(name, 12, mask_channels=6, **options).eval()
        features = encoder(points)
        assert features.shape == (2, 12)
        flipped = points.clone()
        flipped[..., 3:] = 1 - flipped[..., 3:]
        assert not torch.allclose(encoder(flipped), features)  # the masks matter
        with pytest.raises(ValueError):
            encoder(points[..., :3])


def test_training_time_composition_of_one_constraint_is_the_primitive_objective():
    """With one constraint J = I, so the composed loss is exactly PrimitiveModule's."""
    from cpmlang.baselines.train_composed import JointModule
    from cpmlang.geometry import se3_exp, se3_log
    from cpmlang.models.config import preset
    from cpmlang.models.module import PrimitiveModule
    from cpmlang.models.normalization import TangentNormalizer

    config = preset("tiny")
    normalizer = TangentNormalizer.from_poses(se3_exp(0.1 * torch.randn(20, 2, 6, dtype=torch.float64)))
    joint = JointModule(
        config.to_dict(), ["align"], [1.0], [normalizer.mean.tolist()], [normalizer.std.tolist()], list(normalizer.min_std)
    )
    single = PrimitiveModule.from_parts(config, normalizer, "align")
    single.denoiser.load_state_dict(joint.denoisers["align"].state_dict())
    xi = se3_log(se3_exp(0.1 * torch.randn(4, 2, 6, dtype=torch.float64)))
    batch = {
        "anchor_points_0": torch.randn(4, 32, 3) * 0.05,
        "function_points_0": torch.randn(4, 32, 3) * 0.05,
        "present_0": torch.ones(4),
        "xi": xi.float(),
    }
    ours = joint.loss(batch, torch.Generator().manual_seed(3))
    theirs = single.diffusion_loss(
        {"anchor_points": batch["anchor_points_0"], "function_points": batch["function_points_0"], "xi": xi.float()},
        torch.Generator().manual_seed(3),
    )
    torch.testing.assert_close(ours, theirs, atol=1e-5, rtol=1e-4)
    ours.backward()  # differentiable in the networks' parameters through J^T
    assert all(p.grad is not None for p in joint.denoisers["align"].head.parameters())


def test_taxpose_embedding_sees_neighbourhoods_and_ignores_point_order():
    """The DGCNN-style embedding: per-point features that follow a permutation of the points,
    and that change when only a point's nearest neighbour moves."""
    from cpmlang.baselines.taxpose import DGCNNEmbedding, PointEmbedding

    torch.manual_seed(0)
    embedding = DGCNNEmbedding([8, 16], 12, neighbours=4).eval()
    points = torch.randn(2, 32, 3)
    order = torch.randperm(32)
    with torch.no_grad():
        features = embedding(points)
        torch.testing.assert_close(embedding(points[:, order]), features[:, order], atol=1e-5, rtol=0)
        moved = points.clone()
        nearest = torch.cdist(points[:1, :1], points[:1]).topk(2, largest=False).indices[0, 0, 1]
        moved[0, nearest] += 0.3  # point 0's nearest neighbour moves; point 0 does not
        assert (embedding(moved)[0, 0] - features[0, 0]).abs().max() > 1e-4
        pointnet = PointEmbedding([8, 16], 12).eval()
        assert pointnet(points).shape == features.shape == (2, 32, 12)


def test_taxpose_edge_convolution_equals_its_per_edge_definition_in_value_and_gradient():
    """``max_j ReLU(W [x_i, x_j - x_i] + b)``, computed without a product per edge, against the
    definition applied to every edge: the same features and the same weight gradients."""
    from cpmlang.baselines.taxpose import DGCNNEmbedding
    from cpmlang.models.encoders import index_points, neighbour_graph

    torch.manual_seed(0)
    edge = DGCNNEmbedding([8], 6, neighbours=5).edges[0]
    x = torch.randn(3, 40, 3)
    near = neighbour_graph(x, 5)
    around = index_points(x, near)
    centre = x[:, :, None, :].expand_as(around)
    expected = edge(torch.cat([centre, around - centre], dim=-1)).amax(dim=2)
    expected.square().sum().backward()
    grad = edge[0].weight.grad.clone()
    edge.zero_grad()
    fast = DGCNNEmbedding._edge_conv(edge, x, near)
    fast.square().sum().backward()
    torch.testing.assert_close(fast, expected, atol=1e-6, rtol=0)
    torch.testing.assert_close(edge[0].weight.grad, grad, atol=1e-5, rtol=1e-5)
