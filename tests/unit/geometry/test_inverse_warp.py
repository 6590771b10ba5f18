"""Inverse warping: exact cases, gradcheck, and a ray-cast scene where the truth must win."""

from __future__ import annotations

import math

import torch

from selftof.geometry import compose, inverse_warp, invert_se3, se3_from_axis_angle
from selftof.losses import photometric_error


def _K(batch: int, f: float, height: int, width: int, dtype: torch.dtype) -> torch.Tensor:
    k = torch.tensor(
        [[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]], dtype=dtype
    )
    return k.expand(batch, 3, 3).clone()


def test_identity_pose_returns_the_source() -> None:
    source = torch.rand(2, 3, 5, 7)
    result = inverse_warp(
        source,
        torch.rand(2, 1, 5, 7) + 1,
        _K(2, 4.0, 5, 7, torch.float32),
        torch.eye(4).expand(2, 4, 4),
    )
    torch.testing.assert_close(result.image, source, atol=1e-5, rtol=0)
    assert result.valid.all()


def test_sideways_move_shifts_a_fronto_parallel_plane() -> None:
    # Plane at z = 2, f = 4: moving the source camera by t_x = -0.5 shifts by f t_x / z = -1 px,
    # i.e. target pixel u sees source pixel u - 1 ... src_T_tgt translates target points by +0.5.
    source = torch.arange(20.0).reshape(1, 1, 4, 5)
    src_T_tgt = torch.eye(4).reshape(1, 4, 4).clone()
    src_T_tgt[0, 0, 3] = 0.5
    result = inverse_warp(
        source, torch.full((1, 1, 4, 5), 2.0), _K(1, 4.0, 4, 5, torch.float32), src_T_tgt
    )
    torch.testing.assert_close(result.image[..., :4], source[..., 1:], atol=1e-4, rtol=0)
    assert result.valid[..., :4].all() and not result.valid[..., 4].any()


def test_batch_items_are_independent() -> None:
    gen = torch.Generator().manual_seed(3)
    source = torch.rand(3, 3, 6, 8, generator=gen)
    depth = torch.rand(3, 1, 6, 8, generator=gen) + 1
    K = _K(3, 5.0, 6, 8, torch.float32)
    T = se3_from_axis_angle(
        torch.randn(3, 3, generator=gen) * 0.05, torch.randn(3, 3, generator=gen) * 0.1
    )
    whole = inverse_warp(source, depth, K, T).image
    for i in range(3):
        one = inverse_warp(source[i : i + 1], depth[i : i + 1], K[i : i + 1], T[i : i + 1]).image
        torch.testing.assert_close(whole[i : i + 1], one)


def test_gradcheck_through_depth_pose_and_image() -> None:
    gen = torch.Generator().manual_seed(4)
    dtype = torch.float64
    source = torch.rand(1, 2, 4, 5, generator=gen, dtype=dtype).requires_grad_()
    depth = (torch.rand(1, 1, 4, 5, generator=gen, dtype=dtype) + 2).requires_grad_()
    axis_angle = (torch.randn(1, 3, generator=gen, dtype=dtype) * 0.02).requires_grad_()
    # Non-integer offsets keep samples off pixel centres, where bilinear is not differentiable.
    translation = torch.tensor([[0.113, -0.071, 0.05]], dtype=dtype, requires_grad=True)
    K = _K(1, 3.0, 4, 5, dtype)

    def warp(src: torch.Tensor, d: torch.Tensor, w: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return inverse_warp(src, d, K, se3_from_axis_angle(w, t), padding_mode="zeros").image

    assert torch.autograd.gradcheck(warp, (source, depth, axis_angle, translation), atol=1e-6)


# --- a ray-cast scene, rendered without the warp, so the warp is checked against geometry ---


def _texture(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Return a smooth 3-channel texture of world coordinates (metres)."""
    return torch.stack(
        [
            0.5 + 0.25 * torch.sin(7.0 * x) * torch.cos(5.0 * y),
            0.5 + 0.2 * torch.cos(4.0 * x + 3.0 * y),
            0.5 + 0.2 * torch.sin(9.0 * y - 2.0 * x),
        ],
        dim=0,
    )


def _render(
    world_T_cam: torch.Tensor, K: torch.Tensor, height: int, width: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Ray-cast the textured plane n . p = 3, n tilted 20 degrees about y: (image, depth)."""
    n = torch.tensor([math.sin(math.radians(20)), 0.0, math.cos(math.radians(20))], dtype=K.dtype)
    v, u = torch.meshgrid(
        torch.arange(height, dtype=K.dtype), torch.arange(width, dtype=K.dtype), indexing="ij"
    )
    pix = torch.stack([u, v, torch.ones_like(u)]).reshape(3, -1)
    rays_cam = torch.linalg.inv(K) @ pix  # z = 1: the ray parameter is the z-depth
    rot, centre = world_T_cam[:3, :3], world_T_cam[:3, 3]
    rays = rot @ rays_cam
    t = (3.0 - n @ centre) / (n @ rays)
    points = centre[:, None] + rays * t
    image = _texture(points[0], points[1]).reshape(3, height, width)
    return image, t.reshape(1, height, width)


def test_true_depth_and_pose_explain_the_views_best() -> None:
    height, width, f = 48, 64, 60.0
    dtype = torch.float64
    K1 = _K(1, f, height, width, dtype)
    world_T_src = se3_from_axis_angle(
        torch.tensor([0.0, 0.03, 0.01], dtype=dtype), torch.tensor([0.15, 0.02, 0.05], dtype=dtype)
    )
    target, depth = _render(torch.eye(4, dtype=dtype), K1[0], height, width)
    source, _ = _render(world_T_src, K1[0], height, width)
    src_T_tgt = invert_se3(world_T_src)[None]
    truth_valid = inverse_warp(source[None], depth[None], K1, src_T_tgt).valid

    def loss(d: torch.Tensor, T: torch.Tensor) -> float:
        """Photometric error over the pixels the source sees under the true geometry."""
        warped = inverse_warp(source[None].float(), d[None].float(), K1.float(), T.float())
        error = photometric_error(warped.image, target[None].float())
        return error[truth_valid].mean().item()

    nudge = se3_from_axis_angle(
        torch.tensor([[0.0, 0.01, 0.0]], dtype=dtype), torch.tensor([[0.05, 0.0, 0.0]], dtype=dtype)
    )
    truth = loss(depth, src_T_tgt)
    unwarped = photometric_error(source[None], target[None])[truth_valid].mean().item()
    assert truth < 0.05 * unwarped
    assert truth < 0.2 * loss(depth * 1.3, src_T_tgt)
    assert truth < 0.2 * loss(depth * 0.75, src_T_tgt)
    assert truth < 0.2 * loss(depth, compose(nudge, src_T_tgt))
