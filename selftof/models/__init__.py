"""The SelfToF / SelfToF* networks: ResNet18, ToF encoders, fusion, DepthNet and PoseNet."""

from __future__ import annotations

from torch import nn

from selftof.models.config import MODEL_PRESETS, ModelConfig, model_preset
from selftof.models.depth_net import DepthDecoder, DepthNet, build_depth_net
from selftof.models.fusion import AddFusion, GuidedFeatureFusion
from selftof.models.pose_net import PoseDecoder, PoseNet, build_pose_net
from selftof.models.predict import MetricDepth, metric_depth
from selftof.models.resnet import (
    IMAGENET_RESNET18_URL,
    ResNetEncoder,
    load_resnet18_weights,
)
from selftof.models.tof_encoder import MaskedBatchNorm2d, ToFEncoder, spconv_available

__all__ = [
    "IMAGENET_RESNET18_URL",
    "MODEL_PRESETS",
    "AddFusion",
    "DepthDecoder",
    "DepthNet",
    "GuidedFeatureFusion",
    "MaskedBatchNorm2d",
    "MetricDepth",
    "ModelConfig",
    "PoseDecoder",
    "PoseNet",
    "ResNetEncoder",
    "ToFEncoder",
    "build_depth_net",
    "build_pose_net",
    "load_pretrained",
    "load_resnet18_weights",
    "metric_depth",
    "model_preset",
    "spconv_available",
]


def load_pretrained(net: nn.Module, source: str) -> None:
    """Load ImageNet ResNet18 weights (path, URL or `imagenet`) into a net's RGB encoder."""
    encoder = getattr(net, "encoder", None)
    if not isinstance(encoder, ResNetEncoder):
        raise TypeError(f"{type(net).__name__} has no ResNet18 encoder")
    load_resnet18_weights(encoder, source)
