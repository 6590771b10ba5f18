"""Rigid transforms in torch: axis-angle to rotation, SE(3) assembly, inverse and composition.

Transforms are 4x4 homogeneous matrices named `dst_T_src`: `dst_T_src @ p_src = p_dst`.
Every function takes any leading batch shape.
"""

from __future__ import annotations

import torch

from selftof.geometry.errors import ShapeError

__all__ = [
    "axis_angle_to_rotation",
    "compose",
    "invert_se3",
    "rotation_to_axis_angle",
    "se3_from_axis_angle",
]

SMALL_ANGLE_SQ = 1e-8
"""Squared rotation angle (rad^2) below which Rodrigues' coefficients use their Taylor series."""


def axis_angle_to_rotation(axis_angle: torch.Tensor) -> torch.Tensor:
    """Return the rotation matrices (..., 3, 3) of axis-angle vectors (..., 3) (Rodrigues).

    R = I + a [w]x + b [w]x^2 with a = sin(t)/t, b = (1 - cos t)/t^2, t = |w|. b is computed as
    (sin(t/2)/(t/2))^2 / 2, free of the cancellation in 1 - cos t, and both coefficients switch to
    their series near t = 0 so values and gradients stay finite at the identity.
    """
    if axis_angle.shape[-1] != 3:
        raise ShapeError(f"axis_angle must be (..., 3), got {tuple(axis_angle.shape)}")
    theta_sq = (axis_angle * axis_angle).sum(dim=-1, keepdim=True)
    small = theta_sq < SMALL_ANGLE_SQ
    # Clamp before the square root so the branch torch.where discards has a finite gradient too.
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta_sq), theta_sq))
    half = 0.5 * theta
    a = torch.where(small, 1.0 - theta_sq / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta_sq / 24.0, 0.5 * (torch.sin(half) / half) ** 2)

    wx, wy, wz = axis_angle.unbind(dim=-1)
    zero = torch.zeros_like(wx)
    skew = torch.stack([zero, -wz, wy, wz, zero, -wx, -wy, wx, zero], dim=-1)
    skew = skew.reshape(*axis_angle.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    return eye + a.unsqueeze(-1) * skew + b.unsqueeze(-1) * (skew @ skew)


def rotation_to_axis_angle(rotation: torch.Tensor) -> torch.Tensor:
    """Return the axis-angle vectors (..., 3) of rotation matrices (..., 3, 3): the inverse of
    `axis_angle_to_rotation` for angles below pi (the axis of a half turn is not recovered).

    With v = vee(R - R^T) / 2 = sin(t) * axis and cos(t) = (trace R - 1) / 2, t = atan2(|v|,
    cos t) and w = v * t / sin t, whose ratio goes to 1 at the identity."""
    if rotation.shape[-2:] != (3, 3):
        raise ShapeError(f"a rotation must be (..., 3, 3), got {tuple(rotation.shape)}")
    v = 0.5 * torch.stack(
        [
            rotation[..., 2, 1] - rotation[..., 1, 2],
            rotation[..., 0, 2] - rotation[..., 2, 0],
            rotation[..., 1, 0] - rotation[..., 0, 1],
        ],
        dim=-1,
    )
    sin = v.norm(dim=-1, keepdim=True)
    cos = (0.5 * (rotation.diagonal(dim1=-2, dim2=-1).sum(dim=-1, keepdim=True) - 1.0)).clamp(
        -1.0, 1.0
    )
    theta = torch.atan2(sin, cos)
    small = sin * sin < SMALL_ANGLE_SQ
    ratio = torch.where(small, 1.0 + theta * theta / 6.0, theta / torch.where(small, 1.0, sin))
    return v * ratio


def se3_from_axis_angle(axis_angle: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """Return the transforms (..., 4, 4) p' = R p + t from axis-angle (..., 3) and t (..., 3)."""
    if translation.shape != axis_angle.shape:
        raise ShapeError(
            f"translation {tuple(translation.shape)} must match axis_angle "
            f"{tuple(axis_angle.shape)}"
        )
    rot = axis_angle_to_rotation(axis_angle)
    top = torch.cat([rot, translation.unsqueeze(-1)], dim=-1)  # (..., 3, 4)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def invert_se3(dst_T_src: torch.Tensor) -> torch.Tensor:
    """Return src_T_dst (..., 4, 4) of a rigid transform, exactly: [R^T, -R^T t]."""
    if dst_T_src.shape[-2:] != (4, 4):
        raise ShapeError(f"a transform must be (..., 4, 4), got {tuple(dst_T_src.shape)}")
    rot_t = dst_T_src[..., :3, :3].transpose(-1, -2)
    trans = -(rot_t @ dst_T_src[..., :3, 3:])
    top = torch.cat([rot_t, trans], dim=-1)
    return torch.cat([top, dst_T_src[..., 3:, :]], dim=-2)


def compose(a_T_b: torch.Tensor, b_T_c: torch.Tensor) -> torch.Tensor:
    """Return a_T_c = a_T_b @ b_T_c (..., 4, 4)."""
    if a_T_b.shape[-2:] != (4, 4) or b_T_c.shape[-2:] != (4, 4):
        raise ShapeError(
            f"transforms must be (..., 4, 4), got {tuple(a_T_b.shape)} and {tuple(b_T_c.shape)}"
        )
    return a_T_b @ b_T_c
