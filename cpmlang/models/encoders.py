"""Point-cloud encoders h_p: a registry of modules mapping (B, P, 3) clouds to (B, D) features.

Registered names (the word a config's ``encoder`` field uses):
    * ``pointnet``: a shared per-point MLP (3-64-128-256 by default), max-pooled over points,
      then a linear layer to ``out_dim`` (Qi et al. 2017, without the T-nets: part frames share
      the world's orientation, so there is no rotation to factor out).
    * ``pct``: the Point Cloud Transformer of Guo et al. (2021), which the paper uses: a point
      embedding, two sample-and-group (neighbour embedding) stages, stacked offset-attention
      layers, a fusing layer, max- and mean-pooling and an MLP head. Simplified against the
      original in two ways: farthest point sampling starts from point 0 (deterministic, so a
      saved model reproduces its outputs exactly) and there is no dropout in the head.

Every encoder is built as ``cls(out_dim, **options)``; ``build_encoder`` checks the options
against the constructor so a misspelt option in a config file is an error naming it.

Layout is channel-last throughout ((B, P, C), ``nn.Linear`` for the shared 1x1 layers) so the
same code serves (B, P, C) clouds and (B, S, K, C) neighbourhoods.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

import torch
from torch import Tensor, nn

from cpmlang.errors import CpmError, did_you_mean

__all__ = ["ENCODERS", "register_encoder", "build_encoder", "PointNetEncoder", "PCTEncoder"]

ENCODERS: dict[str, type[nn.Module]] = {}


def register_encoder(name: str) -> Callable[[type[nn.Module]], type[nn.Module]]:
    """Class decorator adding an encoder to :data:`ENCODERS` under ``name``."""

    def wrap(cls: type[nn.Module]) -> type[nn.Module]:
        if name in ENCODERS:
            raise ValueError(f"encoder {name!r} registered twice")
        ENCODERS[name] = cls
        cls.registered_name = name
        return cls

    return wrap


def build_encoder(name: str, out_dim: int, **options) -> nn.Module:
    """Instantiate the encoder registered as ``name``.

    Raises:
        CpmError: for an unknown name (listing the known ones, or the closest) or an option
            the encoder does not take (naming it).
    """
    if name not in ENCODERS:
        raise CpmError(f"unknown point-cloud encoder {name!r}; {did_you_mean(name, sorted(ENCODERS))}")
    cls = ENCODERS[name]
    params = inspect.signature(cls.__init__).parameters
    allowed = [p for p in params if p not in ("self", "out_dim")]
    for key in options:
        if key not in allowed:
            raise CpmError(f"encoder {name!r}: unknown option {key!r}; its options are: {', '.join(allowed)}")
    return cls(out_dim, **options)


# -- building blocks -------------------------------------------------------------------------


class ChannelNorm(nn.Module):
    """Normalisation over the last (channel) dimension of a (..., C) tensor.

    ``batch``: BatchNorm over every leading position (points of all clouds in the batch), as
    PointNet and PCT use; ``layer``: LayerNorm per point; ``none``: identity.
    """

    def __init__(self, kind: str, channels: int) -> None:
        super().__init__()
        if kind not in ("batch", "layer", "none"):
            raise CpmError(f"unknown norm {kind!r}; known: batch, layer, none")
        self.kind = kind
        if kind == "batch":
            self.norm = nn.BatchNorm1d(channels)
        elif kind == "layer":
            self.norm = nn.LayerNorm(channels)
        else:
            self.norm = nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        if self.kind != "batch":
            return self.norm(x)
        shape = x.shape
        return self.norm(x.reshape(-1, shape[-1])).reshape(shape)


def lbr(in_dim: int, out_dim: int, norm: str, slope: float = 0.0) -> nn.Sequential:
    """Linear, norm, (leaky) ReLU: PCT's "LBR" block, applied per point."""
    # A bias before BatchNorm is redundant (the norm's shift absorbs it).
    linear = nn.Linear(in_dim, out_dim, bias=norm != "batch")
    act = nn.LeakyReLU(slope) if slope else nn.ReLU()
    return nn.Sequential(linear, ChannelNorm(norm, out_dim), act)


def _check_cloud(points: Tensor) -> None:
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"expected point clouds of shape (B, P, 3), got {tuple(points.shape)}")


# -- PointNet --------------------------------------------------------------------------------


