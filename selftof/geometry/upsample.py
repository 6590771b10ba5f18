"""Dense depth from the zones in torch: the bases of the DepthNet's residual head.

The zones tile the image (R x C equal blocks, row-major, as everywhere in selftof). Two ways up:

- `bilinear_zones`: normalised bilinear interpolation between zone centres, invalid zones
  carrying no weight; a pixel that only sees invalid zones takes the nearest valid zone. The
  same numbers as `selftof.evaluation.baselines.upsample_zones("bilinear", ...)` (numpy) to
  float32 precision, so a model built on it starts where the evaluation's bilinear row stands.
- `guided_zones`: He et al.'s colour guided filter (Guided Image Filtering, ECCV 2010, Alg. 1
  with a 3-channel guide) of the inverse of the nearest-upsampled zones, guided by the RGB image.
  The published comparison (`cv2.ximgproc.guidedFilter` on inverse depth, radius 10 px at
  256x256, eps 1.0) filters with the guide in [0, 1], so its eps is in squared [0, 1] units
  (`guide_range` 1); `guided_filter` matches OpenCV's filter. `guide_range` 255 filters with the
  0-255 guide instead (eps 1.0 is then 65,025 times less regularised), as the first bundled
  models' residual base did.

A frame without any valid zone has no depth to spread: it gets `EMPTY_FRAME_DEPTH` everywhere
(the networks' MMS then gives such a frame its fallback scale and flags it). Everything runs in
float32 with autocast off, takes device and dtype from its inputs and has no parameters.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from selftof.geometry.errors import ShapeError
from selftof.geometry.zones import upsample_zones, zone_size

__all__ = [
    "EMPTY_FRAME_DEPTH",
    "GUIDED_REFERENCE_HEIGHT",
    "PUBLISHED_GUIDED_EPS",
    "PUBLISHED_GUIDED_RADIUS_PX",
    "bilinear_zones",
    "box_filter",
    "fill_invalid_zones",
    "guided_filter",
    "guided_zones",
    "scaled_guided_radius",
]

EMPTY_FRAME_DEPTH = 1.0
"""Base depth of a frame with no valid zone (relative units: MMS gives it a fallback scale)."""
GUIDED_REFERENCE_HEIGHT = 256
"""Input height at which the published guided-filter radius holds (the paper's 256x256)."""
PUBLISHED_GUIDED_RADIUS_PX = 10
"""The published comparison's guided-filter radius, at `GUIDED_REFERENCE_HEIGHT`."""
PUBLISHED_GUIDED_EPS = 1.0
"""The published comparison's eps, in squared units of the guide scaled to [0, 1]."""
MIN_WEIGHT = 1e-6
"""Interpolation weight below which a pixel counts as seeing no valid zone (the baseline's)."""
MIN_DEPTH_M = 1e-3
"""Depth floor before inverting for the guided filter (the baseline's)."""
MIN_INVERSE_DEPTH = 1e-6
"""Floor of the filtered inverse depth before inverting back (the baseline's)."""


def scaled_guided_radius(radius_at_reference_px: int, height_px: int) -> int:
    """Return a guided-filter radius given at a 256 px image height, scaled to `height_px`
    (at least 1): the paper's 10 px is 5 px at 128 and 19 px at 480."""
    return max(1, round(radius_at_reference_px * height_px / GUIDED_REFERENCE_HEIGHT))


def _zone_inputs(
    tof_depth_m: torch.Tensor, tof_valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Return (depth (B, 1, R, C) float32, 0 where unusable; usable (B, 1, R, C) bool)."""
    if tof_depth_m.dim() == 3:
        tof_depth_m = tof_depth_m.unsqueeze(1)
    if tof_valid.dim() == 3:
        tof_valid = tof_valid.unsqueeze(1)
    if tof_depth_m.dim() != 4 or tof_depth_m.shape[1] != 1:
        raise ShapeError(f"tof_depth_m must be (B, 1, R, C), got {tuple(tof_depth_m.shape)}")
    if tof_valid.shape != tof_depth_m.shape:
        raise ShapeError(
            f"tof_valid {tuple(tof_valid.shape)} must match tof_depth_m {tuple(tof_depth_m.shape)}"
        )
    depth = tof_depth_m.float()
    usable = tof_valid.bool() & torch.isfinite(depth) & (depth > 0)
    return torch.where(usable, depth, torch.zeros_like(depth)), usable


def fill_invalid_zones(tof_depth_m: torch.Tensor, tof_valid: torch.Tensor) -> torch.Tensor:
    """Give every invalid zone the depth of its nearest valid zone: (B, 1, R, C) float32.

    Grid distance, ties to the first valid zone in row-major order (as the numpy baseline). A
    frame without a valid zone gets `EMPTY_FRAME_DEPTH` everywhere.
    """
    depth, usable = _zone_inputs(tof_depth_m, tof_valid)
    batch, _, rows, cols = depth.shape
    r, c = torch.meshgrid(
        torch.arange(rows, device=depth.device),
        torch.arange(cols, device=depth.device),
        indexing="ij",
    )
    cells = torch.stack([r.flatten(), c.flatten()], dim=-1)  # (N, 2)
    dist = (cells[:, None] - cells[None]).square().sum(dim=-1).float()  # (N, N), exact integers
    flat_usable = usable.reshape(batch, 1, -1)  # (B, 1, N) over source zones
    inf = torch.full_like(dist, float("inf"))
    masked = torch.where(flat_usable, dist.unsqueeze(0), inf)  # (B, N target, N source)
    # argmin returns the first minimum: the first valid zone in row-major order on ties.
    nearest = masked.argmin(dim=-1)  # (B, N)
    filled = torch.gather(depth.reshape(batch, -1), 1, nearest)
    has_any = flat_usable.any(dim=-1)  # (B, 1)
    filled = torch.where(has_any, filled, torch.full_like(filled, EMPTY_FRAME_DEPTH))
    return filled.reshape(batch, 1, rows, cols)


def bilinear_zones(
    tof_depth_m: torch.Tensor, tof_valid: torch.Tensor, size: tuple[int, int]
) -> torch.Tensor:
    """Interpolate the valid zones bilinearly to depth (B, 1, H, W) float32, metres.

    `tof_depth_m`, `tof_valid` (B, 1, R, C) (or (B, R, C)); `size` (H, W) is tiled by the zones.
    Zone values sit at zone centres; borders hold the edge zones' values.
    """
    depth, usable = _zone_inputs(tof_depth_m, tof_valid)
    zone_size(size[0], size[1], (depth.shape[-2], depth.shape[-1]))
    with torch.autocast(device_type=depth.device.type, enabled=False):
        weight = usable.float()
        # torch's bilinear resize without corner alignment puts values at zone centres and
        # clamps at the borders: the baseline's interpolation matrices exactly.
        both = F.interpolate(
            torch.cat([depth * weight, weight], dim=1),
            size=size,
            mode="bilinear",
            align_corners=False,
        )
        num, den = both[:, :1], both[:, 1:]
        nearest = upsample_zones(fill_invalid_zones(depth, usable), size)
        seen = den > MIN_WEIGHT
        return torch.where(seen, num / den.clamp_min(MIN_WEIGHT), nearest)


def box_filter(x: torch.Tensor, radius: int) -> torch.Tensor:
    """Return the mean of every (2r+1) x (2r+1) window of x (B, C, H, W), same size.

    The border is mirrored with the edge pixel repeated (OpenCV's BORDER_REFLECT, which
    `cv2.ximgproc.guidedFilter` uses); the window is separable, one axis at a time, each a
    depthwise convolution (about twice as fast as average pooling on CPU).
    """
    if x.dim() != 4:
        raise ShapeError(f"expected (B, C, H, W), got {tuple(x.shape)}")
    if radius < 1:
        raise ShapeError(f"box filter radius must be at least 1, got {radius}")
    size = 2 * radius + 1
    channels = x.shape[1]
    out = x
    for dim in (-2, -1):
        n = out.shape[dim]
        # Mirror index of every padded position: -1 -> 0, -2 -> 1, n -> n-1, ...; repeat the
        # mirror when the radius exceeds the side.
        pos = torch.arange(-radius, n + radius, device=x.device)
        period = 2 * n
        pos = pos % period
        pos = torch.where(pos >= n, period - 1 - pos, pos)
        padded = out.index_select(dim, pos)
        shape = (channels, 1, size, 1) if dim == -2 else (channels, 1, 1, size)
        kernel = torch.full(shape, 1.0 / size, dtype=x.dtype, device=x.device)
        out = F.conv2d(padded, kernel, groups=channels)
    return out


def guided_filter(guide: torch.Tensor, src: torch.Tensor, radius: int, eps: float) -> torch.Tensor:
    """Filter src (B, 1, H, W) guided by a colour image (B, 3, H, W): (B, 1, H, W) float32.

    He et al. 2010, colour guide: per window, src ~ a^T I + b with a = (Sigma + eps U)^-1
    cov(I, src); the output averages the a and b of every window over a pixel. `eps` is in the
    guide's squared units.
    """
    if guide.dim() != 4 or guide.shape[1] != 3:
        raise ShapeError(f"guide must be (B, 3, H, W), got {tuple(guide.shape)}")
    if src.dim() != 4 or src.shape[1] != 1 or src.shape[-2:] != guide.shape[-2:]:
        raise ShapeError(f"src must be (B, 1, H, W) like the guide, got {tuple(src.shape)}")
    with torch.autocast(device_type=guide.device.type, enabled=False):
        # The filter does not see a constant offset of the guide or of src (covariances
        # ignore it, b absorbs it); centring each image on its mean keeps E[xy] - E[x]E[y]
        # from cancelling in float32 (about 13x closer to a float64 filter on a simulated
        # session at eps 1e-4), so runtimes that sum in another order agree.
        g = guide.float()
        g = g - g.mean(dim=(2, 3), keepdim=True)
        p = src.float()
        p_mean = p.mean(dim=(2, 3), keepdim=True)
        p = p - p_mean
        batch, _, height, width = g.shape
        # Products of guide channels (6 unique) and with src (3), box-filtered in one call.
        pairs = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
        stack = torch.cat(
            [g, p, g * p, *(g[:, i : i + 1] * g[:, j : j + 1] for i, j in pairs)], dim=1
        )
        means = box_filter(stack, radius)
        mean_i, mean_p = means[:, 0:3], means[:, 3:4]
        cov_ip = means[:, 4:7] - mean_i * mean_p
        cov = {
            pair: means[:, 7 + k] - mean_i[:, pair[0]] * mean_i[:, pair[1]]
            for k, pair in enumerate(pairs)
        }
        # Stacked rather than written into place: the same values, and no scatter per entry
        # in an exported graph.
        entries = [cov[(min(i, j), max(i, j))] for i in range(3) for j in range(3)]
        sigma = torch.stack(entries, dim=-1).reshape(batch, height, width, 3, 3)
        sigma = sigma + eps * torch.eye(3, dtype=g.dtype, device=g.device)
        rhs = cov_ip.permute(0, 2, 3, 1).unsqueeze(-1)  # (B, H, W, 3, 1)
        a = torch.linalg.solve(sigma, rhs).squeeze(-1).permute(0, 3, 1, 2)  # (B, 3, H, W)
        b = mean_p - (a * mean_i).sum(dim=1, keepdim=True)
        ab = box_filter(torch.cat([a, b], dim=1), radius)
        return (ab[:, :3] * g).sum(dim=1, keepdim=True) + ab[:, 3:] + p_mean


def guided_zones(
    tof_depth_m: torch.Tensor,
    tof_valid: torch.Tensor,
    image: torch.Tensor,
    radius: int,
    eps: float,
    guide_range: float = 1.0,
) -> torch.Tensor:
    """Upsample the zones with the guided filter of the published comparison: (B, 1, H, W).

    The nearest-upsampled zones (invalid ones filled from the nearest valid zone) are filtered
    as inverse depth, guided by `image` (B, 3, H, W) in [0, 1] scaled by `guide_range` (1: the
    published setting), `radius` px and `eps` in squared guide units; returns float32 metres.
    """
    if image.dim() != 4 or image.shape[1] != 3:
        raise ShapeError(f"image must be (B, 3, H, W), got {tuple(image.shape)}")
    depth, usable = _zone_inputs(tof_depth_m, tof_valid)
    size = (image.shape[-2], image.shape[-1])
    with torch.autocast(device_type=image.device.type, enabled=False):
        near = upsample_zones(fill_invalid_zones(depth, usable), size)
        inverse = 1.0 / near.clamp_min(MIN_DEPTH_M)
        filtered = guided_filter(image.float() * guide_range, inverse, radius, eps)
        return 1.0 / filtered.clamp_min(MIN_INVERSE_DEPTH)
