"""Fusion of RGB and ToF features: addition (SelfToF) and guided feature fusion (SelfToF*).

ToF features live at the zone grid (R x C); RGB features at their encoder scale. Addition
nearest-upsamples the ToF features to the RGB size. Guided feature fusion (SelfToF* Sec. III-D,
Fig. 6) first lets every zone gather ToF features from the zones whose RGB content (and position)
resembles its own:

1. downsample the RGB feature to the zone grid and flatten to R*C tokens. The paper's ablation
   (Table VI) compares a regular convolution, a depthwise convolution and average pooling, and
   keeps average pooling (best, and free of parameters); all three are here (`downsample`);
2. add a fixed sinusoidal position encoding (Vaswani et al.) of the token index to the RGB tokens;
3. Q = W_q rgb, K = W_k rgb, V = W_v tof (linear, no bias);
4. affinity = softmax(Q K^T) over keys, one head;
5. propagated = affinity V, back on the grid; output = rgb + tof + propagated, both upsampled.

The published code scales the logits by neither 1/sqrt(C) nor masks the invalid zones' keys; both
are options here, off by default.

The paper does not give the convolutions' kernels. Ours keep the weights independent of the input
size (a checkpoint's config holds no image size): the feature is first area-resized to twice the
grid, then a 3x3 convolution of stride 2 (padding 1) takes it to the grid, every output channel
from all input channels (`conv`) or from its own channel only (`dwconv`, groups = C). At the
paper's 256x256 input the feature of the fourth scale is exactly twice the grid, so there the
convolution does all of the learned downsampling.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "DOWNSAMPLES",
    "AddFusion",
    "Downsample",
    "GuidedFeatureFusion",
    "add_grid",
    "position_encoding",
    "resize_grid",
    "sinusoidal_encoding",
]

POSITION_BASE = 10000.0
"""Wavelength base of the sinusoidal position encoding (Vaswani et al. 2017)."""

Downsample = Literal["avgpool", "conv", "dwconv"]
DOWNSAMPLES: tuple[Downsample, ...] = ("avgpool", "conv", "dwconv")
"""GFF's ways to bring the RGB feature to the zone grid (SelfToF* Table VI)."""
CONV_STRIDE = 2
"""The learned downsamplings halve a feature area-resized to twice the grid."""
CONV_KERNEL = 3
"""Kernel of the learned downsamplings (padding 1: each output sees its 2x2 cell and a border)."""


