"""Batched SE(3) and so(3) maps in torch, accurate near the identity and near a rotation of pi.

Conventions (docs/formats.md, Conventions): a pose is a 4x4 homogeneous matrix ``T`` acting on column
vectors, ``x' = R x + t``. The tangent 6-vector is ``xi = (v, omega)``: ``omega`` the rotation
vector (radians), ``v`` the translational part of the se(3) element, so that
``T = exp([omega]x, v)`` and ``t = V(omega) v``.

Why hand-written rather than a library: the maps are about sixty lines, and the project needs
them batched over arbitrary leading dimensions, in float32 and float64, differentiable (the
composed sampler differentiates through them) and with numpy in/out for the simulator. The
so(3) logarithm goes through a quaternion (Shepperd's method: pick the largest of the four
candidate components), which stays accurate at a rotation of pi where ``acos((tr R - 1)/2)``
loses all precision; small-angle terms use Taylor series below a threshold.

All functions accept leading batch dimensions ``*B``.

Length (~330 lines, over the project's ~300): the one SE(3) implementation (exp, log, Jacobians,
interpolation) with the series expansions near 0 and pi that keep it exact in float64; the tests
mirror it function by function.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "so3_exp",
    "so3_log",
    "se3_exp",
    "se3_log",
    "to_matrix",
    "from_matrix",
    "compose",
    "invert",
    "interpolate",
    "translation",
    "so3_left_jacobian",
    "so3_left_jacobian_inverse",
    "se3_left_jacobian",
    "se3_left_jacobian_inverse",
    "se3_left_jacobian_blocks",
    "so3_left_jacobian_product",
    "so3_angle",
    "se3_q_product",
    "se3_change_translation_frame",
    "translation_adjoint",
]


def _small(dtype: torch.dtype) -> float:
    # Below this angle the closed forms lose digits to cancellation; the series are exact to
    # round-off there (the next term is ~theta^6).
    return 1e-2 if dtype == torch.float32 else 1e-3


# [w]x = sum_i w_i G_i with the generators G_i of so(3): one product instead of a stack of
# nine selected entries (the sampler and its guidance build skew matrices every step).
_GENERATORS = torch.tensor(
    [
        [0, 0, 0, 0, 0, -1, 0, 1, 0],
        [0, 0, 1, 0, 0, 0, -1, 0, 0],
        [0, -1, 0, 1, 0, 0, 0, 0, 0],
    ],
    dtype=torch.float64,
)


def _hat(w: Tensor) -> Tensor:
    """Skew matrices ``[w]x`` of shape (*B, 3, 3) for rotation vectors (*B, 3)."""
    return (w @ _GENERATORS.to(w)).reshape(*w.shape[:-1], 3, 3)


def _coefficients(theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3, with Taylor series at 0."""
    small = theta < _small(theta.dtype)
    if not bool(small.any()):  # the common case: no series needed (the sampler calls this every step)
        sin = torch.sin(theta)
        return sin / theta, 2 * torch.sin(theta / 2) ** 2 / (theta * theta), (theta - sin) / (theta * theta * theta)
    t = torch.where(small, torch.ones_like(theta), theta)
    t2 = theta * theta
    a = torch.where(small, 1 - t2 / 6 + t2 * t2 / 120, torch.sin(t) / t)
    # 1 - cos t = 2 sin^2(t/2) avoids cancellation for small t.
    b = torch.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, 2 * torch.sin(t / 2) ** 2 / (t * t))
    c = torch.where(small, 1 / 6 - t2 / 120 + t2 * t2 / 5040, (t - torch.sin(t)) / (t * t * t))
    return a, b, c


def _series(theta: Tensor, closed: Tensor, coefficients: tuple[float, ...], threshold: float) -> Tensor:
    """``closed`` where ``theta >= threshold``, else the even power series ``sum c_k theta^(2k)``."""
    small = theta < threshold
    if not bool(small.any()):
        return closed
    t2 = theta * theta
    series = torch.zeros_like(theta)
    for c in reversed(coefficients):
        series = series * t2 + c
    return torch.where(small, series, closed)


def so3_angle(w: Tensor) -> Tensor:
    """Rotation angles ``|w|`` (*B,) of rotation vectors (*B, 3), differentiable at 0."""
    return _theta(w)


def _theta(w: Tensor) -> Tensor:
    # sqrt has an infinite gradient at 0; the epsilon keeps backward finite at the identity.
    return torch.sqrt((w * w).sum(-1) + torch.finfo(w.dtype).tiny)


