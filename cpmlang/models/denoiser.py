"""The primitive diffusion model eps_theta(T^(t) | X_A, X_F, t) (paper sec. 3.2, appendix A.1).

Token sequence (appendix, "Diffusion Transformer"), each token a concatenation at the feature
dimension, then (optionally) projected to the transformer width:

    chi_A   = [h_p(X_A);  h_pos(0);     h_time(t)]
    chi_F   = [h_p(X_F);  h_pos(1);     h_time(t)]
    tau_n   = [h_T(z_n);  h_pos(n + 1); h_time(t)]      n = 1..N  (N = 2: start, end)

A transformer encoder reads ``(chi_A, chi_F, tau_1, .., tau_N)``; a head on the N pose tokens
outputs the noise ``eps`` (N, 6). ``z_n`` is the noisy pose in the normaliser's coordinates
(see :mod:`cpmlang.models.normalization`), so the model never sees raw matrices.

The composed sampler encodes each part cloud once per scene and then denoises many times, so
the two halves are separate methods: :meth:`PrimitiveDenoiser.encode_points` and
:meth:`PrimitiveDenoiser.denoise`; :meth:`PrimitiveDenoiser.forward` does both.

Length (~300 lines, over the project's ~300): the primitive's network (encoders, tokens,
transformer, heads) as in the paper's appendix, which it follows token by token.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cpmlang.models.config import ModelConfig
from cpmlang.models.encoders import build_encoder

__all__ = ["PrimitiveDenoiser", "SinusoidalEmbedding", "StackedDenoisers"]


class SinusoidalEmbedding(nn.Module):
    """Transformer-style sinusoidal embedding of integer timesteps: (B,) -> (B, dim)."""

    def __init__(self, dim: int, max_period: float = 10000.0) -> None:
        super().__init__()
        half = dim // 2
        # Frequencies from 1 down to 1 / max_period, as in Vaswani et al. and DDPM's code.
        freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32) / max(half - 1, 1))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, t: Tensor) -> Tensor:
        angles = t.to(self.freqs.dtype)[:, None] * self.freqs[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


def _encoder_inference(encoder: nn.TransformerEncoder, x: Tensor) -> Tensor:
    """``encoder(x)`` in eval mode without autograd, for the post-norm ReLU layers built here.

    The sampler calls the denoiser hundreds of times on sequences of four tokens; there
    ``nn.TransformerEncoderLayer.forward`` spends more time checking whether its fast path
    applies than computing. This is the same arithmetic (self-attention, residual, LayerNorm,
    ReLU feed-forward, residual, LayerNorm), checked against the module in the tests.
    """
    for layer in encoder.layers:
        attention = layer.self_attn
        batch, length, width = x.shape
        heads = attention.num_heads
        qkv = F.linear(x, attention.in_proj_weight, attention.in_proj_bias)
        q, k, v = qkv.reshape(batch, length, 3, heads, width // heads).permute(2, 0, 3, 1, 4)
        attended = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(batch, length, width)
        x = layer.norm1(x + attention.out_proj(attended))
        x = layer.norm2(x + layer.linear2(F.relu(layer.linear1(x))))
    if encoder.norm is not None:
        x = encoder.norm(x)
    return x


class PrimitiveDenoiser(nn.Module):
    """Noise predictor of one primitive (one spatial relation between two parts).

    Args:
        config: a :class:`~cpmlang.models.config.ModelConfig`; only its network fields matter.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        d = config.feature_dim
        # h_p, shared by the anchor and the function part.
        self.point_encoder = build_encoder(config.encoder, d, **config.encoder_options)
        # h_T: one MLP applied to each pose token separately.
        self.pose_encoder = nn.Sequential(nn.Linear(6, config.pose_hidden_dim), nn.ReLU(), nn.Linear(config.pose_hidden_dim, d))
        # h_pos: positions 0 (anchor), 1 (function), 2.. (poses).
        self.position = nn.Embedding(2 + config.num_poses, config.pos_dim)
        # h_time: sinusoid, then a small MLP (as StructDiffusion and DDPM's code do).
        self.time = nn.Sequential(
            SinusoidalEmbedding(config.time_dim),
            nn.Linear(config.time_dim, config.time_dim),
            nn.GELU(),
            nn.Linear(config.time_dim, config.time_dim),
        )
        width = config.width
        self.project = nn.Linear(config.token_dim, width) if config.model_dim is not None else nn.Identity()
        layer = nn.TransformerEncoderLayer(
            d_model=width,
            nhead=config.num_heads,
            dim_feedforward=config.ff_dim,
            dropout=config.dropout,
            activation="relu",
            batch_first=True,
        )
        self.transformer = nn.TransformerEncoder(layer, config.num_layers, enable_nested_tensor=False)
        self.head = nn.Sequential(nn.Linear(width, width), nn.ReLU(), nn.Linear(width, 6))
        self.register_buffer("positions", torch.arange(2 + config.num_poses), persistent=False)

    @property
    def feature_dim(self) -> int:
        """D, the width of :meth:`encode_points`' features."""
        return self.config.feature_dim

    @property
    def num_poses(self) -> int:
        return self.config.num_poses

    def encode_points(self, points: Tensor) -> Tensor:
        """h_p of part clouds (B, P, 3) in their part frames (metres) -> features (B, D).

        The clouds must already be centred at their centroids (part frame); any P works, the
        model was trained with ``config.num_points``.
        """
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"points must have shape (B, P, 3), got {tuple(points.shape)}")
        return self.point_encoder(points * self.config.point_scale)

    def denoise(
        self, x_t: Tensor, t: Tensor, anchor_features: Tensor, function_features: Tensor, module_forward: bool = False
    ) -> Tensor:
        """Predicted noise (B, N, 6) for noisy normalised poses ``x_t`` (B, N, 6) at steps ``t``.

        Args:
            x_t: noisy poses in normaliser coordinates (B, N, 6).
            t: long tensor (B,) of timesteps in [0, T - 1] (an int or a 0-d tensor is broadcast).
            anchor_features, function_features: :meth:`encode_points` outputs (B, D); a batch of
                one broadcasts over the B noisy samples.
            module_forward: use ``nn.TransformerEncoder``'s own forward even in inference (the
                benchmark's paper-style loop); by default inference takes the faster
                :func:`_encoder_inference`, with the same arithmetic.
        """
        B, N = x_t.shape[0], self.config.num_poses
        if x_t.ndim != 3 or x_t.shape[1:] != (N, 6):
            raise ValueError(f"x_t must have shape (B, {N}, 6), got {tuple(x_t.shape)}")
        t = torch.as_tensor(t, device=x_t.device)
        if t.ndim == 0:
            t = t.expand(B)
        if t.shape != (B,):
            raise ValueError(f"t must have shape ({B},), got {tuple(t.shape)}")
        dtype = self.head[0].weight.dtype
        anchor = anchor_features.to(dtype).expand(B, -1)
        function = function_features.to(dtype).expand(B, -1)
        features = torch.cat([anchor[:, None], function[:, None], self.pose_encoder(x_t.to(dtype))], dim=1)
        positions = self.position(self.positions).expand(B, -1, -1)  # (B, 2 + N, pos_dim)
        time = self.time(t)[:, None].expand(-1, 2 + N, -1)  # (B, 2 + N, time_dim)
        tokens = self.project(torch.cat([features, positions, time], dim=-1))
        if module_forward or self.training or torch.is_grad_enabled():
            out = self.transformer(tokens)
        else:
            out = _encoder_inference(self.transformer, tokens)
        return self.head(out[:, 2:]).to(x_t.dtype)

    def forward(self, x_t: Tensor, t: Tensor, anchor_points: Tensor, function_points: Tensor) -> Tensor:
        """``denoise(x_t, t, encode_points(anchor_points), encode_points(function_points))``.

        Both clouds go through the shared encoder in one batch (one pass, and BatchNorm, where
        an encoder uses it, sees both parts).
        """
        B = anchor_points.shape[0]
        if function_points.shape[0] == B and function_points.shape[1] == anchor_points.shape[1]:
            features = self.encode_points(torch.cat([anchor_points, function_points], dim=0))
            anchor_features, function_features = features[:B], features[B:]
        else:
            anchor_features = self.encode_points(anchor_points)
            function_features = self.encode_points(function_points)
        return self.denoise(x_t, t, anchor_features, function_features)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