@register_encoder("pointnet")
class PointNetEncoder(nn.Module):
    """Shared MLP over points, max-pool, linear: (B, P, 3) -> (B, out_dim).

    Args:
        out_dim: feature size D.
        widths: widths of the shared MLP's layers (default 64, 128, 256).
        norm: ``"none"`` (default), ``"layer"`` or ``"batch"``. No normalisation is the
            default: it keeps the encoder batch-independent (one scene at sampling time sees
            exactly the training computation) and a three-layer MLP on O(1) inputs trains
            well without it.
    """

    def __init__(self, out_dim: int, widths: tuple[int, ...] | list[int] = (64, 128, 256), norm: str = "none") -> None:
        super().__init__()
        widths = [int(w) for w in widths]
        if not widths:
            raise CpmError("encoder 'pointnet': widths must not be empty")
        layers: list[nn.Module] = []
        last = 3
        for width in widths:
            layers.append(lbr(last, width, norm))
            last = width
        self.mlp = nn.Sequential(*layers)
        self.out = nn.Linear(last, out_dim)
        self.out_dim = out_dim

    def forward(self, points: Tensor) -> Tensor:
        """Features (B, out_dim) of clouds (B, P, 3)."""
        _check_cloud(points)
        return self.out(self.mlp(points).amax(dim=1))


# -- Point Cloud Transformer -----------------------------------------------------------------


def index_points(points: Tensor, idx: Tensor) -> Tensor:
    """Gather ``points`` (B, N, C) at indices ``idx`` (B, *S) -> (B, *S, C)."""
    batch = torch.arange(points.shape[0], device=points.device).reshape(-1, *([1] * (idx.ndim - 1)))
    return points[batch, idx]


def neighbour_graph(points: Tensor, k: int, dilation: int = 1) -> Tensor:
    """Indices (B, N, k) of every point's k nearest points (itself first), every ``dilation``-th,
    by Euclidean distance in the last dimension (xyz, or features for a dynamic graph)."""
    distances = torch.cdist(points, points)
    return distances.topk(k * dilation, dim=-1, largest=False).indices[..., ::dilation]


@torch.no_grad()
def farthest_point_sample(xyz: Tensor, num: int) -> Tensor:
    """Indices (B, num) of ``num`` points of ``xyz`` (B, N, 3) chosen by farthest point sampling.

    Starts from point 0 of every cloud (deterministic). With ``num >= N`` every point is kept.
    """
    B, N, _ = xyz.shape
    if num >= N:
        return torch.arange(N, device=xyz.device).expand(B, N)
    idx = torch.zeros(B, num, dtype=torch.long, device=xyz.device)
    dist = torch.full((B, N), float("inf"), dtype=xyz.dtype, device=xyz.device)
    farthest = torch.zeros(B, dtype=torch.long, device=xyz.device)
    rows = torch.arange(B, device=xyz.device)
    for i in range(num):
        idx[:, i] = farthest
        centre = xyz[rows, farthest]  # (B, 3)
        dist = torch.minimum(dist, ((xyz - centre[:, None]) ** 2).sum(-1))
        farthest = dist.argmax(-1)
    return idx


