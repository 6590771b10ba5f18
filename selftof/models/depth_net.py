"""DepthNet: RGB encoder + ToF encoder + fusion + Monodepth2-style decoder -> disparity.

Two heads (`ModelConfig.head`). `absolute` (the paper): a sigmoid disparity. `residual` (issue
#12): the decoder's raw output is a per-pixel log-depth correction c = b tanh(raw / b) of an
upsampling of the valid zones (bilinear or guided filter, `selftof.geometry.upsample`), depth =
base * exp(c). Its last conv starts at zero, so the untrained net outputs exactly the upsampling.
The `blend` base is a per-pixel geometric mean guided^a * bilinear^(1 - a) of the two, a from a
second one-channel head (the gate) beside the correction.
Both heads return the disparity that `disp_to_depth` maps to their depth, so MMS, the losses and
inference apply unchanged.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from selftof.geometry import (
    GUIDED_REFERENCE_HEIGHT,
    bilinear_zones,
    depth_to_disp,
    disp_to_depth,
    guided_zones,
    scaled_guided_radius,
)
from selftof.models._checks import check_image, check_tof
from selftof.models.config import ModelConfig
from selftof.models.fusion import AddFusion, GuidedFeatureFusion
from selftof.models.resnet import ResNetEncoder
from selftof.models.tof_encoder import ToFEncoder

_MIN_BASE_M = 1e-6
"""Floor of each blended base before its logarithm (both are positive; this only guards)."""

__all__ = [
    "GUIDED_REFERENCE_HEIGHT",
    "ConvBlock",
    "DepthDecoder",
    "DepthNet",
    "build_depth_net",
    "make_fusion",
]


class ConvBlock(nn.Module):
    """Reflection-padded 3x3 conv, optionally followed by ELU (Monodepth2's decoder block)."""

    def __init__(self, in_channels: int, out_channels: int, elu: bool = True) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 3)
        self.elu = elu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply the block, keeping the spatial size."""
        y = self.conv(F.pad(x, (1, 1, 1, 1), mode="reflect"))
        return F.elu(y) if self.elu else y


class DepthDecoder(nn.Module):
    """Monodepth2's depth decoder with a single (full-resolution) sigmoid disparity head.

    For scale i = 4..0: block, nearest x2 upsampling, concatenation with encoder feature i - 1
    (for i > 0), block. The encoder features are at strides 2..32, so the output is at stride 1.
    """

    def __init__(
        self,
        encoder_channels: tuple[int, ...],
        channels: tuple[int, ...] = (16, 32, 64, 128, 256),
        gate: bool = False,
    ) -> None:
        super().__init__()
        if len(encoder_channels) != len(channels):
            raise ValueError("the decoder needs one channel count per encoder scale")
        n = len(channels)
        self.first = nn.ModuleList()
        self.second = nn.ModuleList()
        for i in range(n):
            c_in = encoder_channels[-1] if i == n - 1 else channels[i + 1]
            self.first.append(ConvBlock(c_in, channels[i]))
            skip = encoder_channels[i - 1] if i > 0 else 0
            self.second.append(ConvBlock(channels[i] + skip, channels[i]))
        self.head = ConvBlock(channels[0], 1, elu=False)
        self.gate = ConvBlock(channels[0], 1, elu=False) if gate else None
        """The blend base's second head (raw logits of the guided filter's share), or None."""

    def _last_features(self, features: list[torch.Tensor]) -> torch.Tensor:
        x = features[-1]
        for i in reversed(range(len(self.first))):
            x = F.interpolate(self.first[i](x), scale_factor=2.0, mode="nearest")
            if i > 0:
                x = torch.cat([x, features[i - 1]], dim=1)
            x = self.second[i](x)
        return x

    def logits(self, features: list[torch.Tensor]) -> torch.Tensor:
        """Decode encoder features (finest first) into the raw float32 head output (B, 1, H, W)."""
        return self.logits_and_gate(features)[0]

    def logits_and_gate(
        self, features: list[torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Return the raw float32 head output and gate logits (each (B, 1, H, W); no gate: None)."""
        x = self._last_features(features)
        # The heads in float32 even under autocast: depth, MMS and the losses read them so.
        with torch.autocast(device_type=x.device.type, enabled=False):
            x = x.float()
            return self.head(x), None if self.gate is None else self.gate(x)

    def forward(self, features: list[torch.Tensor]) -> torch.Tensor:
        """Decode encoder features (finest first) into float32 disparity (B, 1, H, W) in (0, 1)."""
        return torch.sigmoid(self.logits(features))


def make_fusion(cfg: ModelConfig, channels: int) -> nn.Module:
    """Return the fusion module the config names, for features of `channels` channels."""
    if cfg.fusion == "gff":
        return GuidedFeatureFusion(
            channels, cfg.gff_scale_logits, cfg.gff_mask_invalid_keys, cfg.gff_downsample
        )
    return AddFusion()


