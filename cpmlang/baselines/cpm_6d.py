"""Ablation ``cpm_6d`` (paper, table 3 row 1): 6D rotation + 3D translation, no part frames,
composed at inference time.

One diffusion model per relation of the skill, as in CPM, each conditioned on its constraint's
two part clouds; but the diffused variable is the 9-vector ``[R e_1; R e_2; t]``
(:mod:`cpmlang.baselines.rotation6d`) of the pose between the *object* frames, the same
variable for every model. So the models' noise predictions are summed directly, with no change
of frame (this is how composable diffusion works on images, Liu et al. 2022), and the sample is
decoded by Gram-Schmidt. All models share one normaliser (their target is the same), fitted on
the training demonstrations of the task.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cpmlang.baselines.base import PoseModel
from cpmlang.baselines.data import (
    STORED_POINTS,
    CloudDataset,
    demo_rng,
    object_frame_poses,
    object_frame_to_world,
    part_cloud,
    split_demonstrations,
)
from cpmlang.baselines.rotation6d import (
    POSE_DIM,
    VectorNormalizer,
    pose_to_vector,
    vector_to_pose,
)
from cpmlang.baselines.training import fit, load_network, save_network
from cpmlang.models.config import ModelConfig
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.module import LossModule
from cpmlang.models.sampling import reverse_diffusion
from cpmlang.tasks import load_task_skill, skill_supported

__all__ = ["CPM6D", "CPMObjectFrames", "VectorDenoiser", "VectorDiffusionModule"]


class VectorDenoiser(PrimitiveDenoiser):
    """The primitive's network with ``pose_dim``-wide pose tokens instead of se(3) 6-vectors."""

    def __init__(self, config: ModelConfig, pose_dim: int = POSE_DIM) -> None:
        super().__init__(config)
        self.pose_dim = pose_dim
        self.pose_encoder = nn.Sequential(
            nn.Linear(pose_dim, config.pose_hidden_dim), nn.ReLU(), nn.Linear(config.pose_hidden_dim, config.feature_dim)
        )
        self.head = nn.Sequential(nn.Linear(config.width, config.width), nn.ReLU(), nn.Linear(config.width, pose_dim))

    def denoise(self, x_t: Tensor, t: Tensor, anchor_features: Tensor, function_features: Tensor) -> Tensor:
        """Predicted noise (B, N, pose_dim) of noisy vectors ``x_t`` (B, N, pose_dim)."""
        B, N = x_t.shape[0], self.config.num_poses
        if x_t.ndim != 3 or x_t.shape[1:] != (N, self.pose_dim):
            raise ValueError(f"x_t must have shape (B, {N}, {self.pose_dim}), got {tuple(x_t.shape)}")
        t = torch.as_tensor(t, device=x_t.device)
        t = t.expand(B) if t.ndim == 0 else t
        dtype = self.head[0].weight.dtype
        features = torch.cat(
            [
                anchor_features.to(dtype).expand(B, -1)[:, None],
                function_features.to(dtype).expand(B, -1)[:, None],
                self.pose_encoder(x_t.to(dtype)),
            ],
            dim=1,
        )
        positions = self.position(self.positions).expand(B, -1, -1)
        time = self.time(t)[:, None].expand(-1, 2 + N, -1)
        out = self.transformer(self.project(torch.cat([features, positions, time], dim=-1)))
        return self.head(out[:, 2:]).to(x_t.dtype)


class VectorDiffusionModule(LossModule):
    """The DDPM objective (Huber on the noise) on already-normalised pose vectors ``z``."""

    optimised = "denoiser"

    def __init__(self, config: dict, pose_dim: int = POSE_DIM) -> None:
        super().__init__()
        self.model_config = ModelConfig.from_dict(config)
        self.denoiser = VectorDenoiser(self.model_config, pose_dim)
        self.schedule = self.model_config.make_schedule()

    def loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        z0 = batch["z"]
        t = self.schedule.sample_timesteps(z0.shape[0], generator=generator).to(z0.device)
        noise = torch.randn(z0.shape, generator=generator, dtype=z0.dtype).to(z0.device)
        eps = self.denoiser(self.schedule.add_noise(z0, noise, t), t, batch["anchor_points"], batch["function_points"])
        return F.huber_loss(eps.float(), noise.float(), delta=self.model_config.huber_delta)


