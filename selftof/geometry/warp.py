"""Differentiable inverse warping: synthesise the target view from a source image.

SelfToF eq. 2 (after Monodepth2 and Zhou et al.): back-project the target depth with K, move the
points into the source camera with `src_T_tgt`, project with K and sample the source image
bilinearly there (Jaderberg et al.'s spatial transformer sampling).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F

from selftof.geometry.camera import PROJECT_MIN_Z, backproject, project
from selftof.geometry.errors import ShapeError

__all__ = ["WarpResult", "inverse_warp", "pixels_to_grid"]

GRID_LIMIT = 2.0
"""Normalised sample coordinates are clamped to +-GRID_LIMIT: far outside the image ([-1, 1]),
so no in-image sample changes, yet points that project to infinity stay finite."""


@dataclass(frozen=True)
class WarpResult:
    """A source image resampled into the target view."""

    image: torch.Tensor
    """(B, C, H, W) the source image sampled at the target pixels' reprojections."""
    valid: torch.Tensor
    """(B, 1, H, W) bool: the reprojection lies inside the source image, in front of the camera."""
    uv: torch.Tensor
    """(B, 2, H, W) the source pixel coordinates (u, v) each target pixel maps to."""


def pixels_to_grid(uv: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Turn pixel coordinates (B, 2, H, W) into a `grid_sample` grid (B, H, W, 2), corners aligned.

    With `align_corners=True`, -1 and +1 are the centres of the first and last pixels, which is
    exactly the pixel-centre convention of `selftof.geometry.camera`.
    """
    scale = uv.new_tensor([max(width - 1, 1), max(height - 1, 1)]).reshape(1, 2, 1, 1)
    grid = 2.0 * uv / scale - 1.0
    return grid.clamp(-GRID_LIMIT, GRID_LIMIT).permute(0, 2, 3, 1)


def inverse_warp(
    source: torch.Tensor,
    depth: torch.Tensor,
    K: torch.Tensor,
    src_T_tgt: torch.Tensor,
    padding_mode: Literal["border", "zeros", "reflection"] = "border",
    min_z: float = PROJECT_MIN_Z,
) -> WarpResult:
    """Warp `source` (B, C, H, W) into the target view.

    `depth` (B, 1, H, W) is the target's z-depth, `K` (B, 3, 3) the intrinsics of both images
    (same camera), `src_T_tgt` (B, 4, 4) maps target-camera points into the source camera, in the
    depth's units. Padding defaults to `border`, as Monodepth2 and SelfToF sample.
    """
    if source.dim() != 4:
        raise ShapeError(f"source must be (B, C, H, W), got {tuple(source.shape)}")
    batch, _, height, width = source.shape
    if depth.shape != (batch, 1, height, width):
        raise ShapeError(
            f"depth must be ({batch}, 1, {height}, {width}) to match the source, "
            f"got {tuple(depth.shape)}"
        )
    if src_T_tgt.shape != (batch, 4, 4):
        raise ShapeError(f"src_T_tgt must be ({batch}, 4, 4), got {tuple(src_T_tgt.shape)}")
    points_tgt = backproject(depth, K).reshape(batch, 3, -1)
    src_T_tgt = src_T_tgt.to(points_tgt.dtype)
    points_src = src_T_tgt[:, :3, :3] @ points_tgt + src_T_tgt[:, :3, 3:]
    uv, in_front = project(points_src.reshape(batch, 3, height, width), K, min_z)
    u, v = uv[:, 0:1], uv[:, 1:2]
    inside = (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5) & (v <= height - 0.5)
    grid = pixels_to_grid(uv, height, width).to(source.dtype)
    warped = F.grid_sample(
        source, grid, mode="bilinear", padding_mode=padding_mode, align_corners=True
    )
    return WarpResult(image=warped, valid=inside & in_front, uv=uv)
