"""Input checks the networks share."""

from __future__ import annotations

import torch

from selftof.geometry import ShapeError

__all__ = ["ENCODER_STRIDE", "check_image", "check_tof"]

ENCODER_STRIDE = 32
"""ResNet18's total stride: the decoder's skips line up only for multiples of it."""


def check_image(image: torch.Tensor, channels: int, grid: tuple[int, int] | None) -> None:
    """Raise unless image is (B, channels, H, W), H and W multiples of 32 and tiled by `grid`."""
    if image.dim() != 4 or image.shape[1] != channels:
        raise ShapeError(f"image must be (B, {channels}, H, W), got {tuple(image.shape)}")
    height, width = image.shape[-2:]
    if height % ENCODER_STRIDE or width % ENCODER_STRIDE:
        raise ShapeError(
            f"image size {height}x{width} must be a multiple of {ENCODER_STRIDE} in both sides"
        )
    if grid is not None and (height % grid[0] or width % grid[1]):
        raise ShapeError(f"a {grid[0]}x{grid[1]} zone grid cannot tile a {height}x{width} image")


def check_tof(
    tof_depth_m: torch.Tensor | None,
    tof_valid: torch.Tensor | None,
    batch: int,
    grid: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Return (depth (B, 1, R, C), valid (B, 1, R, C) bool); accept (B, R, C) too."""
    if tof_depth_m is None:
        raise ShapeError("this network takes ToF zones: pass tof_depth_m (B, 1, R, C)")
    if tof_depth_m.dim() == 3:
        tof_depth_m = tof_depth_m.unsqueeze(1)
    expected = (batch, 1, grid[0], grid[1])
    if tuple(tof_depth_m.shape) != expected:
        raise ShapeError(f"tof_depth_m must be {expected}, got {tuple(tof_depth_m.shape)}")
    if tof_valid is None:
        tof_valid = torch.isfinite(tof_depth_m) & (tof_depth_m > 0)
    elif tof_valid.dim() == 3:
        tof_valid = tof_valid.unsqueeze(1)
    if tuple(tof_valid.shape) != expected:
        raise ShapeError(f"tof_valid must be {expected}, got {tuple(tof_valid.shape)}")
    valid = tof_valid.bool() & torch.isfinite(tof_depth_m)
    depth = torch.where(valid, tof_depth_m, torch.zeros_like(tof_depth_m))
    return depth, valid