class DepthNet(nn.Module):
    """Predict disparity from an RGB image and (unless Monodepth2) the ToF zones."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = ResNetEncoder(n_input_images=1)
        self.tof_encoder: ToFEncoder | None = None
        self.fusions = nn.ModuleList()
        if cfg.uses_tof:
            self.tof_encoder = ToFEncoder(
                in_channels=1,
                channels=self.encoder.channels,
                submanifold=cfg.tof_encoder == "submanifold",
                backend=cfg.tof_backend,
            )
            self.fusions.extend(make_fusion(cfg, c) for c in self.encoder.channels)
        blend = cfg.head == "residual" and cfg.residual_base == "blend"
        self.decoder = DepthDecoder(self.encoder.channels, cfg.decoder_channels, gate=blend)
        if cfg.head == "residual":
            self.start_at_base()

    def start_at_base(self) -> None:
        """Zero the head's last conv: a residual net then outputs exactly its base upsampling.

        The last layer's weights still get gradients, the rest of the net from the first step on.
        A blend base's gate starts too (`start_gate`).
        """
        last = self.decoder.head.conv
        with torch.no_grad():
            nn.init.zeros_(last.weight)
            if last.bias is not None:
                nn.init.zeros_(last.bias)
        self.start_gate()

    def start_gate(self) -> None:
        """Start a blend base's gate at the config's share of the guided filter everywhere
        (weights zero, bias its logit); no gate: nothing."""
        if self.decoder.gate is None:
            return
        conv = self.decoder.gate.conv
        share = self.cfg.residual_blend_start
        with torch.no_grad():
            nn.init.zeros_(conv.weight)
            if conv.bias is not None:
                conv.bias.fill_(math.log(share / (1.0 - share)))

    def forward(
        self,
        image: torch.Tensor,
        tof_depth_m: torch.Tensor | None = None,
        tof_valid: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Return float32 disparity (B, 1, H, W) in [0, 1] (`disp_to_depth` gives its depth).

        `image` (B, 3, H, W) in [0, 1], H and W multiples of 32; `tof_depth_m` (B, 1, R, C)
        metres, 0 where invalid, and `tof_valid` (B, 1, R, C) bool (default: depth > 0); the ToF
        arguments are ignored by the Monodepth2 preset.
        """
        check_image(image, 3, self.cfg.grid if self.tof_encoder is not None else None)
        features = self.encoder(image)
        if self.tof_encoder is None:
            return self.decoder(features)
        depth, valid = check_tof(tof_depth_m, tof_valid, image.shape[0], self.cfg.grid)
        tof_features = self.tof_encoder(depth.to(image.dtype), valid)
        features = [
            fuse(rgb, tof, valid)
            for fuse, rgb, tof in zip(self.fusions, features, tof_features, strict=True)
        ]
        if self.cfg.head == "absolute":
            return self.decoder(features)
        raw, gate = self.decoder.logits_and_gate(features)
        with torch.autocast(device_type=raw.device.type, enabled=False):
            bound = self.cfg.residual_max_log
            correction = bound * torch.tanh(raw / bound)
            depth_rel = self.base_depth(image, depth, valid, gate) * torch.exp(correction)
            return depth_to_disp(depth_rel, self.cfg.min_depth, self.cfg.max_depth)

    def guided_radius(self, height: int) -> int:
        """Return the residual base's guided-filter radius in pixels at this input height."""
        return scaled_guided_radius(self.cfg.residual_guided_radius_px, height)

    def base_depth(
        self,
        image: torch.Tensor,
        tof_depth_m: torch.Tensor,
        tof_valid: torch.Tensor,
        gate: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Return the residual head's base: the zones upsampled to float32 depth (B, 1, H, W).

        Metres; a frame without a valid zone gets `selftof.geometry.EMPTY_FRAME_DEPTH` (and
        then MMS's fallback scale). The blend base needs the gate's logits (B, 1, H, W).
        """
        size = (image.shape[-2], image.shape[-1])
        if self.cfg.residual_base == "bilinear":
            return bilinear_zones(tof_depth_m, tof_valid, size)
        guided = guided_zones(
            tof_depth_m,
            tof_valid,
            image,
            self.guided_radius(size[0]),
            self.cfg.residual_guided_eps,
            self.cfg.residual_guide_range,
        )
        if self.cfg.residual_base == "guided":
            return guided
        if gate is None:
            raise ValueError("the blend base needs the gate's logits")
        share = torch.sigmoid(gate.float())
        bilinear = bilinear_zones(tof_depth_m, tof_valid, size)
        log_base = share * torch.log(guided.clamp_min(_MIN_BASE_M))
        log_base = log_base + (1.0 - share) * torch.log(bilinear.clamp_min(_MIN_BASE_M))
        return torch.exp(log_base)

    def disp_to_depth(self, disp: torch.Tensor) -> torch.Tensor:
        """Map this net's disparity to (relative) depth with the config's bounds."""
        return disp_to_depth(disp, self.cfg.min_depth, self.cfg.max_depth)


def build_depth_net(cfg: ModelConfig) -> DepthNet:
    """Build the DepthNet the config describes (random init; see `load_pretrained`)."""
    return DepthNet(cfg)