def add_grid(feature: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Return feature (B, C, H, W) + grid features (B, C, r, c) resized to (H, W) (`resize_grid`).

    Where each grid cell covers a whole block of pixels (H, W multiples of r, c) the nearest
    upsampling is a broadcast over the blocks, added without making the upsampled map.
    """
    batch, chans, height, width = feature.shape
    rows, cols = grid.shape[-2:]
    if height % rows or width % cols:
        return feature + resize_grid(grid, (height, width))
    blocks = feature.reshape(batch, chans, rows, height // rows, cols, width // cols)
    cells = grid.reshape(batch, chans, rows, 1, cols, 1)
    return (blocks + cells).reshape(batch, chans, height, width)


def resize_grid(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize grid features (B, C, r, c) to `size`: nearest when enlarging, area when shrinking."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    big = (max(size[0], x.shape[-2]), max(size[1], x.shape[-1]))
    if tuple(x.shape[-2:]) != big:
        x = F.interpolate(x, size=big, mode="nearest")
    # Feature maps coarser than the zone grid (small inputs): average the zones they cover.
    return x if big == tuple(size) else F.adaptive_avg_pool2d(x, size)


_ENCODINGS: dict[tuple[int, int, torch.dtype, torch.device], torch.Tensor] = {}
"""Position encodings already made: they depend on nothing but their shape, dtype and device."""


def position_encoding(
    n_tokens: int, channels: int, *, dtype: torch.dtype, device: torch.device
) -> torch.Tensor:
    """Return `sinusoidal_encoding`, made once per shape, dtype and device (a constant)."""
    if torch.compiler.is_compiling():
        # torch.export / torch.compile trace the computation (a constant to them) and must not
        # store a traced tensor in the cache.
        return sinusoidal_encoding(n_tokens, channels, dtype=dtype, device=device)
    key = (n_tokens, channels, dtype, device)
    if key not in _ENCODINGS:
        # A normal tensor even when first asked for under inference mode, so that training
        # may use the same cached constant.
        with torch.inference_mode(False), torch.no_grad():
            _ENCODINGS[key] = sinusoidal_encoding(n_tokens, channels, dtype=dtype, device=device)
    return _ENCODINGS[key]


def sinusoidal_encoding(
    n_tokens: int, channels: int, *, dtype: torch.dtype, device: torch.device
) -> torch.Tensor:
    """Return the (n_tokens, channels) encoding: sin on even channels, cos on odd ones."""
    pos = torch.arange(n_tokens, dtype=torch.float32, device=device).unsqueeze(1)
    pair = torch.arange(0, channels, 2, dtype=torch.float32, device=device)
    freq = torch.exp(-math.log(POSITION_BASE) * pair / channels)
    enc = torch.zeros(n_tokens, channels, dtype=torch.float32, device=device)
    enc[:, 0::2] = torch.sin(pos * freq)
    enc[:, 1::2] = torch.cos(pos * freq[: channels // 2])
    return enc.to(dtype)


class AddFusion(nn.Module):
    """Fuse by element-wise addition of the upsampled ToF feature (SelfToF)."""

    def forward(
        self, rgb: torch.Tensor, tof: torch.Tensor, tof_valid: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Return rgb (B, C, H, W) + tof (B, C, R, C) upsampled to (H, W)."""
        return add_grid(rgb, tof)


class GuidedFeatureFusion(nn.Module):
    """SelfToF*'s guided feature fusion at one scale of `channels` channels."""

    def __init__(
        self,
        channels: int,
        scale_logits: bool = False,
        mask_invalid_keys: bool = False,
        downsample: Downsample = "avgpool",
    ) -> None:
        super().__init__()
        if downsample not in DOWNSAMPLES:
            raise ValueError(f"unknown GFF downsampling {downsample!r}; choose {DOWNSAMPLES}")
        self.channels = channels
        self.scale_logits = scale_logits
        self.mask_invalid_keys = mask_invalid_keys
        self.downsample = downsample
        self.down: nn.Conv2d | None = None
        if downsample != "avgpool":
            self.down = nn.Conv2d(
                channels,
                channels,
                CONV_KERNEL,
                stride=CONV_STRIDE,
                padding=CONV_KERNEL // 2,
                groups=channels if downsample == "dwconv" else 1,
            )
        self.query = nn.Linear(channels, channels, bias=False)
        self.key = nn.Linear(channels, channels, bias=False)
        self.value = nn.Linear(channels, channels, bias=False)

    def to_grid(self, rgb: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        """Return the RGB feature (B, C, H, W) downsampled to the zone grid, (B, C, R, C)."""
        if self.down is None:
            return F.adaptive_avg_pool2d(rgb, grid)
        double = (grid[0] * CONV_STRIDE, grid[1] * CONV_STRIDE)
        return self.down(F.adaptive_avg_pool2d(rgb, double))

    def affinity(
        self, rgb: torch.Tensor, grid: tuple[int, int], tof_valid: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Return the zone-to-zone affinity (B, N, N), N = R*C, rows sum to 1 (or 0: no key)."""
        pooled = self.to_grid(rgb, grid)  # (B, C, R, C)
        tokens = pooled.flatten(2).transpose(1, 2)  # (B, N, C)
        tokens = tokens + position_encoding(
            tokens.shape[1], self.channels, dtype=tokens.dtype, device=tokens.device
        )
        logits = (self.query(tokens) @ self.key(tokens).transpose(1, 2)).float()
        if self.scale_logits:
            logits = logits / math.sqrt(self.channels)
        if self.mask_invalid_keys and tof_valid is not None:
            keys = tof_valid.flatten(1).bool()  # (B, N)
            masked = logits.masked_fill(~keys.unsqueeze(1), float("-inf"))
            # A frame without any valid zone has nothing to gather: its affinity is all zero.
            has_key = keys.any(dim=1).reshape(-1, 1, 1)
            attn = torch.softmax(torch.where(has_key, masked, logits), dim=-1)
            return (attn * has_key).to(rgb.dtype)
        # Softmax in float32: without 1/sqrt(C) the logits are large and bf16 would saturate.
        return torch.softmax(logits, dim=-1).to(rgb.dtype)

    def forward(
        self, rgb: torch.Tensor, tof: torch.Tensor, tof_valid: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Fuse rgb (B, C, H, W) with tof (B, C, R, C); tof_valid (B, 1, R, C) masks keys."""
        batch, chans, rows, cols = tof.shape
        attn = self.affinity(rgb, (rows, cols), tof_valid)
        values = self.value(tof.flatten(2).transpose(1, 2))  # (B, N, C)
        propagated = (attn @ values).transpose(1, 2).reshape(batch, chans, rows, cols)
        return add_grid(rgb, tof + propagated)