class StackedDenoisers:
    """Several denoisers of one architecture evaluated as one batched network (inference only).

    The composed sampler asks C primitives for their noise at every step. Separately that is
    C small forward passes whose cost is mostly per-operation overhead; with the weights
    stacked along a leading axis every linear layer becomes one batched matrix product, so the
    C predictions cost about as much as one. The arithmetic is :meth:`PrimitiveDenoiser.denoise`'s
    (the tests compare them).

    Args:
        denoisers: eval-mode :class:`PrimitiveDenoiser` s with equal network configs
            (:meth:`compatible` says whether they are).
        anchor_features, function_features: (C, D) encoded part clouds, one row per denoiser.
    """

    def __init__(self, denoisers: list[PrimitiveDenoiser], anchor_features: Tensor, function_features: Tensor) -> None:
        if not self.compatible(denoisers):
            raise ValueError("stacked denoisers need one network architecture")
        first = denoisers[0]
        self.num_poses = first.config.num_poses
        self.time_embedding = first.time[0]
        weights = _stacked_weights(denoisers)
        self.pose, self.time, self.project, self.head, self.layers = (
            weights["pose"],
            weights["time"],
            weights["project"],
            weights["head"],
            weights["layers"],
        )
        dtype = weights["dtype"]
        self.final_norm = first.transformer.norm
        # The anchor, function and position parts of the tokens do not change between steps.
        positions = weights["positions"]  # (C, 2 + N, pos_dim)
        self.parts = torch.stack([anchor_features.to(dtype), function_features.to(dtype)], dim=1)  # (C, 2, D)
        self.positions = positions
        self.dtype = dtype
        self._times: dict[int, Tensor] = {}

    @staticmethod
    def compatible(denoisers: list[PrimitiveDenoiser]) -> bool:
        """Whether the denoisers share one architecture the stacked path implements."""
        first = denoisers[0]
        keys = (
            "feature_dim",
            "pose_hidden_dim",
            "pos_dim",
            "time_dim",
            "model_dim",
            "num_layers",
            "num_heads",
            "ff_dim",
            "num_poses",
        )
        same = all(all(getattr(d.config, k) == getattr(first.config, k) for k in keys) for d in denoisers)
        return same and first.transformer.norm is None and not any(d.training for d in denoisers)

    def denoise(self, x_t: Tensor, t: int) -> Tensor:
        """Predicted noise (C, B, N, 6) of each denoiser for its poses ``x_t`` (C, B, N, 6) at step ``t``."""
        C, B, N, _ = x_t.shape
        x = x_t.to(self.dtype).reshape(C, B * N, 6)
        poses = _stacked_linear(torch.relu(_stacked_linear(x, *self.pose[0])), *self.pose[1]).reshape(C, B, N, -1)
        time = self._times.get(t)
        if time is None:  # each step's time features, once per sampler run
            steps = torch.full((1,), t, dtype=torch.long)
            embedded = self.time_embedding(steps).expand(C, 1, -1).to(self.dtype)
            time = self._times[t] = _stacked_linear(F.gelu(_stacked_linear(embedded, *self.time[0])), *self.time[1])
        L = 2 + N
        tokens = torch.cat(
            [
                torch.cat([self.parts[:, None].expand(C, B, 2, -1), poses], dim=2),
                self.positions[:, None].expand(C, B, L, -1),
                time[:, None].expand(C, B, L, -1),
            ],
            dim=-1,
        ).reshape(C, B * L, -1)
        if self.project is not None:
            tokens = _stacked_linear(tokens, *self.project)
        width = tokens.shape[-1]
        for layer in self.layers:
            heads = layer["heads"]
            qkv = _stacked_linear(tokens, *layer["in"]).reshape(C * B, L, 3, heads, width // heads)
            q, k, v = qkv.permute(2, 0, 3, 1, 4)
            attended = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(C, B * L, width)
            tokens = _stacked_norm(tokens + _stacked_linear(attended, *layer["out"]), *layer["norm1"], layer["eps"][0])
            feed = _stacked_linear(torch.relu(_stacked_linear(tokens, *layer["ff1"])), *layer["ff2"])
            tokens = _stacked_norm(tokens + feed, *layer["norm2"], layer["eps"][1])
        pose_tokens = tokens.reshape(C, B, L, width)[:, :, 2:].reshape(C, B * N, width)
        out = _stacked_linear(torch.relu(_stacked_linear(pose_tokens, *self.head[0])), *self.head[1])
        return out.reshape(C, B, N, 6).to(x_t.dtype)


# Stacked weights of recent denoiser sets: stacking costs about as much as 2-3 sampler steps and
# depends on the networks only, not on the scene. Keyed by the networks' identities and their
# parameters' version counters (an in-place update, e.g. an optimiser step, makes a new key);
# the value holds the networks themselves, so an identity cannot be reused while cached.
_STACK_CACHE: dict[tuple, tuple[list, dict]] = {}
_STACK_CACHE_SIZE = 8


def _stacked_weights(denoisers: list[PrimitiveDenoiser]) -> dict:
    key = tuple((id(d), sum(p._version for p in d.parameters())) for d in denoisers)
    cached = _STACK_CACHE.get(key)
    if cached is not None:
        return cached[1]
    first = denoisers[0]
    dtype = first.head[0].weight.dtype

    def stack(get) -> Tensor:
        return torch.stack([get(d).detach().to(dtype) for d in denoisers])

    def linear(get) -> tuple[Tensor, Tensor]:
        return stack(lambda d: get(d).weight.transpose(0, 1)), stack(lambda d: get(d).bias)[:, None]

    pose = [linear(lambda d: d.pose_encoder[0]), linear(lambda d: d.pose_encoder[2])]
    time = [linear(lambda d: d.time[1]), linear(lambda d: d.time[3])]
    project = None if isinstance(first.project, nn.Identity) else linear(lambda d: d.project)
    head = [linear(lambda d: d.head[0]), linear(lambda d: d.head[2])]
    layers = []
    for i, layer in enumerate(first.transformer.layers):
        layers.append(
            {
                "heads": layer.self_attn.num_heads,
                "eps": (layer.norm1.eps, layer.norm2.eps),
                "in": (
                    stack(lambda d: d.transformer.layers[i].self_attn.in_proj_weight.transpose(0, 1)),
                    stack(lambda d: d.transformer.layers[i].self_attn.in_proj_bias)[:, None],
                ),
                "out": linear(lambda d: d.transformer.layers[i].self_attn.out_proj),
                "ff1": linear(lambda d: d.transformer.layers[i].linear1),
                "ff2": linear(lambda d: d.transformer.layers[i].linear2),
                "norm1": (
                    stack(lambda d: d.transformer.layers[i].norm1.weight)[:, None],
                    stack(lambda d: d.transformer.layers[i].norm1.bias)[:, None],
                ),
                "norm2": (
                    stack(lambda d: d.transformer.layers[i].norm2.weight)[:, None],
                    stack(lambda d: d.transformer.layers[i].norm2.bias)[:, None],
                ),
            }
        )
    weights = {
        "pose": pose,
        "time": time,
        "project": project,
        "head": head,
        "layers": layers,
        "dtype": dtype,
        "positions": stack(lambda d: d.position(d.positions)),
    }
    if len(_STACK_CACHE) >= _STACK_CACHE_SIZE:
        del _STACK_CACHE[next(iter(_STACK_CACHE))]
    _STACK_CACHE[key] = (list(denoisers), weights)
    return weights


def _stacked_linear(x: Tensor, weight_t: Tensor, bias: Tensor) -> Tensor:
    """``x @ W^T + b`` per stack entry: x (C, M, in), weight_t (C, in, out), bias (C, 1, out)."""
    return torch.baddbmm(bias, x, weight_t)


def _stacked_norm(x: Tensor, weight: Tensor, bias: Tensor, eps: float) -> Tensor:
    return F.layer_norm(x, x.shape[-1:], eps=eps) * weight + bias
