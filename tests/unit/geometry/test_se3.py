"""Axis-angle rotations and rigid transforms."""

from __future__ import annotations

import math

import pytest
import torch

from selftof.geometry import (
    ShapeError,
    axis_angle_to_rotation,
    compose,
    invert_se3,
    rotation_to_axis_angle,
    se3_from_axis_angle,
)


def _skew(w: torch.Tensor) -> torch.Tensor:
    x, y, z = w.tolist()
    return torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=w.dtype)


def test_quarter_turn_about_z_maps_x_to_y() -> None:
    rot = axis_angle_to_rotation(torch.tensor([0.0, 0.0, math.pi / 2]))
    torch.testing.assert_close(rot @ torch.tensor([1.0, 0.0, 0.0]), torch.tensor([0.0, 1.0, 0.0]))


def test_rodrigues_equals_the_matrix_exponential() -> None:
    gen = torch.Generator().manual_seed(0)
    for scale in (1e-6, 1e-3, 0.5, 3.0):
        w = torch.randn(3, generator=gen, dtype=torch.float64) * scale
        expected = torch.linalg.matrix_exp(_skew(w))
        torch.testing.assert_close(axis_angle_to_rotation(w), expected, atol=1e-12, rtol=0)


def test_identity_has_finite_gradient() -> None:
    w = torch.zeros(2, 3, dtype=torch.float64, requires_grad=True)
    rot = axis_angle_to_rotation(w)
    torch.testing.assert_close(rot, torch.eye(3, dtype=torch.float64).expand(2, 3, 3))
    rot.sum().backward()
    assert w.grad is not None and torch.isfinite(w.grad).all()


def test_gradcheck_across_the_small_angle_switch() -> None:
    for scale in (1e-5, 0.3):
        w = (torch.randn(4, 3, dtype=torch.float64) * scale).requires_grad_()
        assert torch.autograd.gradcheck(axis_angle_to_rotation, (w,))


def test_inverse_and_compose() -> None:
    w = torch.tensor([[0.1, -0.2, 0.3], [0.0, 0.5, 0.0]], dtype=torch.float64)
    t = torch.tensor([[1.0, 2.0, 3.0], [-0.5, 0.0, 0.25]], dtype=torch.float64)
    a_T_b = se3_from_axis_angle(w, t)
    b_T_a = invert_se3(a_T_b)
    eye = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
    torch.testing.assert_close(compose(a_T_b, b_T_a), eye)
    torch.testing.assert_close(b_T_a, torch.linalg.inv(a_T_b))
    # p' = R p + t: the origin goes to t.
    origin = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    torch.testing.assert_close((a_T_b @ origin)[:, :3], t)


def test_rotation_to_axis_angle_inverts_rodrigues() -> None:
    gen = torch.Generator().manual_seed(0)
    axis = torch.randn(200, 3, generator=gen, dtype=torch.float64)
    angle = 3.0 * torch.rand(200, 1, generator=gen, dtype=torch.float64)  # below a half turn
    axis_angle = axis / axis.norm(dim=-1, keepdim=True) * angle
    axis_angle[:5] *= 1e-9  # next to the identity: the series branch
    back = rotation_to_axis_angle(axis_angle_to_rotation(axis_angle))
    assert torch.allclose(back, axis_angle, atol=1e-9)
    assert torch.equal(rotation_to_axis_angle(torch.eye(3)), torch.zeros(3))
    with pytest.raises(ShapeError, match="rotation"):
        rotation_to_axis_angle(torch.eye(4))
