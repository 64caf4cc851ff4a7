"""TAX-Pose (Pan et al. 2022), as the paper's appendix uses it: one model per key pose.

For one relative pose T (object frame of F -> object frame of A):

1. per-point embeddings of both clouds with local geometry, as the official code's DGCNN
   (Wang et al. 2019): EdgeConv layers over each point's k nearest neighbours in the previous
   layer's feature space (the graph recomputed per layer; k and the widths: :data:`DGCNN_NEIGHBOURS`,
   :data:`DGCNN_WIDTH_SHARE`, sized for cost), ``max_j h([x_i, x_j - x_i])``, their
   outputs concatenated with the cloud's max-pooled feature (:class:`DGCNNEmbedding`;
   ``encoder_options["embedding"] = "pointnet"`` gives the shared-MLP embedding this
   project used before, without neighbourhoods),
2. cross-object attention (one transformer block per object attending to the other object),
3. soft correspondences: each function point i's location in A's frame is the
   softmax-attention average of A's points plus a predicted residual,
   ``v_i = sum_j softmax_j(phi_F_i . phi_A_j / sqrt(d)) x_A_j + r_i``, and symmetrically each
   anchor point's location in F's frame,
4. a weighted SVD (Kabsch) on both sets of correspondences, with predicted per-point weights,
   gives T.

Training loss (TAX-Pose's): the mean squared displacement between F's points moved by the
predicted and by the demonstrated pose, plus the squared error of the virtual correspondences
against the demonstrated ones. As in the paper, "one TAX-Pose is trained to predict start pose
and another ... end pose": two independent networks in one module. The model is deterministic;
the K samples of a scene differ only through the random subsample of the input points.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cpmlang.baselines.base import PoseModel
from cpmlang.baselines.data import (
    CloudDataset,
    object_cloud_batch,
    object_frame_to_world,
    object_tables,
    split_demonstrations,
)
from cpmlang.baselines.training import fit, load_network, save_network
from cpmlang.errors import CpmError
from cpmlang.models.config import ModelConfig
from cpmlang.models.encoders import index_points, lbr, neighbour_graph
from cpmlang.models.module import LossModule

__all__ = ["DGCNNEmbedding", "TaxPose", "TaxPoseNet", "weighted_kabsch"]


def weighted_kabsch(source: Tensor, target: Tensor, weights: Tensor) -> Tensor:
    """The rigid pose (B, 4, 4) minimising ``sum_i w_i |T source_i - target_i|^2``.

    Args:
        source, target: corresponding points (B, n, 3).
        weights: non-negative (B, n), not all zero.
    """
    with torch.autocast("cpu", enabled=False):
        source, target, weights = source.double(), target.double(), weights.double()
        w = (weights / weights.sum(1, keepdim=True).clamp_min(1e-12))[..., None]
        mu_s, mu_t = (w * source).sum(1, keepdim=True), (w * target).sum(1, keepdim=True)
        H = ((source - mu_s) * w).transpose(1, 2) @ (target - mu_t)
        U, _, Vh = torch.linalg.svd(H)
        V = Vh.transpose(1, 2)
        d = torch.sign(torch.det(V @ U.transpose(1, 2)))
        D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
        R = V @ D @ U.transpose(1, 2)
        t = mu_t.squeeze(1) - (R @ mu_s.transpose(1, 2)).squeeze(-1)
        top = torch.cat([R, t[..., None]], dim=-1)
        bottom = torch.zeros(R.shape[0], 1, 4, dtype=R.dtype)
        bottom[..., 0, 3] = 1
        return torch.cat([top, bottom], dim=1)


class PointEmbedding(nn.Module):
    """Per-point features (B, P, d): shared MLP, concatenated with the global max feature."""

    def __init__(self, widths: list[int], d: int) -> None:
        super().__init__()
        layers, last = [], 3
        for width in widths:
            layers.append(lbr(last, int(width), "none"))
            last = int(width)
        self.mlp = nn.Sequential(*layers)
        self.out = nn.Linear(2 * last, d)

    def forward(self, points: Tensor) -> Tensor:
        local = self.mlp(points)
        return self.out(torch.cat([local, local.amax(dim=1, keepdim=True).expand_as(local)], dim=-1))


class DGCNNEmbedding(nn.Module):
    """Per-point features (B, P, d) from EdgeConv layers on dynamic k-nearest-neighbour graphs.

    Layer l joins every point to its ``k`` nearest points in layer l's input features (xyz for
    the first), applies ``lbr`` to ``[x_i, x_j - x_i]`` and takes the max over the neighbours;
    the layers' outputs and their cloud-wide max are concatenated and projected to ``d``.
    """

    def __init__(self, widths: list[int], d: int, neighbours: int = 16) -> None:
        super().__init__()
        self.k = neighbours
        layers, last = [], 3
        for width in widths:
            layers.append(lbr(2 * last, int(width), "none"))
            last = int(width)
        self.edges = nn.ModuleList(layers)
        total = sum(int(w) for w in widths)
        self.out = nn.Linear(2 * total, d)

    def forward(self, points: Tensor) -> Tensor:
        x, outputs = points, []
        k = min(self.k, points.shape[1])
        for edge in self.edges:
            near = neighbour_graph(x, k)  # (B, P, k), each point first
            x = self._edge_conv(edge, x, near)
            outputs.append(x)
        local = torch.cat(outputs, dim=-1)
        return self.out(torch.cat([local, local.amax(dim=1, keepdim=True).expand_as(local)], dim=-1))

    @staticmethod
    def _edge_conv(edge: nn.Sequential, x: Tensor, near: Tensor) -> Tensor:
        """``max_j ReLU(W [x_i, x_j - x_i] + b)`` over the neighbours ``near`` (B, P, k): (B, P, out).

        Computed without a matrix product per edge: ``W [x_i, x_j - x_i] = (W_1 - W_2) x_i + W_2 x_j``,
        and with no norm between the linear map and the ReLU, both monotone, the max over j moves
        inside: ``ReLU((W_1 - W_2) x_i + b + max_j W_2 x_j)``. Exactly the same function (and the
        same weights) as applying ``edge`` to every edge, without a matrix product or a gradient per
        edge (a forward and backward pass of the ``small`` size's embedding took 7.5 s on one core).
        """
        linear, norm, act = edge
        if getattr(norm, "kind", None) != "none":  # a norm between them: every edge, as written
            around = index_points(x, near)
            centre = x[:, :, None, :].expand_as(around)
            return edge(torch.cat([centre, around - centre], dim=-1)).amax(dim=2)
        width = x.shape[-1]
        w_centre, w_offset = linear.weight[:, :width], linear.weight[:, width:]
        own = F.linear(x, w_centre - w_offset, linear.bias)  # (B, P, out)
        projected = F.linear(x, w_offset)  # (B, P, out)
        # The max's argument per channel found without autograd, then gathered with it: the
        # gradient flows to the chosen neighbour only, as through a max, without a (B, P, k, out)
        # tensor in the graph.
        with torch.no_grad():
            choice = index_points(projected, near).max(dim=2).indices  # (B, P, out): which neighbour
            chosen = near.gather(2, choice)  # (B, P, out): its point index
        return act(own + projected.gather(1, chosen))


# The DGCNN's size against the shared point widths (``encoder_options["widths"]``). TAX-Pose's
# code joins each of 1024 points to its 20 nearest; with 256 points 8 neighbours cover a like
# share of the surface. Half the widths: at the ``small`` size a training step on one core
# takes 3.8 s so (5.8 s at the full widths, 9-10 s with 16 neighbours), and the budget is 1,100
# steps for every network of the ``cpu`` scale.
DGCNN_NEIGHBOURS = 8
DGCNN_WIDTH_SHARE = 0.5


def _embedding(config: ModelConfig, widths: list[int]) -> nn.Module:
    kind = config.encoder_options.get("embedding", "dgcnn")
    if kind == "dgcnn":
        edge_widths = [max(8, int(w * DGCNN_WIDTH_SHARE)) for w in widths]
        neighbours = int(config.encoder_options.get("neighbours", DGCNN_NEIGHBOURS))
        return DGCNNEmbedding(edge_widths, config.feature_dim, neighbours)
    if kind == "pointnet":
        return PointEmbedding(widths, config.feature_dim)
    raise CpmError(f"taxpose: encoder_options.embedding must be 'dgcnn' or 'pointnet', got {kind!r}")


def _mlp(d: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, out))


class CrossAttention(nn.Module):
    """One post-norm transformer block in which one object's points attend to the other's."""

    def __init__(self, d: int, heads: int, ff: int, dropout: float) -> None:
        super().__init__()
        self.attention = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.ff = nn.Sequential(nn.Linear(d, ff), nn.ReLU(), nn.Linear(ff, d))

    def forward(self, x: Tensor, other: Tensor) -> Tensor:
        x = self.norm1(x + self.attention(x, other, other, need_weights=False)[0])
        return self.norm2(x + self.ff(x))


class TaxPoseNet(nn.Module):
    """One relative pose from two object-frame clouds.

    Widths from a ModelConfig: ``encoder_options["widths"]`` for the point MLP, ``feature_dim``,
    ``num_heads`` and ``ff_dim`` for the cross-object attention, which is a single block per
    object as in TAX-Pose's (and DCP's) default: attention over all point pairs is the
    expensive part, and ``num_layers`` blocks would cost ``num_layers`` times as much.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        d = config.feature_dim
        if d % config.num_heads:
            raise CpmError(f"taxpose: feature_dim {d} must be divisible by num_heads {config.num_heads}")
        self.scale = config.point_scale
        widths = list(config.encoder_options.get("widths", (64, 128, 256)))
        self.embed = nn.ModuleDict({role: _embedding(config, widths) for role in ("anchor", "function")})
        self.attend = nn.ModuleDict(
            {role: CrossAttention(d, config.num_heads, config.ff_dim, config.dropout) for role in ("anchor", "function")}
        )
        self.residual = nn.ModuleDict({"anchor": _mlp(d, 3), "function": _mlp(d, 3)})
        self.weight = nn.ModuleDict({"anchor": _mlp(d, 1), "function": _mlp(d, 1)})

    def forward(self, anchor: Tensor, function: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Pose (B, 4, 4) in metres, and the virtual correspondences (B, Q, 3) of the function
        points in A's frame and (B, P, 3) of the anchor points in F's frame (scaled units)."""
        a, f = anchor * self.scale, function * self.scale
        ha, hf = self.embed["anchor"](a), self.embed["function"](f)
        pa, pf = self.attend["anchor"](ha, hf), self.attend["function"](hf, ha)
        d = pa.shape[-1]
        virtual_f = torch.softmax(pf @ pa.transpose(1, 2) / math.sqrt(d), dim=-1) @ a + self.residual["function"](pf)
        virtual_a = torch.softmax(pa @ pf.transpose(1, 2) / math.sqrt(d), dim=-1) @ f + self.residual["anchor"](pa)
        weights = torch.softmax(
            torch.cat([self.weight["function"](pf), self.weight["anchor"](pa)], dim=1).squeeze(-1).float(), dim=1
        )
        pose = weighted_kabsch(torch.cat([f, virtual_a], 1), torch.cat([virtual_f, a], 1), weights)
        pose = torch.cat([pose[:, :3, :3], pose[:, :3, 3:] / self.scale], dim=-1)
        pose = torch.cat([pose, torch.tensor([[[0.0, 0.0, 0.0, 1.0]]], dtype=pose.dtype).expand(pose.shape[0], 1, 4)], dim=1)
        return pose, virtual_f, virtual_a


class TaxPoseNetworks(nn.Module):
    """One :class:`TaxPoseNet` per key pose (start, end)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.nets = nn.ModuleList(TaxPoseNet(config) for _ in range(config.num_poses))

    @torch.no_grad()
    def predict(self, anchor: Tensor, function: Tensor) -> Tensor:
        """Object-frame key poses (B, N, 4, 4)."""
        return torch.stack([net(anchor, function)[0] for net in self.nets], dim=1)


def _move(pose: Tensor, points: Tensor, scale: float) -> Tensor:
    """``pose`` (B, 4, 4, metres) applied to scaled points (B, n, 3)."""
    return points @ pose[:, :3, :3].transpose(1, 2) + scale * pose[:, None, :3, 3]


class TaxPoseModule(LossModule):
    batch_key = "poses"
    optimised = "networks"

    def __init__(self, config: dict) -> None:
        super().__init__()
        self.model_config = ModelConfig.from_dict(config)
        self.networks = TaxPoseNetworks(self.model_config)

    def loss(self, batch, generator=None) -> Tensor:
        scale = self.model_config.point_scale
        anchor, function, poses = batch["anchor_points"], batch["function_points"], batch["poses"].double()
        a, f = anchor.double() * scale, function.double() * scale
        total = 0.0
        for n, net in enumerate(self.networks.nets):
            pose, virtual_f, virtual_a = net(anchor, function)
            truth = poses[:, n]
            moved = _move(truth, f, scale)
            anchor_in_f = (a - scale * truth[:, None, :3, 3]) @ truth[:, :3, :3]  # T^-1 a, row vectors
            total = (
                total
                + F.mse_loss(_move(pose, f, scale), moved)
                + F.mse_loss(virtual_f.double(), moved)
                + F.mse_loss(virtual_a.double(), anchor_in_f)
            )
        return total.float()


class TaxPose(PoseModel):
    """TAX-Pose: cross-object soft correspondences and weighted SVD, one network per key pose."""

    name = "taxpose"
    display_name = "TAX-Pose"
    code_version = 2  # 2: the DGCNN-style embedding

    def train(self, data_dir, split, task, config, run_dir, *, max_steps=None, max_time=None) -> Path:
        run_dir = Path(run_dir)
        artifacts = run_dir / "artifacts"
        demos = split_demonstrations(data_dir, task, split)
        sets = []
        for part, random in (("train", True), ("val", False)):
            table = object_tables(demos[part])
            clouds = {k: table[k][..., :3] for k in ("anchor_points", "function_points")}
            sets.append(
                CloudDataset(clouds, {"poses": table["poses"]}, config.num_points, random=random, seed=config.seed)
                if len(table["poses"])
                else None
            )
        module = TaxPoseModule(config.to_dict())
        stats = fit(module, sets[0], sets[1], config, run_dir, max_steps, max_time)
        save_network(artifacts / "model", module.networks, {"model": config.to_dict(), "training": stats})
        self.write_info(artifacts, task, split, config, training=stats)
        self.load(artifacts)
        return artifacts

    def load(self, artifacts) -> TaxPose:
        artifacts = Path(artifacts)
        self.read_info(artifacts)
        self.networks, _ = load_network(artifacts / "model", lambda i: TaxPoseNetworks(ModelConfig.from_dict(i["model"])))
        return self

    def sample(self, scene, num_samples: int, seed: int) -> np.ndarray:
        anchor, function = object_cloud_batch(scene, self.networks.config.num_points, num_samples, np.random.default_rng(seed))
        return object_frame_to_world(self.networks.predict(anchor, function), scene.anchor.centroid, scene.function.centroid)
