"""Pinhole back-projection, projection and intrinsics scaling."""

from __future__ import annotations

import pytest
import torch

from selftof.geometry import ShapeError, backproject, pixel_grid, project, scale_intrinsics
from selftof.types import Intrinsics


def _K(batch: int = 1) -> torch.Tensor:
    k = torch.tensor([[2.0, 0.0, 1.0], [0.0, 4.0, 0.5], [0.0, 0.0, 1.0]])
    return k.expand(batch, 3, 3).clone()


def test_backproject_golden_values() -> None:
    depth = torch.full((1, 1, 2, 3), 2.0)
    points = backproject(depth, _K())
    # Pixel (u=2, v=1): x = (2 - 1) / 2 * 2 = 1, y = (1 - 0.5) / 4 * 2 = 0.25, z = 2.
    torch.testing.assert_close(points[0, :, 1, 2], torch.tensor([1.0, 0.25, 2.0]))
    # Pixel (u=0, v=0): x = -1, y = -0.25.
    torch.testing.assert_close(points[0, :, 0, 0], torch.tensor([-1.0, -0.25, 2.0]))


def test_project_inverts_backproject_for_any_batch() -> None:
    depth = torch.rand(3, 1, 4, 5) + 0.5
    K = _K(3)
    K[1, 0, 0] = 3.0
    uv, in_front = project(backproject(depth, K), K)
    grid = pixel_grid(4, 5, dtype=torch.float32, device=torch.device("cpu"))[:2]
    torch.testing.assert_close(uv, grid.expand(3, 2, 4, 5), atol=1e-5, rtol=0)
    assert in_front.all()


def test_points_behind_the_camera_are_flagged_and_finite() -> None:
    points = torch.tensor([[1.0, 1.0, -2.0], [1.0, 1.0, 2.0]]).T.reshape(1, 3, 1, 2)
    uv, in_front = project(points, _K())
    assert in_front.flatten().tolist() == [False, True]
    assert torch.isfinite(uv).all()


def test_scale_intrinsics_matches_the_record_convention() -> None:
    intr = Intrinsics(fx=500.0, fy=480.0, cx=319.5, cy=239.5, width=640, height=480)
    small = intr.resize(320, 256)
    K = torch.tensor(intr.K, dtype=torch.float64)
    scaled = scale_intrinsics(K, 320 / 640, 256 / 480)
    torch.testing.assert_close(scaled, torch.tensor(small.K, dtype=torch.float64))


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ShapeError):
        backproject(torch.ones(1, 2, 3), _K())
    with pytest.raises(ShapeError):
        backproject(torch.ones(2, 1, 3, 3), _K(1))