def so3_exp(w: Tensor) -> Tensor:
    """Rotation matrices (*B, 3, 3) from rotation vectors (*B, 3) (Rodrigues)."""
    theta = _theta(w)
    a, b, _ = _coefficients(theta)
    k = _hat(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand(k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


# Shepperd's four candidate quaternions (each scaled by 4 q_i for its own largest component i)
# are linear in the matrix entries: candidates = r.flatten() @ _SHEPPERD + _SHEPPERD_ONES,
# rows r00, r01, r02, r10, r11, r12, r20, r21, r22 of the flattened matrix.
_SHEPPERD = torch.tensor(
    [
        # candidate 0:   (1 + tr,  r21 - r12, r02 - r20, r10 - r01)
        # candidate 1:   (r21 - r12, 1 + r00 - r11 - r22, r01 + r10, r02 + r20)
        # candidate 2:   (r02 - r20, r01 + r10, 1 - r00 + r11 - r22, r12 + r21)
        # candidate 3:   (r10 - r01, r02 + r20, r12 + r21, 1 - r00 - r11 + r22)
        [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1],  # r00
        [0, 0, 0, -1, 0, 0, 1, 0, 0, 1, 0, 0, -1, 0, 0, 0],  # r01
        [0, 0, 1, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0],  # r02
        [0, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 0],  # r10
        [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1],  # r11
        [0, -1, 0, 0, -1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 1, 0],  # r12
        [0, 0, -1, 0, 0, 0, 0, 1, -1, 0, 0, 0, 0, 1, 0, 0],  # r20
        [0, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 1, 0],  # r21
        [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1],  # r22
    ],
    dtype=torch.float64,
)
_SHEPPERD_ONES = torch.tensor([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], dtype=torch.float64)


def _matrix_to_quaternion(r: Tensor) -> Tensor:
    """Unit quaternions (*B, 4) as (w, x, y, z) with w >= 0, by Shepperd's method."""
    flat = r.reshape(*r.shape[:-2], 9)
    candidates = (flat @ _SHEPPERD.to(r) + _SHEPPERD_ONES.to(r)).reshape(*r.shape[:-2], 4, 4)
    # candidate i has 4 q_i^2 at position i; the largest is the best conditioned
    best = candidates.diagonal(dim1=-2, dim2=-1).argmax(-1)
    q = torch.gather(candidates, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = q / torch.linalg.norm(q, dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def so3_log(r: Tensor) -> Tensor:
    """Rotation vectors (*B, 3) with angle in [0, pi] from rotation matrices (*B, 3, 3)."""
    q = _matrix_to_quaternion(r)
    w, xyz = q[..., 0], q[..., 1:]
    s = torch.sqrt((xyz * xyz).sum(-1) + torch.finfo(r.dtype).tiny)
    angle = 2 * torch.atan2(s, w)
    small = s < _small(r.dtype)
    # angle / s = 2 atan(s / w) / s = (2 / w)(1 - u / 3 + u^2 / 5) with u = (s / w)^2.
    safe_s = torch.where(small, torch.ones_like(s), s)
    u = (s / w) ** 2
    factor = torch.where(small, 2 / w * (1 - u / 3 + u * u / 5), angle / safe_s)
    return factor[..., None] * xyz


def se3_exp(xi: Tensor) -> Tensor:
    """Homogeneous matrices (*B, 4, 4) from tangent 6-vectors (*B, 6) = (v, omega)."""
    v, w = xi[..., :3], xi[..., 3:]
    theta = _theta(w)
    a, b, c = _coefficients(theta)
    k = _hat(w)
    kk = k @ k
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device).expand(k.shape)
    rot = eye + a[..., None, None] * k + b[..., None, None] * kk
    v_mat = eye + b[..., None, None] * k + c[..., None, None] * kk
    t = (v_mat @ v[..., None]).squeeze(-1)
    return to_matrix(rot, t)


def se3_log(T: Tensor) -> Tensor:
    """Tangent 6-vectors (*B, 6) = (v, omega) from homogeneous matrices (*B, 4, 4)."""
    rot, t = T[..., :3, :3], T[..., :3, 3]
    w = so3_log(rot)
    theta = _theta(w)
    a, b, _ = _coefficients(theta)
    k = _hat(w)
    small = theta < _small(T.dtype)
    safe = torch.where(small, torch.ones_like(theta), theta)
    # V^-1 = I - K/2 + (1/t^2)(1 - A / (2B)) K^2, with the bracket -> 1/12 + t^2/720 at 0.
    d = torch.where(small, 1 / 12 + theta * theta / 720 + theta**4 / 30240, (1 - a / (2 * b.clamp_min(1e-30))) / (safe * safe))
    eye = torch.eye(3, dtype=T.dtype, device=T.device).expand(k.shape)
    v_inv = eye - 0.5 * k + d[..., None, None] * (k @ k)
    v = (v_inv @ t[..., None]).squeeze(-1)
    return torch.cat([v, w], dim=-1)


# -- Jacobians of the exponential map -----------------------------------------------------------
#
# The left Jacobian J_l(xi) is defined by exp(xi + d) = exp(J_l(xi) d) exp(xi) to first order in
# d. On SO(3) it is the V matrix of :func:`se3_exp` (t = V(w) v); on SE(3) (Barfoot, "State
# Estimation for Robotics", 2017, eqs. 7.85-7.86) it is [[J, Q], [0, J]] in (v, w) order.
# The closed forms below lose digits to cancellation at small angles (the numerator of the
# last Q coefficient is O(theta^5)), so they switch to series (four terms, next term below
# 1e-15 relative) under _SERIES_BELOW.

_SERIES_BELOW = 0.1


def so3_left_jacobian(w: Tensor) -> Tensor:
    """J_l(w) (*B, 3, 3) = I + B [w]x + C [w]x^2 for rotation vectors (*B, 3)."""
    return _so3_jacobian(w, _theta(w), inverse=False)


def so3_left_jacobian_inverse(w: Tensor) -> Tensor:
    """J_l(w)^-1 (*B, 3, 3) = I - [w]x / 2 + D [w]x^2, D = (1 - (t/2) cot(t/2)) / t^2.

    Singular at angles 2 pi k (k > 0); principal rotation vectors (angle <= pi) are safe.
    """
    return _so3_jacobian(w, _theta(w), inverse=True)


def _jacobian_coefficients(theta: Tensor, inverse: bool) -> tuple[Tensor | float, Tensor]:
    """The coefficients of ``[w]x`` and ``[w]x^2`` in J_l(w) (B, C) or J_l(w)^-1 (-1/2, D)."""
    if not inverse:
        _, b, c = _coefficients(theta)
        return b, c
    safe = torch.where(theta < _SERIES_BELOW, torch.ones_like(theta), theta)
    closed = (1 - (safe / 2) / torch.tan(safe / 2)) / (safe * safe)
    return -0.5, _series(theta, closed, (1 / 12, 1 / 720, 1 / 30240, 1 / 1209600), _SERIES_BELOW)


def _so3_jacobian(w: Tensor, theta: Tensor, inverse: bool) -> Tensor:
    k = _hat(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand(k.shape)
    first, second = _jacobian_coefficients(theta, inverse)
    first = first[..., None, None] if isinstance(first, Tensor) else first
    return eye + first * k + second[..., None, None] * (k @ k)


def _q_coefficients(theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The three angle coefficients of Barfoot's Q, with series under _SERIES_BELOW."""
    safe = torch.where(theta < _SERIES_BELOW, torch.ones_like(theta), theta)
    s, c = torch.sin(safe), torch.cos(safe)
    c1 = _series(theta, (safe - s) / safe**3, (1 / 6, -1 / 120, 1 / 5040, -1 / 362880), _SERIES_BELOW)
    c2 = _series(theta, (safe**2 + 2 * c - 2) / (2 * safe**4), (1 / 24, -1 / 720, 1 / 40320, -1 / 3628800), _SERIES_BELOW)
    c3 = _series(
        theta, (2 * safe - 3 * s + safe * c) / (2 * safe**5), (1 / 120, -1 / 2520, 1 / 120960, -1 / 9979200), _SERIES_BELOW
    )
    return c1, c2, c3


def _se3_q(xi: Tensor, theta: Tensor | None = None) -> Tensor:
    """Barfoot's Q(v, w) (*B, 3, 3), the coupling block of the SE(3) left Jacobian."""
    v, w = xi[..., :3], xi[..., 3:]
    c1, c2, c3 = _q_coefficients(_theta(w) if theta is None else theta)
    W, V = _hat(w), _hat(v)
    WV, VW = W @ V, V @ W
    WVW = WV @ W
    return (
        0.5 * V
        + c1[..., None, None] * (WV + VW + WVW)
        + c2[..., None, None] * (W @ WV + VW @ W - 3 * WVW)
        + c3[..., None, None] * (WVW @ W + W @ WVW)
    )


# -- the same blocks applied to vectors -----------------------------------------------------------
#
# The composed sampler needs only products of these blocks with vectors, at every step, for
# every sample and constraint. Written with cross products (``[w]x x = w x x``) they skip
# building 3x3 matrices; ``[a]x^T = -[a]x`` makes a transpose flip the sign of every term of odd
# degree in the skew matrices.


def _cross(a: Tensor, b: Tensor) -> Tensor:
    # linalg.cross broadcasts only between tensors of equal rank; leading ones are free views.
    if a.dim() != b.dim():
        rank = max(a.dim(), b.dim())
        a, b = (x.reshape((1,) * (rank - x.dim()) + x.shape) for x in (a, b))
    return torch.linalg.cross(a, b, dim=-1)


def so3_left_jacobian_product(
    w: Tensor, x: Tensor, inverse: bool = False, transpose: bool = False, theta: Tensor | None = None
) -> Tensor:
    """``J_l(w) x`` (*B, 3), or with ``J_l(w)^-1`` and/or transposed, without forming the
    matrix; ``w`` (*B, 3) broadcasts against ``x``; ``theta``, ``|w|`` if the caller has it.
    The same numbers as :func:`so3_left_jacobian` (the tests compare them)."""
    first, second = _jacobian_coefficients(_theta(w) if theta is None else theta, inverse)
    first = first[..., None] if isinstance(first, Tensor) else first
    wx = _cross(w, x)
    return x + (-first if transpose else first) * wx + second[..., None] * _cross(w, wx)


def se3_q_product(xi: Tensor, x: Tensor, transpose: bool = False, theta: Tensor | None = None) -> Tensor:
    """``Q(v, w) x`` or ``Q(v, w)^T x`` (*B, 3) for tangents ``xi`` (*B, 6), broadcasting,
    without forming Q (:func:`se3_left_jacobian_blocks` gives the matrix); ``theta`` as in
    :func:`so3_left_jacobian_product`."""
    v, w = xi[..., :3], xi[..., 3:]
    c1, c2, c3 = (c[..., None] for c in _q_coefficients(_theta(w) if theta is None else theta))
    odd = -1.0 if transpose else 1.0
    wx = _cross(w, x)
    vx, vwx = _cross(v, x), _cross(v, wx)
    wvx, wvwx = _cross(w, vx), _cross(w, vwx)
    wwvx, vwwx = _cross(w, wvx), _cross(v, _cross(w, wx))
    wvwwx, wwvwx = _cross(w, vwwx), _cross(w, wvwx)
    return odd * 0.5 * vx + c1 * (wvx + vwx + odd * wvwx) + odd * c2 * (wwvx + vwwx - 3 * wvwx) + c3 * (wvwwx + wwvwx)


def se3_change_translation_frame(xi: Tensor, left: Tensor, right: Tensor) -> Tensor:
    """``log(Trans(left) exp(xi) Trans(right))`` (*B, 6), principal, without matrices.

    A translation on either side leaves the rotation as it is, so ``w`` only passes to its
    principal value, and ``v' = J_l(w')^-1 (V(w) v + R(w) right + left)``; ``left`` and
    ``right`` (*B, 3) broadcast against ``xi``. The same numbers as ``se3_log`` of the product
    of matrices (the tests compare them), for a fraction of the work.
    """
    v, w = xi[..., :3], xi[..., 3:]
    theta = _theta(w)
    a, b, c = (k[..., None] for k in _coefficients(theta))
    wv, wr = _cross(w, v), _cross(w, right)
    moved = v + b * wv + c * _cross(w, wv) + right + a * wr + b * _cross(w, wr) + left
    if bool((theta > math.pi).any()):  # re-chart to the principal angle in [0, pi]
        turns = torch.remainder(theta, 2 * math.pi)
        angle = torch.where(turns > math.pi, turns - 2 * math.pi, turns)
        w = w * (angle / theta)[..., None]
        theta = angle.abs()
    w = w.expand(moved.shape)
    return torch.cat([so3_left_jacobian_product(w, moved, inverse=True, theta=theta), w], dim=-1)


def se3_left_jacobian_blocks(xi: Tensor, inverse: bool = False) -> tuple[Tensor, Tensor]:
    """The blocks ``(J, Q)`` of J_l(xi) = [[J, Q], [0, J]] (*B, 3, 3) each; with
    ``inverse=True``, ``(J^-1, Q)``, from which J_l^-1 = [[J^-1, -J^-1 Q J^-1], [0, J^-1]]."""
    theta = _theta(xi[..., 3:])
    return _so3_jacobian(xi[..., 3:], theta, inverse), _se3_q(xi, theta)


def se3_left_jacobian(xi: Tensor) -> Tensor:
    """J_l(xi) (*B, 6, 6) = [[J, Q], [0, J]] for tangent vectors (*B, 6) = (v, omega)."""
    j, q = se3_left_jacobian_blocks(xi)
    return _blocks(j, q, j)


def se3_left_jacobian_inverse(xi: Tensor) -> Tensor:
    """J_l(xi)^-1 (*B, 6, 6) = [[J^-1, -J^-1 Q J^-1], [0, J^-1]] (angle of omega below 2 pi)."""
    j_inv, q = se3_left_jacobian_blocks(xi, inverse=True)
    return _blocks(j_inv, -j_inv @ q @ j_inv, j_inv)


def translation_adjoint(t: Tensor) -> Tensor:
    """Ad of pure translations (*B, 6, 6) = [[I, [t]x], [0, I]] for offsets (*B, 3), in (v, w) order.

    ``Trans(t) exp(d) = exp(Ad d) Trans(t)``.
    """
    eye = torch.eye(3, dtype=t.dtype, device=t.device).expand(*t.shape[:-1], 3, 3)
    return _blocks(eye, _hat(t), eye)


def _blocks(top_left: Tensor, top_right: Tensor, bottom_right: Tensor) -> Tensor:
    """The block upper-triangular (*B, 6, 6) matrix [[top_left, top_right], [0, bottom_right]]."""
    top = torch.cat([top_left, top_right], dim=-1)
    bottom = torch.cat([torch.zeros_like(bottom_right), bottom_right], dim=-1)
    return torch.cat([top, bottom], dim=-2)


def to_matrix(rot: Tensor, t: Tensor) -> Tensor:
    """Homogeneous matrices (*B, 4, 4) from rotations (*B, 3, 3) and translations (*B, 3)."""
    top = torch.cat([rot, t[..., None]], dim=-1)
    bottom = torch.zeros(*rot.shape[:-2], 1, 4, dtype=rot.dtype, device=rot.device)
    bottom[..., 0, 3] = 1
    return torch.cat([top, bottom], dim=-2)


def from_matrix(T: Tensor) -> tuple[Tensor, Tensor]:
    """Split homogeneous matrices (*B, 4, 4) into rotations (*B, 3, 3) and translations (*B, 3)."""
    return T[..., :3, :3], T[..., :3, 3]


def translation(t: Tensor) -> Tensor:
    """Pure translations (*B, 4, 4) from offsets (*B, 3)."""
    eye = torch.eye(3, dtype=t.dtype, device=t.device).expand(*t.shape[:-1], 3, 3)
    return to_matrix(eye, t)


def compose(*poses: Tensor) -> Tensor:
    """Matrix product of poses, left to right (``compose(A, B) = A @ B``)."""
    out = poses[0]
    for pose in poses[1:]:
        out = out @ pose
    return out


def invert(T: Tensor) -> Tensor:
    """Inverse of rigid transforms (*B, 4, 4), using R^T rather than a general inverse."""
    rot, t = from_matrix(T)
    rot_t = rot.transpose(-1, -2)
    return to_matrix(rot_t, -(rot_t @ t[..., None]).squeeze(-1))


def path_segments(num_keyposes: int, fractions: Tensor) -> tuple[Tensor, Tensor]:
    """Where ``fractions`` (M,) of a path through ``num_keyposes`` key poses fall: the segment
    (M,) long, between key pose ``s`` and ``s + 1``, and the fraction (M,) along it.

    Every segment gets an equal share of the path (docs/formats.md, Key poses and waypoints):
    key pose ``k`` sits at fraction ``k / (N - 1)``.
    """
    scaled = fractions * (num_keyposes - 1)
    segment = scaled.floor().clamp(0, num_keyposes - 2).long()
    return segment, scaled - segment.to(scaled)


def geodesic_path(poses: Tensor, fractions: Tensor, center: Tensor) -> Tensor:
    """Waypoints (*B, M, 4, 4) at ``fractions`` (M,) of the path through key poses ``poses``
    (*B, N, 4, 4), N >= 2, batched and differentiable: between consecutive key poses the
    rotation is slerped and ``center`` (3,) moves on a straight line, each segment an equal
    share of the path (:func:`path_segments`; :func:`interpolate` and :func:`keypose_path` call
    this).

    The rotations of one segment share one axis, so the slerp is one log per segment and a
    Rodrigues formula per fraction, ``R0 (I + sin(f t)/t K + (1 - cos(f t))/t^2 K^2)`` with
    ``K = [w]x`` and ``t = |w|``, rather than an exponential per fraction.
    """
    f = fractions.to(poses)  # (M,)
    segment, local = path_segments(poses.shape[-3], f)
    r = poses[..., :3, :3]
    w = so3_log(r[..., :-1, :, :].transpose(-1, -2) @ r[..., 1:, :, :])  # (*B, N-1, 3): each segment's turn
    r0k = r[..., :-1, :, :] @ _hat(w)
    r0kk = r0k @ _hat(w)
    a, b, _ = _coefficients(local * _theta(w)[..., segment])  # (*B, M): sin x / x, (1 - cos x) / x^2 at x = f t
    a, b = (local * a)[..., None, None], (local * local * b)[..., None, None]
    rotations = r[..., segment, :, :] + a * r0k[..., segment, :, :] + b * r0kk[..., segment, :, :]
    ends = poses[..., :3, :3] @ center + poses[..., :3, 3]  # (*B, N, 3): the centre at each key pose
    points = ends[..., segment, :] + local[:, None] * (ends[..., segment + 1, :] - ends[..., segment, :])
    return to_matrix(rotations, points - rotations @ center)


def keypose_path(poses, fractions, center=None):
    """Geodesic waypoints through key poses (docs/formats.md, Key poses and waypoints).

    Between consecutive key poses the rotation is slerped and the moved object's reference
    point (``center``, its observed centroid in the scene, default the origin) travels on a
    straight line, so the object turns about itself rather than swinging about the world
    origin; each segment is an equal share of the path.

    Args:
        poses: key poses (N, 4, 4), N >= 2, numpy or torch.
        fractions: (M,) values in [0, 1].
        center: (3,) point about which the object rotates, in the frame the poses act on.

    Returns:
        Poses (M, 4, 4) of the input's kind (numpy float64 for numpy inputs), equal to key pose
        ``k`` exactly at fraction ``k / (N - 1)``.
    """
    as_numpy = isinstance(poses, np.ndarray)
    keys = torch.as_tensor(poses, dtype=torch.float64)
    if keys.ndim != 3 or keys.shape[0] < 2 or keys.shape[1:] != (4, 4):
        raise ValueError(f"expected key poses (N >= 2, 4, 4), got {tuple(keys.shape)}")
    f = torch.as_tensor(np.asarray(fractions), dtype=torch.float64).reshape(-1)
    c = torch.zeros(3, dtype=torch.float64) if center is None else torch.as_tensor(np.asarray(center), dtype=torch.float64)
    out = geodesic_path(keys, f, c)
    # Exact key poses, free of round-off from the exp/log round trip.
    for k, at in enumerate(np.linspace(0.0, 1.0, len(keys))):
        out[f == float(at)] = keys[k]
    return out.numpy() if as_numpy else out


def interpolate(start, end, fractions, center=None):
    """Geodesic waypoints between two poses (4, 4): :func:`keypose_path` of ``[start, end]``;
    the first equals ``start`` at fraction 0 and the last ``end`` at fraction 1."""
    if isinstance(start, np.ndarray):
        return keypose_path(np.stack([np.asarray(start, np.float64), np.asarray(end, np.float64)]), fractions, center)
    return keypose_path(torch.stack([torch.as_tensor(start), torch.as_tensor(end)]), fractions, center)


def waypoint_fractions(num_keyposes: int, per_segment: int = 19) -> np.ndarray:
    """The fractions of a trajectory file's waypoints: ``per_segment`` steps between consecutive
    key poses, so every key pose is a waypoint (20 waypoints for two key poses)."""
    return np.linspace(0.0, 1.0, per_segment * (num_keyposes - 1) + 1)
