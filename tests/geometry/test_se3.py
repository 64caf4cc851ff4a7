"""SE(3) / so(3) maps: round trips over batch shapes and dtypes, near the identity and near a
rotation of pi, rigidity, and gradient checks (as kornia's ``tests/geometry/liegroup/test_se3.py``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from cpmlang.geometry.se3 import (
    compose,
    from_matrix,
    interpolate,
    invert,
    se3_exp,
    se3_log,
    so3_exp,
    so3_log,
    to_matrix,
    translation,
)

BATCHES = [(), (1,), (7,), (2, 3)]
DTYPES = [torch.float32, torch.float64]


def tol(dtype: torch.dtype) -> float:
    return 2e-5 if dtype == torch.float32 else 1e-10


def rotation_vectors(shape, dtype, angles=None, seed=0) -> torch.Tensor:
    """Random axes (*shape, 3) scaled to ``angles`` (default uniform in [0, 3))."""
    g = torch.Generator().manual_seed(seed)
    axis = torch.randn((*shape, 3), generator=g, dtype=torch.float64)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    if angles is None:
        angles = torch.rand(tuple(shape), generator=g, dtype=torch.float64) * 3.0
    angles = torch.as_tensor(angles, dtype=torch.float64).expand(shape)
    return (axis * angles[..., None]).to(dtype)


def tangents(shape, dtype, angles=None, seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed + 1)
    v = torch.randn((*shape, 3), generator=g, dtype=torch.float64).to(dtype) * 0.3
    return torch.cat([v, rotation_vectors(shape, dtype, angles, seed)], dim=-1)


def assert_rotation(R: torch.Tensor) -> None:
    eye = torch.eye(3, dtype=R.dtype).expand(R.shape)
    assert torch.allclose(R.transpose(-1, -2) @ R, eye, atol=tol(R.dtype) * 10)
    assert torch.allclose(torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=R.dtype), atol=tol(R.dtype) * 10)


# -- round trips -------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_so3_round_trip(shape, dtype):
    w = rotation_vectors(shape, dtype)
    R = so3_exp(w)
    assert R.shape == (*shape, 3, 3) and R.dtype == dtype
    assert_rotation(R)
    assert torch.allclose(so3_log(R), w, atol=tol(dtype) * 10)


@pytest.mark.parametrize("shape", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_se3_round_trip(shape, dtype):
    xi = tangents(shape, dtype)
    T = se3_exp(xi)
    assert T.shape == (*shape, 4, 4) and T.dtype == dtype
    assert_rotation(T[..., :3, :3])
    assert torch.equal(T[..., 3, :], torch.tensor([0, 0, 0, 1], dtype=dtype).expand(*shape, 4))
    assert torch.allclose(se3_log(T), xi, atol=tol(dtype) * 10)
    assert torch.allclose(se3_exp(se3_log(T)), T, atol=tol(dtype) * 10)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-6, 1e-4, 5e-3, 2e-2])
def test_near_identity(dtype, angle):
    xi = tangents((5,), dtype, angles=angle)
    T = se3_exp(xi)
    assert torch.isfinite(T).all()
    assert torch.allclose(se3_log(T), xi, atol=tol(dtype))
    # First order: exp(xi) ~ I + hat(xi).
    if angle <= 1e-6:
        assert torch.allclose(T[..., :3, 3], xi[..., :3], atol=tol(dtype) * 10)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("gap", [1e-2, 1e-4, 1e-6])
def test_near_pi(dtype, gap):
    if dtype == torch.float32 and gap < 1e-4:
        gap = 1e-4  # below float32's resolution of pi - angle
    xi = tangents((6,), dtype, angles=math.pi - gap)
    T = se3_exp(xi)
    assert_rotation(T[..., :3, :3])
    back = se3_log(T)
    assert torch.allclose(back, xi, atol=1e-3 if dtype == torch.float32 else 1e-8)
    assert torch.allclose(se3_exp(back), T, atol=tol(dtype) * 10)


@pytest.mark.parametrize("dtype", DTYPES)
def test_exactly_pi(dtype):
    # At pi, w and -w give the same rotation: the log must return one of them.
    w = rotation_vectors((4,), dtype, angles=math.pi)
    R = so3_exp(w)
    back = so3_log(R)
    assert torch.allclose(back.norm(dim=-1), torch.full((4,), math.pi, dtype=dtype), atol=1e-5)
    assert torch.allclose(so3_exp(back), R, atol=tol(dtype) * 10)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3, 3, allow_nan=False), min_size=6, max_size=6))
def test_round_trip_property(values):
    xi = torch.tensor(values, dtype=torch.float64)
    if xi[3:].norm() >= math.pi - 1e-6:
        xi[3:] *= (math.pi - 1e-3) / xi[3:].norm()  # stay inside the log's principal range
    assert torch.allclose(se3_log(se3_exp(xi)), xi, atol=1e-9)


# -- gradients ---------------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [None, 1e-4, math.pi - 1e-2])
def test_gradcheck_exp_and_log(angle):
    xi = tangents((3,), torch.float64, angles=angle).requires_grad_()
    assert torch.autograd.gradcheck(se3_exp, (xi,))
    assert torch.autograd.gradcheck(lambda x: se3_log(se3_exp(x)), (xi,))
    w = xi[..., 3:].detach().clone().requires_grad_()
    assert torch.autograd.gradcheck(so3_exp, (w,))
    assert torch.autograd.gradcheck(lambda x: so3_log(so3_exp(x)), (w,))


@pytest.mark.parametrize("dtype", DTYPES)
def test_gradients_finite_at_the_identity(dtype):
    xi = torch.zeros(4, 6, dtype=dtype, requires_grad=True)
    (se3_exp(xi).sum() + se3_log(se3_exp(xi)).sum()).backward()
    assert torch.isfinite(xi.grad).all()
    # d exp / d xi at 0 is the hat map: the log of exp has the identity Jacobian.
    xi2 = torch.zeros(6, dtype=torch.float64, requires_grad=True)
    jac = torch.autograd.functional.jacobian(lambda x: se3_log(se3_exp(x)), xi2)
    assert torch.allclose(jac, torch.eye(6, dtype=torch.float64), atol=1e-8)


# -- helpers -----------------------------------------------------------------------------------


def test_invert_compose_translation():
    T = se3_exp(tangents((5,), torch.float64))
    eye = torch.eye(4, dtype=torch.float64).expand(5, 4, 4)
    assert torch.allclose(compose(T, invert(T)), eye, atol=1e-12)
    assert torch.allclose(invert(T), torch.linalg.inv(T), atol=1e-12)
    t = torch.randn(5, 3, dtype=torch.float64)
    assert torch.allclose(translation(t)[..., :3, 3], t)
    R, p = from_matrix(T)
    assert torch.equal(to_matrix(R, p), T)
    A, B, C = (se3_exp(tangents((2,), torch.float64, seed=s)) for s in range(3))
    assert torch.allclose(compose(A, B, C), A @ B @ C)


def test_interpolate_end_points_and_numpy():
    start, end = (se3_exp(tangents((), torch.float64, seed=s)).numpy() for s in (0, 1))
    path = interpolate(start, end, np.linspace(0, 1, 5), center=np.array([0.1, 0.0, 0.2]))
    assert isinstance(path, np.ndarray) and path.shape == (5, 4, 4)
    assert np.array_equal(path[0], start) and np.array_equal(path[-1], end)
    for pose in path:
        assert np.allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-6, 0.0999, 0.1001, 0.7, 3.1, 3.2, 5.0])
def test_left_jacobians_match_the_definition(angle):
    """exp(xi + d) = exp(J_l(xi) d) exp(xi) to first order, J_l^-1 J_l = I, on both sides of
    the series threshold and past pi."""
    from torch.autograd.functional import jacobian

    from cpmlang.geometry import invert, se3_left_jacobian, se3_left_jacobian_inverse

    generator = torch.Generator().manual_seed(int(angle * 1000))
    xi = torch.randn(6, generator=generator, dtype=torch.float64)
    xi[3:] = angle * xi[3:] / xi[3:].norm()
    numeric = jacobian(lambda d: se3_log(se3_exp(xi + d) @ invert(se3_exp(xi))), torch.zeros(6, dtype=torch.float64))
    torch.testing.assert_close(se3_left_jacobian(xi), numeric, atol=1e-9, rtol=0)
    if angle < 3.14:
        eye = torch.eye(6, dtype=torch.float64)
        torch.testing.assert_close(se3_left_jacobian_inverse(xi) @ se3_left_jacobian(xi), eye, atol=1e-9, rtol=0)


# -- the blocks applied to vectors (the composed sampler's every step) ---------------------------


@pytest.mark.parametrize("angle", [0.0, 1e-6, 0.0999, 0.1001, 0.7, 3.1, 3.2, 5.0])
def test_jacobian_products_equal_the_matrices(angle):
    """J x, J^-1 x, their transposes and Q x, Q^T x by cross products equal the 3x3 blocks
    applied to x, on both sides of the series threshold and past pi, broadcasting x over a
    leading constraint dimension."""
    from cpmlang.geometry import se3_left_jacobian_blocks
    from cpmlang.geometry.se3 import se3_q_product, so3_left_jacobian_product

    xi = tangents((4, 2), torch.float64, angles=angle, seed=3)
    x = torch.randn(3, 4, 2, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    for inverse in (False, True):
        if inverse and angle > math.pi:
            continue  # J^-1 of a non-principal angle is not used (and singular at 2 pi)
        matrix, q = se3_left_jacobian_blocks(xi, inverse=inverse)
        for transpose in (False, True):
            block = matrix.transpose(-1, -2) if transpose else matrix
            expected = (block @ x[..., None]).squeeze(-1)
            got = so3_left_jacobian_product(xi[..., 3:], x, inverse=inverse, transpose=transpose)
            torch.testing.assert_close(got, expected, atol=1e-12, rtol=0)
            q_block = q.transpose(-1, -2) if transpose else q
            torch.testing.assert_close(
                se3_q_product(xi, x, transpose=transpose), (q_block @ x[..., None]).squeeze(-1), atol=1e-12, rtol=0
            )


@pytest.mark.parametrize("angle", [1e-7, 0.05, 1.5, 3.0, 3.3, 4.5, 6.0, 7.0])
def test_translation_frame_change_equals_the_matrix_product(angle):
    """log(Trans(l) exp(xi) Trans(r)) without matrices equals se3_log of the product, principal
    past pi, for offsets broadcast over a leading constraint dimension."""
    from cpmlang.geometry.se3 import se3_change_translation_frame

    xi = tangents((5, 2), torch.float64, angles=angle, seed=4)
    generator = torch.Generator().manual_seed(2)
    left = 0.2 * torch.randn(3, 1, 1, 3, generator=generator, dtype=torch.float64)
    right = 0.2 * torch.randn(3, 1, 1, 3, generator=generator, dtype=torch.float64)
    expected = se3_log(translation(left) @ se3_exp(xi) @ translation(right))
    got = se3_change_translation_frame(xi, left, right)
    assert got.shape == (3, 5, 2, 6)
    torch.testing.assert_close(got, expected, atol=1e-10, rtol=0)
