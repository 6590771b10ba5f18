"""Pinhole camera model in torch: pixel grids, back-projection, projection, intrinsics scaling.

Pixel convention (OpenCV's, and `selftof.types.Intrinsics`): pixel (u, v) = (column, row), the
centre of the top-left pixel is at (0, 0), so an image of width W spans u in [-0.5, W - 0.5].
Camera frames are optical (x right, y down, z forward) and depth is the z coordinate.
"""

from __future__ import annotations

import torch

from selftof.geometry.errors import ShapeError

__all__ = ["backproject", "pixel_grid", "project", "scale_intrinsics"]

PROJECT_MIN_Z = 1e-3
"""Smallest z (camera units) a point may have to be projected; nearer points count as behind."""


def _check_K(K: torch.Tensor, batch: int) -> None:
    """Raise unless `K` is (B, 3, 3) for the given batch size."""
    if K.dim() != 3 or K.shape[1:] != (3, 3) or K.shape[0] != batch:
        raise ShapeError(f"K must be ({batch}, 3, 3), got {tuple(K.shape)}")


def pixel_grid(
    height: int, width: int, *, dtype: torch.dtype, device: torch.device
) -> torch.Tensor:
    """Return the homogeneous pixel centres (3, H, W): rows u (column), v (row), 1."""
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    return torch.stack([u, v, torch.ones_like(u)], dim=0)


def backproject(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Lift every pixel to a 3D point in the camera frame.

    `depth` (B, 1, H, W) is z-depth; `K` (B, 3, 3). Returns points (B, 3, H, W) in depth's units.
    """
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ShapeError(f"depth must be (B, 1, H, W), got {tuple(depth.shape)}")
    batch, _, height, width = depth.shape
    _check_K(K, batch)
    pix = pixel_grid(height, width, dtype=depth.dtype, device=depth.device).reshape(3, -1)
    rays = torch.linalg.inv(K.to(depth.dtype)) @ pix  # (B, 3, H*W), z = 1
    return (rays * depth.reshape(batch, 1, -1)).reshape(batch, 3, height, width)


def project(
    points: torch.Tensor, K: torch.Tensor, min_z: float = PROJECT_MIN_Z
) -> tuple[torch.Tensor, torch.Tensor]:
    """Project camera-frame points (B, 3, H, W) to pixels.

    Returns `(uv, in_front)`: uv (B, 2, H, W) pixel coordinates (u, v) and in_front (B, 1, H, W)
    bool, False for points with z < `min_z`, whose uv is finite but meaningless.
    """
    if points.dim() != 4 or points.shape[1] != 3:
        raise ShapeError(f"points must be (B, 3, H, W), got {tuple(points.shape)}")
    batch, _, height, width = points.shape
    _check_K(K, batch)
    cam = K.to(points.dtype) @ points.reshape(batch, 3, -1)  # (B, 3, H*W)
    z = cam[:, 2:3]
    in_front = z >= min_z
    # Divide by a safe z behind the camera so values (and gradients) stay finite.
    z_safe = torch.where(in_front, z, torch.full_like(z, min_z))
    uv = cam[:, :2] / z_safe
    return uv.reshape(batch, 2, height, width), in_front.reshape(batch, 1, height, width)


def scale_intrinsics(K: torch.Tensor, scale_x: float, scale_y: float) -> torch.Tensor:
    """Return K (..., 3, 3) for the image resized by (scale_x, scale_y).

    Uses the pixel-corner convention of `selftof.types.Intrinsics.resize`: a pixel centre at
    i + 0.5 (corner coordinates) maps to (i + 0.5) * scale, so c' = (c + 0.5) * scale - 0.5.
    """
    out = K.clone()
    out[..., 0, 0] = K[..., 0, 0] * scale_x
    out[..., 0, 1] = K[..., 0, 1] * scale_x
    out[..., 1, 1] = K[..., 1, 1] * scale_y
    out[..., 0, 2] = (K[..., 0, 2] + 0.5) * scale_x - 0.5
    out[..., 1, 2] = (K[..., 1, 2] + 0.5) * scale_y - 0.5
    return out
