"""The agreed zone tiling in torch: an R x C grid of equal (H/R) x (W/C) pixel blocks, row-major.

Row 0 is the top of the image, column 0 its left (interface 2 of docs/architecture.md: the zones
tile the model input image exactly).
"""

from __future__ import annotations

import torch

from selftof.geometry.errors import ShapeError

__all__ = [
    "SIGMA_EPS",
    "ZoneStats",
    "masked_zone_stats",
    "upsample_zones",
    "zone_blocks",
    "zone_mean",
    "zone_median",
    "zone_size",
]

SIGMA_EPS = 1e-7
"""Added under the square root of a zone's variance (published code): finite gradient at 0."""

ZoneStats = tuple[torch.Tensor, torch.Tensor, torch.Tensor]
"""(mean (B, R, C), sigma (B, R, C), pixel count (B, R, C))."""


def zone_size(height: int, width: int, grid: tuple[int, int]) -> tuple[int, int]:
    """Return the (h, w) pixel size of one zone; raise unless the grid tiles the image exactly."""
    rows, cols = grid
    if rows <= 0 or cols <= 0 or height % rows or width % cols:
        raise ShapeError(
            f"a {rows}x{cols} zone grid must tile the {height}x{width} image in equal blocks"
        )
    return height // rows, width // cols


def zone_blocks(x: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
    """Regroup an image (B, C, H, W) into its zones: (B, C, R, C_zones, h * w)."""
    if x.dim() != 4:
        raise ShapeError(f"expected (B, C, H, W), got {tuple(x.shape)}")
    batch, chans, height, width = x.shape
    zh, zw = zone_size(height, width, grid)
    rows, cols = grid
    return (
        x.reshape(batch, chans, rows, zh, cols, zw)
        .permute(0, 1, 2, 4, 3, 5)
        .reshape(batch, chans, rows, cols, zh * zw)
    )


def zone_mean(x: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
    """Return the mean of every zone of x (B, C, H, W): (B, C, R, C_zones)."""
    return zone_blocks(x, grid).mean(dim=-1)


def zone_median(x: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
    """Return the median of every zone of x (B, C, H, W): (B, C, R, C_zones).

    torch's median: for an even pixel count, the lower of the two middle values.
    """
    return zone_blocks(x, grid).median(dim=-1).values


def upsample_zones(zones: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Fill each zone's block with its value: (B, C, R, C_zones) -> (B, C, *size)."""
    if zones.dim() != 4:
        raise ShapeError(f"expected (B, C, R, C), got {tuple(zones.shape)}")
    rows, cols = zones.shape[-2:]
    zh, zw = zone_size(size[0], size[1], (rows, cols))
    return zones.repeat_interleave(zh, dim=-2).repeat_interleave(zw, dim=-1)


def masked_zone_stats(depth: torch.Tensor, mask: torch.Tensor, grid: tuple[int, int]) -> ZoneStats:
    """Return each zone's mean, sigma and count over the pixels where mask (B, 1, H, W) is True.

    Empty zones get mean and sigma 0 (and count 0); callers leave them out.
    """
    d = zone_blocks(depth, grid)[:, 0]  # (B, R, C, n)
    m = zone_blocks(mask.to(depth.dtype), grid)[:, 0]
    d = torch.where(m > 0, d, torch.zeros_like(d))  # no NaN/inf from pixels outside the mask
    count = m.sum(dim=-1)
    safe = count.clamp_min(1.0)
    mean = (d * m).sum(dim=-1) / safe
    var = (m * (d - mean.unsqueeze(-1)) ** 2).sum(dim=-1) / safe
    sigma = torch.sqrt(var + SIGMA_EPS)
    empty = count == 0
    zero = torch.zeros_like(mean)
    return torch.where(empty, zero, mean), torch.where(empty, zero, sigma), count
