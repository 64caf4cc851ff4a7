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
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cpmlang.models.config import ModelConfig
from cpmlang.models.encoders import build_encoder

__all__ = ["PrimitiveDenoiser", "SinusoidalEmbedding"]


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
        self.pose_encoder = nn.Sequential(
            nn.Linear(6, config.pose_hidden_dim), nn.ReLU(), nn.Linear(config.pose_hidden_dim, d)
        )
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

    def denoise(self, x_t: Tensor, t: Tensor, anchor_features: Tensor, function_features: Tensor) -> Tensor:
        """Predicted noise (B, N, 6) for noisy normalised poses ``x_t`` (B, N, 6) at steps ``t``.

        Args:
            x_t: noisy poses in normaliser coordinates (B, N, 6).
            t: long tensor (B,) of timesteps in [0, T - 1] (an int or a 0-d tensor is broadcast).
            anchor_features, function_features: :meth:`encode_points` outputs (B, D); a batch of
                one broadcasts over the B noisy samples.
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
        if self.training or torch.is_grad_enabled():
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
