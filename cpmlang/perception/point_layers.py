"""The segmenter's building blocks: neighbour graphs, the linear-edge convolution and the
per-point inputs (a yaw-free canonical frame and scale-free point features).

Torch only; :mod:`cpmlang.perception.segmenter` assembles them into the network and explains
the choices (static, dilated neighbourhoods; edge functions linear in the neighbour).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

# Per-point input features (SegmenterConfig.point_features) and how many channels each adds.
POINT_FEATURES: dict[str, int] = {"axial": 1, "height": 2, "shape": 3}


def mlp(widths: list[int]) -> nn.Sequential:
    """Linear, LayerNorm, GELU for each consecutive pair of ``widths``."""
    layers: list[nn.Module] = []
    for a, b in zip(widths[:-1], widths[1:]):
        layers += [nn.Linear(a, b), nn.LayerNorm(b), nn.GELU()]
    return nn.Sequential(*layers)


def gather_neighbours(features: Tensor, index: Tensor) -> Tensor:
    """Features (B, N, C) of the neighbours ``index`` (B, N, k): (B, N, k, C)."""
    batch, count, k = index.shape
    flat = index.reshape(batch, count * k, 1).expand(-1, -1, features.shape[-1])
    return torch.gather(features, 1, flat).reshape(batch, count, k, features.shape[-1])


def canonical_frame(points: Tensor, flips: Tensor | None = None) -> Tensor:
    """Clouds (B, N, 3) centred on their centroid, turned about z so that the principal axis of
    their x, y (the eigenvector of the largest eigenvalue of their covariance) is x.

    The axis' sign is the eigensolver's (arbitrary but deterministic); ``flips`` (B, 2) of +-1
    multiplies x and y after the turn (training draws them at random)."""
    xy = points[..., :2] - points[..., :2].mean(dim=1, keepdim=True)
    covariance = xy.transpose(1, 2) @ xy / points.shape[1]
    axis = torch.linalg.eigh(covariance.double()).eigenvectors[..., -1].to(points.dtype)  # (B, 2), unit
    cos, sin = axis[:, :1], axis[:, 1:]
    x, y = xy[..., 0], xy[..., 1]
    turned = torch.stack([cos * x + sin * y, -sin * x + cos * y], dim=-1)
    if flips is not None:
        turned = turned * flips[:, None, :].to(points.dtype)
    z = points[..., 2:] - points[..., 2:].mean(dim=1, keepdim=True)
    return torch.cat([turned, z], dim=-1)


def point_features(points: Tensor, names: tuple[str, ...], near: Tensor) -> Tensor:
    """Per-point features (B, N, F) of :data:`POINT_FEATURES` ``names``, in that order, from
    clouds (B, N, 3) and their nearest-neighbour indices ``near`` (B, N, k)."""
    columns = []
    for name in names:
        if name == "axial":
            along = canonical_frame(points)[..., 0].abs()
            columns.append((along / along.max(dim=1, keepdim=True).values.clamp_min(1e-6))[..., None])
        elif name == "height":
            z = points[..., 2]
            above = z - z.min(dim=1, keepdim=True).values
            columns += [above[..., None], (above / above.max(dim=1, keepdim=True).values.clamp_min(1e-6))[..., None]]
        elif name == "shape":
            around = gather_neighbours(points, near)  # (B, N, k, 3)
            around = around - around.mean(dim=2, keepdim=True)
            covariance = around.transpose(-1, -2) @ around / near.shape[-1]
            eig = torch.linalg.eigvalsh(covariance.double()).clamp_min(0.0).flip(-1).to(points.dtype)  # descending
            first = eig[..., :1].clamp_min(1e-12)
            columns.append(
                torch.cat(
                    [(eig[..., :1] - eig[..., 1:2]) / first, (eig[..., 1:2] - eig[..., 2:]) / first, eig[..., 2:] / first], dim=-1
                )
            )
        else:
            raise ValueError(f"unknown point feature {name!r}")
    return torch.cat(columns, dim=-1)


class EdgeConv(nn.Module):
    """An edge convolution whose per-edge part is linear, so the max over edges is cheap.

    out_i = MLP(GELU(LayerNorm(A x_i + max_j B (x_j - x_i)))) over the neighbours j of point i.
    With a linear edge function the max over neighbours commutes with everything per point:
    max_j B (x_j - x_i) = max_j B x_j - B x_i, so only a gather and a max run per edge. On the
    first layer (x = xyz) max_j B x_j is the neighbourhood's extent along each of B's rows,
    which is what tells a fork's flat, wide head from its narrow handle.
    """

    def __init__(self, in_width: int, out_width: int):
        super().__init__()
        self.centre = nn.Linear(in_width, out_width)
        self.offset = nn.Linear(in_width, out_width, bias=False)
        self.norm = nn.LayerNorm(out_width)
        self.point = mlp([out_width, out_width])

    def forward(self, features: Tensor, index: Tensor) -> Tensor:
        offset = self.offset(features)
        extent = gather_neighbours(offset, index).max(dim=2).values - offset
        return self.point(nn.functional.gelu(self.norm(self.centre(features) + extent)))
