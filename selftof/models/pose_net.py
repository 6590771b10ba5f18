"""PoseNet: 6-channel ResNet18 + 2-channel ToF encoder fused at the last scale + pose decoder.

Pairs are (earlier, later) in temporal order, RGB and ToF alike (the published code feeds the
later pair's ToF as [t+k, t] against RGB [t, t+k]; we keep both in the same order). The output
`later_T_earlier` maps points from the earlier camera into the later one; `src_T_tgt` turns it
into the transform the warp needs for a source before or after the target.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from selftof.errors import UsageError
from selftof.geometry import invert_se3, se3_from_axis_angle
from selftof.models._checks import check_image, check_tof
from selftof.models.config import ModelConfig
from selftof.models.depth_net import make_fusion
from selftof.models.resnet import ResNetEncoder
from selftof.models.tof_encoder import ToFEncoder

__all__ = ["PoseDecoder", "PoseNet", "build_pose_net"]

POSE_CHANNELS = 256
"""Monodepth2's pose decoder width."""


class PoseDecoder(nn.Module):
    """Monodepth2's pose decoder: 1x1 squeeze, two 3x3 convs, 1x1 to 6, spatial mean, x scale."""

    def __init__(self, in_channels: int, scale: float) -> None:
        super().__init__()
        self.squeeze = nn.Conv2d(in_channels, POSE_CHANNELS, 1)
        self.conv1 = nn.Conv2d(POSE_CHANNELS, POSE_CHANNELS, 3, padding=1)
        self.conv2 = nn.Conv2d(POSE_CHANNELS, POSE_CHANNELS, 3, padding=1)
        self.out = nn.Conv2d(POSE_CHANNELS, 6, 1)
        self.scale = scale

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return float32 (axis_angle (B, 3), translation (B, 3)) from the last feature map."""
        x = F.relu(self.squeeze(feature))
        x = F.relu(self.conv1(x))
        x = F.relu(self.conv2(x))
        # The output layer in float32 even under autocast: small motions need the mantissa.
        with torch.autocast(device_type=x.device.type, enabled=False):
            params = self.scale * self.out(x.float()).mean(dim=(2, 3))
        return params[:, :3], params[:, 3:]


class PoseNet(nn.Module):
    """Predict the relative pose of two frames from their RGB images and ToF zones."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = ResNetEncoder(n_input_images=2)
        self.tof_encoder: ToFEncoder | None = None
        self.fusion: nn.Module | None = None
        if cfg.pose_uses_tof:
            self.tof_encoder = ToFEncoder(
                in_channels=2,
                channels=self.encoder.channels,
                submanifold=cfg.tof_encoder == "submanifold",
                backend=cfg.tof_backend,
            )
            self.fusion = make_fusion(cfg, self.encoder.channels[-1])
        self.decoder = PoseDecoder(self.encoder.channels[-1], cfg.pose_scale)

    def forward(
        self,
        earlier: torch.Tensor,
        later: torch.Tensor,
        earlier_tof_m: torch.Tensor | None = None,
        later_tof_m: torch.Tensor | None = None,
        earlier_valid: torch.Tensor | None = None,
        later_valid: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Return later_T_earlier (B, 4, 4).

        Images (B, 3, H, W) in [0, 1]; zones (B, 1, R, C) metres with validity (B, 1, R, C). The
        ToF encoder sees both frames' zones as two channels; a zone is an active site where
        either frame is valid, and a frame's invalid zone reads 0 as in the dense encoder.
        """
        grid = self.cfg.grid if self.tof_encoder is not None else None
        check_image(earlier, 3, grid)
        check_image(later, 3, grid)
        if earlier.shape != later.shape:
            raise UsageError(f"pose pair shapes differ: {earlier.shape} vs {later.shape}")
        feature = self.encoder(torch.cat([earlier, later], dim=1))[-1]
        if self.tof_encoder is not None and self.fusion is not None:
            batch = earlier.shape[0]
            d0, v0 = check_tof(earlier_tof_m, earlier_valid, batch, self.cfg.grid)
            d1, v1 = check_tof(later_tof_m, later_valid, batch, self.cfg.grid)
            valid = v0 | v1
            tof = self.tof_encoder(torch.cat([d0, d1], dim=1).to(earlier.dtype), valid)[-1]
            feature = self.fusion(feature, tof, valid)
        axis_angle, translation = self.decoder(feature)
        return se3_from_axis_angle(axis_angle, translation)

    def src_T_tgt(
        self,
        target: torch.Tensor,
        source: torch.Tensor,
        source_offset: int,
        target_tof_m: torch.Tensor | None = None,
        source_tof_m: torch.Tensor | None = None,
        target_valid: torch.Tensor | None = None,
        source_valid: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Return src_T_tgt (B, 4, 4) for a source frame `source_offset` frames from the target.

        A source before the target (offset < 0) is the earlier frame of the pair, and the net's
        later_T_earlier = tgt_T_src is inverted; a later source gives src_T_tgt directly.
        """
        if source_offset == 0:
            raise UsageError("a source frame needs a non-zero offset from the target")
        if source_offset < 0:
            tgt_T_src = self(source, target, source_tof_m, target_tof_m, source_valid, target_valid)
            return invert_se3(tgt_T_src)
        return self(target, source, target_tof_m, source_tof_m, target_valid, source_valid)


def build_pose_net(cfg: ModelConfig) -> PoseNet:
    """Build the PoseNet the config describes (random init; see `load_pretrained`)."""
    return PoseNet(cfg)
