"""Ablation ``cpm_train_composed`` (paper, table 3 row 2): SE(3) poses in part frames, composed
at *training* time.

The skill's primitives (the same networks and normalisers as CPM's) are trained jointly: for a
demonstration, the reference constraint's normalised tangent poses ``u0`` are noised to ``u_t``;
each constraint's primitive predicts the noise of ``u_t`` seen from its own part frames,
``eps_j(z_j(u_t))``; the predictions are pulled back to the reference frame and summed exactly
as the composed sampler does at inference, ``eps(u_t) = sum_j w_j J_j(u_t)^T eps_j``
(:mod:`cpmlang.compose.sampler`); and the loss compares that sum with the noise added to ``u0``.
So no primitive is trained to model its own relation: only their sum is supervised. Sampling
is CPM's (:class:`~cpmlang.baselines.cpm.CPM`): the same primitives, composed at inference.

A constraint whose parts a demonstration lacks (an optional ``facing_up`` on a bowl) is masked
out of that demonstration's sum; demonstrations without the skill's required parts are left out.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cpmlang.baselines.cpm import CPM
from cpmlang.baselines.data import (
    STORED_POINTS,
    CloudDataset,
    demo_rng,
    object_frame_poses,
    part_cloud,
    split_demonstrations,
)
from cpmlang.baselines.training import fit
from cpmlang.compose.frames import change_part_frame
from cpmlang.geometry import se3_exp, se3_log
from cpmlang.models.config import ModelConfig
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.module import LossModule
from cpmlang.models.normalization import TangentNormalizer
from cpmlang.tasks import load_task_skill, skill_supported

__all__ = ["JointModule", "TrainComposedCPM", "joint_tables"]


class JointModule(LossModule):
    """The skill's primitives and the training-time composed objective.

    Args:
        config: ``ModelConfig.to_dict()`` shared by every primitive.
        relations: the relation of each constraint, in the skill's order (the first is the
            reference frame); constraints of one relation share its network.
        weights: each constraint's weight.
        means, stds: each constraint's normaliser statistics (N, 6) as nested lists.
        min_std: their floors.
    """

    batch_key = "xi"
    optimised = "denoisers"

    def __init__(self, config: dict, relations: list[str], weights: list[float], means: list, stds: list, min_std: list) -> None:
        super().__init__()
        self.model_config = ModelConfig.from_dict(config)
        self.relations, self.weights = list(relations), [float(w) for w in weights]
        self.denoisers = nn.ModuleDict({r: PrimitiveDenoiser(self.model_config) for r in dict.fromkeys(relations)})
        self.normalizers = [TangentNormalizer(torch.tensor(m), torch.tensor(s), tuple(min_std)) for m, s in zip(means, stds)]
        self.schedule = self.model_config.make_schedule()

    def loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        reference = self.normalizers[0]
        u0 = reference.normalize(batch["xi"].double())
        t = self.schedule.sample_timesteps(u0.shape[0], generator=generator).to(u0.device)
        # Drawn in float32, as PrimitiveModule draws it (the same generator gives the same noise).
        noise = torch.randn(u0.shape, generator=generator, dtype=torch.float32).to(u0)
        u_t = self.schedule.add_noise(u0, noise, t)
        # The frame changes run in float64 outside autocast; the networks under the Trainer's precision.
        with torch.autocast("cpu", enabled=False), torch.enable_grad():
            u = u_t.detach().requires_grad_(True)
            pose = se3_exp(reference.denormalize(u))
            inputs = [u]
            for j in range(1, len(self.relations)):
                moved = change_part_frame(
                    pose, batch[f"anchor_offset_{j}"][:, None].double(), batch[f"function_offset_{j}"][:, None].double()
                )
                inputs.append(self.normalizers[j].normalize(se3_log(moved)))
        predictions = [
            self.denoisers[relation](z.detach().float(), t, batch[f"anchor_points_{j}"], batch[f"function_points_{j}"])
            for j, (relation, z) in enumerate(zip(self.relations, inputs))
        ]
        with torch.autocast("cpu", enabled=False), torch.enable_grad():
            total = sum(
                w * (batch[f"present_{j}"].double()[:, None, None] * z * eps.double()).sum()
                for j, (w, z, eps) in enumerate(zip(self.weights, inputs, predictions))
            )
            # sum_j w_j J_j^T eps_j, differentiable in the networks' parameters (create_graph).
            (composed,) = torch.autograd.grad(total, u, create_graph=True)
        return F.huber_loss(composed.float(), noise.float(), delta=self.model_config.huber_delta)


def joint_tables(
    graph, demos: list, count: int = STORED_POINTS
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], list[np.ndarray]]:
    """Per demonstration and constraint: centred part clouds, presence, offsets of the part
    frames from the reference constraint's, and the reference's tangent key poses.

    Returns:
        ``(clouds, values, part_poses)``: the :class:`CloudDataset` arrays and, per
        constraint, the part-frame key poses (M_j, 2, 4, 4) of the demos that have its parts
        (for its normaliser).
    """
    constraints = graph.constraints
    clouds = {f"{role}_points_{j}": [] for j in range(len(constraints)) for role in ("anchor", "function")}
    values = {
        "xi": [],
        **{f"{key}_{j}": [] for j in range(len(constraints)) for key in ("present", "anchor_offset", "function_offset")},
    }
    part_poses: list[list[np.ndarray]] = [[] for _ in constraints]
    for demo in demos:
        scene = demo.to_scene()
        present = [c.function_part in scene.function.part_names and c.anchor_part in scene.anchor.part_names for c in constraints]
        if not skill_supported(graph, scene) or not present[0]:  # the reference frame must exist
            continue
        frames = []
        for j, c in enumerate(constraints):
            if present[j]:
                rng = demo_rng(demo.demo_id, c.relation, c.function_part, c.anchor_part)
                anchor, anchor_centroid = part_cloud(scene.anchor, c.anchor_part, count, rng)
                function, function_centroid = part_cloud(scene.function, c.function_part, count, rng)
                part_poses[j].append(object_frame_poses(demo.poses, anchor_centroid, function_centroid))
            else:
                anchor = function = np.zeros((count, 3), np.float32)
                anchor_centroid, function_centroid = frames[0]
            frames.append((anchor_centroid, function_centroid))
            clouds[f"anchor_points_{j}"].append(anchor)
            clouds[f"function_points_{j}"].append(function)
            values[f"present_{j}"].append(float(present[j]))
            values[f"anchor_offset_{j}"].append(anchor_centroid - frames[0][0])
            values[f"function_offset_{j}"].append(function_centroid - frames[0][1])
        values["xi"].append(se3_log(torch.from_numpy(part_poses[0][-1])).numpy())
    clouds = {k: np.stack(v) if v else np.zeros((0, count, 3), np.float32) for k, v in clouds.items()}
    values = {
        k: np.stack(v) if v else np.zeros((0, 2, 6) if k == "xi" else (0, 3) if "offset" in k else (0,))
        for k, v in values.items()
    }
    return clouds, values, [np.stack(p) if p else np.zeros((0, 2, 4, 4)) for p in part_poses]


class TrainComposedCPM(CPM):
    """CPM's primitives trained jointly through their composition, sampled like CPM."""

    name = "cpm_train_composed"
    display_name = "SE(3), part frames, training-time composition"

    def train(self, data_dir, split, task, config, run_dir, *, max_steps=None, max_time=None) -> Path:
        from cpmlang.errors import CpmError
        from cpmlang.models.io import save_primitive

        run_dir = Path(run_dir)
        artifacts = run_dir / "artifacts"
        graph = load_task_skill(task)
        demos = split_demonstrations(data_dir, task, split)
        clouds, values, part_poses = joint_tables(graph, demos["train"])
        normalizers = []
        for constraint, poses in zip(graph.constraints, part_poses):
            if not len(poses):
                raise CpmError(
                    f"split {split!r}: no training demonstration of {task!r} has the parts of {constraint.expression()}"
                )
            normalizers.append(TangentNormalizer.from_poses(poses, config.min_std))
        train_set = CloudDataset(clouds, values, config.num_points, random=True)
        val_clouds, val_values, _ = joint_tables(graph, demos["val"])
        val_set = (
            CloudDataset(val_clouds, val_values, config.num_points, random=False, seed=config.seed)
            if len(val_values["xi"])
            else None
        )
        module = JointModule(
            config.to_dict(),
            [c.relation for c in graph.constraints],
            [c.weight for c in graph.constraints],
            [n.mean.tolist() for n in normalizers],
            [n.std.tolist() for n in normalizers],
            list(normalizers[0].min_std),
        )
        stats = fit(module, train_set, val_set, config, run_dir, max_steps, max_time)
        for j, constraint in enumerate(graph.constraints):
            if constraint.relation not in [c.relation for c in graph.constraints[:j]]:
                card = {"relation": constraint.relation, "method": self.label, "task": task, "split": split, "training": stats}
                save_primitive(
                    artifacts / constraint.relation,
                    module.denoisers[constraint.relation],
                    normalizers[j],
                    config,
                    card,
                    relation=constraint.relation,
                )
        self.write_info(artifacts, task, split, config, training=stats)
        self.load(artifacts)
        return artifacts
