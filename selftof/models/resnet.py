"""ResNet18 encoder (He et al. 2016) with torchvision's parameter names, and its weight loading.

Module and parameter names follow torchvision's `resnet18` (conv1, bn1, layer1.0.conv1, ...,
layer4.1.bn2, downsample.0/.1) so a user's ImageNet state dict loads as is; the classifier (`fc`)
is not part of the encoder and is dropped on load. As in Monodepth2, the encoder returns the
features after the stem (stride 2) and after each of the four stages (strides 4, 8, 16, 32), with
[64, 64, 128, 256, 512] channels, and normalises its [0, 1] input by (x - 0.45) / 0.225.
"""

from __future__ import annotations

import urllib.error
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from selftof.errors import CheckpointError

__all__ = [
    "IMAGENET_RESNET18_URL",
    "RESNET18_CHANNELS",
    "ResNetEncoder",
    "load_resnet18_weights",
]

IMAGENET_RESNET18_URL = "https://download.pytorch.org/models/resnet18-f37072fd.pth"
"""torchvision's ImageNet ResNet18 weights (`ResNet18_Weights.IMAGENET1K_V1`)."""
RESNET18_CHANNELS: tuple[int, ...] = (64, 64, 128, 256, 512)
"""Channels of the five feature maps, strides 2, 4, 8, 16, 32."""
INPUT_MEAN = 0.45
"""Monodepth2's input normalisation: (x - 0.45) / 0.225 on [0, 1] images."""
INPUT_STD = 0.225
STAGE_BLOCKS = (2, 2, 2, 2)
"""ResNet18: two basic blocks per stage."""
STEM_CHANNELS = 64
STEM_KERNEL = 7


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (ResNet's basic block)."""

    def __init__(self, in_channels: int, out_channels: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_channels != out_channels:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride, bias=False),
                nn.BatchNorm2d(out_channels),
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply the block to x (B, C_in, H, W) -> (B, C_out, H/stride, W/stride)."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNetEncoder(nn.Module):
    """ResNet18 feature encoder over `n_input_images` stacked RGB images.

    `n_input_images` = 2 is the PoseNet's encoder: its first convolution takes 6 channels.
    """

    def __init__(self, n_input_images: int = 1) -> None:
        super().__init__()
        if n_input_images < 1:
            raise ValueError(f"n_input_images must be >= 1, got {n_input_images}")
        self.n_input_images = n_input_images
        self.channels: tuple[int, ...] = RESNET18_CHANNELS
        self.conv1 = nn.Conv2d(
            3 * n_input_images, STEM_CHANNELS, STEM_KERNEL, 2, STEM_KERNEL // 2, bias=False
        )
        self.bn1 = nn.BatchNorm2d(STEM_CHANNELS)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        stages = []
        in_ch = STEM_CHANNELS
        for i, (out_ch, n_blocks) in enumerate(
            zip(RESNET18_CHANNELS[1:], STAGE_BLOCKS, strict=True)
        ):
            stride = 1 if i == 0 else 2
            blocks = [BasicBlock(in_ch, out_ch, stride)]
            blocks += [BasicBlock(out_ch, out_ch, 1) for _ in range(n_blocks - 1)]
            stages.append(nn.Sequential(*blocks))
            in_ch = out_ch
        self.layer1, self.layer2, self.layer3, self.layer4 = stages
        self._init_weights()

    def _init_weights(self) -> None:
        """Initialise as torchvision does (He init for convs, unit BN)."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        """Encode images (B, 3n, H, W) in [0, 1] into five maps (B, C_i, H / 2^i+1, W / 2^i+1)."""
        x = (images - INPUT_MEAN) / INPUT_STD
        f0 = self.relu(self.bn1(self.conv1(x)))
        f1 = self.layer1(self.maxpool(f0))
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        f4 = self.layer4(f3)
        return [f0, f1, f2, f3, f4]


def _read_state_dict(source: str) -> Mapping[str, torch.Tensor]:
    """Load a state dict from a local path, `imagenet`, or an http(s) URL (through torch.hub)."""
    url = IMAGENET_RESNET18_URL if source == "imagenet" else source
    if url.startswith(("http://", "https://")):
        try:
            loaded = torch.hub.load_state_dict_from_url(
                url, map_location="cpu", progress=False, check_hash=False
            )
        except (urllib.error.URLError, OSError, RuntimeError) as err:
            raise CheckpointError(
                f"cannot download ResNet18 weights from {url} ({err}); on a machine without "
                "network, download the file elsewhere and pass its path"
            ) from None
    else:
        path = Path(source).expanduser()
        if not path.is_file():
            raise CheckpointError(f"ResNet18 weights file {path} does not exist")
        try:
            loaded = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:  # torch raises many types for a corrupt or foreign file
            raise CheckpointError(f"cannot read ResNet18 weights from {path}: {err}") from None
    if isinstance(loaded, Mapping) and "state_dict" in loaded:
        loaded = loaded["state_dict"]
    if not isinstance(loaded, Mapping) or not all(
        isinstance(v, torch.Tensor) for v in loaded.values()
    ):
        raise CheckpointError(f"{source} does not hold a state dict of tensors")
    return loaded


def load_resnet18_weights(encoder: ResNetEncoder, source: str) -> None:
    """Load ImageNet-style ResNet18 weights into `encoder` from a path, a URL or `imagenet`.

    The keys are torchvision's; `fc.*` is ignored. For an encoder over n stacked images the first
    convolution's weights are repeated n times along the input channels and divided by n, so the
    response to n identical images equals the pretrained response (Monodepth2's convention).
    """
    state = {k: v for k, v in _read_state_dict(source).items() if not k.startswith("fc.")}
    own = encoder.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        detail = ", ".join(
            part
            for part in (
                f"missing {', '.join(missing[:3])}" if missing else "",
                f"unexpected {', '.join(unexpected[:3])}" if unexpected else "",
            )
            if part
        )
        raise CheckpointError(f"{source} is not a torchvision ResNet18 state dict ({detail})")
    n = encoder.n_input_images
    if n > 1:
        state["conv1.weight"] = state["conv1.weight"].repeat(1, n, 1, 1) / n
    for key, value in state.items():
        if value.shape != own[key].shape:
            raise CheckpointError(
                f"{source}: {key} has shape {tuple(value.shape)}, expected {tuple(own[key].shape)}"
            )
    encoder.load_state_dict(state, strict=True)