class CPM6D(PoseModel):
    """Per-relation diffusion over object-frame 6D-rotation + translation vectors, summed.

    The pose vector is a class-level choice (:meth:`to_vector`, :meth:`to_pose`,
    :attr:`pose_dim`), so :class:`CPMObjectFrames` changes the representation and nothing else.
    """

    name = "cpm_6d"
    display_name = "6D rot + 3D trans, no part frames, inference-time composition"
    pose_dim: int = POSE_DIM

    @staticmethod
    def to_vector(poses: Tensor) -> Tensor:
        """(*B, 4, 4) poses -> (*B, pose_dim) vectors."""
        return pose_to_vector(poses)

    @staticmethod
    def to_pose(vectors: Tensor) -> Tensor:
        """(*B, pose_dim) vectors -> (*B, 4, 4) rigid poses."""
        return vector_to_pose(vectors)

    def train(self, data_dir, split, task, config, run_dir, *, max_steps=None, max_time=None) -> Path:
        run_dir = Path(run_dir)
        artifacts = run_dir / "artifacts"
        graph = load_task_skill(task)
        demos = split_demonstrations(data_dir, task, split)
        tables = {part: self._tables(graph, demos[part]) for part in ("train", "val")}
        all_train = torch.from_numpy(
            np.concatenate([v["vector"] for v in tables["train"].values()] or [np.zeros((0, 2, self.pose_dim))])
        )
        normalizer = VectorNormalizer.from_vectors(all_train)
        stats = {}
        for relation in graph.relations:
            sets = []
            for part, random in (("train", True), ("val", False)):
                table = tables[part][relation]
                z = normalizer.normalize(torch.from_numpy(table["vector"])).numpy()
                clouds = {"anchor_points": table["anchor_points"], "function_points": table["function_points"]}
                sets.append(
                    CloudDataset(clouds, {"z": z}, config.num_points, random=random, seed=config.seed) if len(z) else None
                )
            module = VectorDiffusionModule(config.to_dict(), self.pose_dim)
            stats[relation] = fit(module, sets[0], sets[1], config, run_dir / "runs" / relation, max_steps, max_time)
            save_network(
                artifacts / relation,
                module.denoiser,
                {
                    "relation": relation,
                    "model": config.to_dict(),
                    "pose_dim": self.pose_dim,
                    "normalizer": normalizer.to_dict(),
                    "training": stats[relation],
                },
            )
        self.write_info(artifacts, task, split, config, training=stats)
        self.load(artifacts)
        return artifacts

    @classmethod
    def _tables(cls, graph, demos: list) -> dict[str, dict[str, np.ndarray]]:
        """Per relation: part clouds of the demos that have both parts, and the vector targets
        (pose between the object frames; the same for every relation of a demo)."""
        columns = {r: {"anchor_points": [], "function_points": [], "vector": []} for r in graph.relations}
        for demo in demos:
            scene = demo.to_scene()
            pose = object_frame_poses(demo.poses, scene.anchor.centroid, scene.function.centroid)
            vector = cls.to_vector(torch.from_numpy(pose)).numpy()
            for constraint in graph.constraints:
                if (
                    constraint.function_part not in scene.function.part_names
                    or constraint.anchor_part not in scene.anchor.part_names
                ):
                    continue
                rng = demo_rng(demo.demo_id, constraint.relation, constraint.function_part, constraint.anchor_part)
                columns[constraint.relation]["anchor_points"].append(
                    part_cloud(scene.anchor, constraint.anchor_part, STORED_POINTS, rng)[0]
                )
                columns[constraint.relation]["function_points"].append(
                    part_cloud(scene.function, constraint.function_part, STORED_POINTS, rng)[0]
                )
                columns[constraint.relation]["vector"].append(vector)
        empty = {"anchor_points": (0, STORED_POINTS, 3), "function_points": (0, STORED_POINTS, 3), "vector": (0, 2, cls.pose_dim)}
        return {r: {k: np.stack(v) if v else np.zeros(empty[k], np.float32) for k, v in c.items()} for r, c in columns.items()}

    def load(self, artifacts) -> CPM6D:
        artifacts = Path(artifacts)
        info = self.read_info(artifacts)
        self.graph = load_task_skill(info["task"])
        self.models, infos = {}, {}
        for relation in self.graph.relations:
            self.models[relation], infos[relation] = load_network(
                artifacts / relation, lambda i: VectorDenoiser(ModelConfig.from_dict(i["model"]), i.get("pose_dim", POSE_DIM))
            )
        first = infos[self.graph.relations[0]]
        self.normalizer = VectorNormalizer.from_dict(first["normalizer"])
        self.schedule = ModelConfig.from_dict(first["model"]).make_schedule()
        return self

    def applicable(self, scene) -> bool:
        return skill_supported(self.graph, scene)

    def sample(self, scene, num_samples: int, seed: int) -> np.ndarray:
        from cpmlang.lang import select_constraints

        used, _ = select_constraints(self.graph, scene.function.part_names, scene.anchor.part_names)
        rng = np.random.default_rng(seed)
        terms = []
        with torch.no_grad():
            for constraint in used:
                model = self.models[constraint.relation]
                count = model.config.num_points
                anchor = torch.from_numpy(part_cloud(scene.anchor, constraint.anchor_part, count, rng)[0])
                function = torch.from_numpy(part_cloud(scene.function, constraint.function_part, count, rng)[0])
                terms.append((model, constraint.weight, model.encode_points(anchor[None]), model.encode_points(function[None])))

        def composed_noise(x: Tensor, t: int) -> Tensor:
            steps = torch.full((x.shape[0],), t, dtype=torch.long)
            # All models predict the noise of the same variable: sum directly, no change of frame.
            return sum(w * m.denoise(x.float(), steps, a, f).double() for m, w, a, f in terms)

        z = reverse_diffusion(
            self.schedule, composed_noise, (num_samples, 2, self.pose_dim), seed, self.sampler, self.sampler_steps
        )
        poses = self.to_pose(self.normalizer.denormalize(z))
        return object_frame_to_world(poses, scene.anchor.centroid, scene.function.centroid)


class CPMObjectFrames(CPM6D):
    """Ablation ``cpm_object_frames``: CPM's SE(3) tangent vectors (``se3_log``, 6 numbers per
    key pose) but between the *object* frames, the noise predictions summed directly.

    Not a row of the paper's table 3: it separates that table's first row from CPM, which
    differ in two things at once (the rotation representation and the frames). Against
    ``cpm_6d`` only the representation differs; against ``cpm`` only the frames (and with them
    the change of variables of the composition).
    """

    name = "cpm_object_frames"
    display_name = "SE(3), no part frames, inference-time composition"
    pose_dim = 6

    @staticmethod
    def to_vector(poses: Tensor) -> Tensor:
        from cpmlang.geometry.se3 import se3_log

        return se3_log(poses)

    @staticmethod
    def to_pose(vectors: Tensor) -> Tensor:
        from cpmlang.geometry.se3 import se3_exp

        return se3_exp(vectors)