class SampleAndGroup(nn.Module):
    """PCT's neighbour embedding stage: FPS centres, k nearest neighbours, LBR x2, max-pool.

    Each centre's feature is computed from ``[f_neighbour - f_centre; f_centre]`` over its k
    nearest neighbours (Guo et al., sec. 3.4).
    """

    def __init__(self, in_dim: int, out_dim: int, num_centres: int, num_neighbours: int, norm: str) -> None:
        super().__init__()
        self.num_centres = num_centres
        self.num_neighbours = num_neighbours
        self.mlp = nn.Sequential(lbr(2 * in_dim, out_dim, norm), lbr(out_dim, out_dim, norm))

    def forward(self, xyz: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        """(B, N, 3), (B, N, C) -> centres (B, S, 3), features (B, S, out_dim)."""
        centre_idx = farthest_point_sample(xyz, self.num_centres)
        centres = index_points(xyz, centre_idx)
        k = min(self.num_neighbours, xyz.shape[1])
        with torch.no_grad():
            neighbour_idx = torch.cdist(centres, xyz).topk(k, dim=-1, largest=False).indices  # (B, S, k)
        # The first layer is linear, so W [f_n - f_c; f_c] = W_a f_n + (W_b - W_a) f_c: project
        # every point once and gather the projections, instead of projecting S * k gathered
        # copies of 2C-wide features (the same function and parameters, ~40% less work).
        linear = self.mlp[0][0]
        C = features.shape[-1]
        w_a, w_b = linear.weight[:, :C], linear.weight[:, C:]
        per_point = features @ w_a.T  # (B, N, out)
        per_centre = index_points(features, centre_idx) @ (w_b - w_a).T  # (B, S, out)
        if linear.bias is not None:
            per_centre = per_centre + linear.bias
        first = index_points(per_point, neighbour_idx) + per_centre[:, :, None]  # (B, S, k, out)
        hidden = self.mlp[0][2](self.mlp[0][1](first))  # the first LBR's norm and ReLU
        return centres, self.mlp[1](hidden).amax(dim=2)


class OffsetAttention(nn.Module):
    """PCT's offset-attention layer (Guo et al., sec. 3.3), on (B, N, C) features.

    Query and key share their weights (as in the authors' code); the attention map is
    softmax-normalised over keys and then l1-normalised over queries; the layer outputs
    ``x + LBR(x - attention(x))`` (the "offset" acts like a discrete Laplacian).
    """

    def __init__(self, channels: int, norm: str) -> None:
        super().__init__()
        self.qk = nn.Linear(channels, channels // 4, bias=False)
        self.v = nn.Linear(channels, channels)
        self.trans = lbr(channels, channels, norm)

    def forward(self, x: Tensor) -> Tensor:
        qk = self.qk(x)  # (B, N, C/4)
        energy = qk @ qk.transpose(1, 2)  # (B, N_query, N_key)
        attention = energy.softmax(dim=-1)
        attention = attention / (1e-9 + attention.sum(dim=1, keepdim=True))
        # out[j] = sum_i attention[i, j] v[i]
        attended = attention.transpose(1, 2) @ self.v(x)
        return x + self.trans(x - attended)


@register_encoder("pct")
class PCTEncoder(nn.Module):
    """Point Cloud Transformer: (B, P, 3) -> (B, out_dim).

    Args:
        out_dim: feature size D (paper: 200).
        widths: (point embedding, first and second neighbour-embedding stage) widths; the
            attention layers work at the last width (Guo et al.: 64, 128, 256).
        centres: number of FPS centres of the two neighbour-embedding stages.
        neighbours: k of the two stages' k-nearest-neighbour groups.
        attention_layers: number of stacked offset-attention layers (Guo et al.: 4).
        fuse_dim: width of the layer fusing the concatenated attention outputs (Guo: 1024).
        norm: ``"batch"`` (as Guo et al.), ``"layer"`` or ``"none"``.
    """

    def __init__(
        self,
        out_dim: int,
        widths: tuple[int, int, int] | list[int] = (64, 128, 256),
        centres: tuple[int, int] | list[int] = (256, 128),
        neighbours: tuple[int, int] | list[int] = (32, 32),
        attention_layers: int = 4,
        fuse_dim: int = 1024,
        norm: str = "batch",
    ) -> None:
        super().__init__()
        w0, w1, w2 = (int(w) for w in widths)
        (c1, c2), (k1, k2) = centres, neighbours
        self.embed = nn.Sequential(lbr(3, w0, norm), lbr(w0, w0, norm))
        self.group1 = SampleAndGroup(w0, w1, int(c1), int(k1), norm)
        self.group2 = SampleAndGroup(w1, w2, int(c2), int(k2), norm)
        self.attention = nn.ModuleList(OffsetAttention(w2, norm) for _ in range(int(attention_layers)))
        self.fuse = lbr(w2 * int(attention_layers), fuse_dim, norm, slope=0.2)
        self.head = nn.Sequential(lbr(2 * fuse_dim, fuse_dim // 2, norm), nn.Linear(fuse_dim // 2, out_dim))
        self.out_dim = out_dim

    def forward(self, points: Tensor) -> Tensor:
        """Features (B, out_dim) of clouds (B, P, 3)."""
        _check_cloud(points)
        features = self.embed(points)
        xyz, features = self.group1(points, features)
        _, x = self.group2(xyz, features)
        outs = []
        for layer in self.attention:
            x = layer(x)
            outs.append(x)
        fused = self.fuse(torch.cat(outs, dim=-1))  # (B, S, fuse_dim)
        pooled = torch.cat([fused.amax(dim=1), fused.mean(dim=1)], dim=-1)
        return self.head(pooled)
