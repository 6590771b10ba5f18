"""Depth estimators for enhancement: a trained DepthNet (batched, on any device) or a baseline.

Both take frames already laid out by the zone layout (the image cropped to the zones' region and
resized, the zones in the model's order) and return dense metric depth in metres, NaN where there
is none, at the size of the images they were given.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from selftof.errors import UsageError
from selftof.evaluation.baselines import BASELINES, BaselineConfig, upsample_zones

if TYPE_CHECKING:  # torch loads only when a model runs: baselines start fast
    import torch

    from selftof.models.loading import LoadedModel
    from selftof.models.onnx import OnnxModel

__all__ = [
    "BaselineEstimator",
    "DepthEstimator",
    "FrameInput",
    "ModelEstimator",
    "OnnxEstimator",
    "stack_frames",
]


@dataclass(frozen=True)
class FrameInput:
    """One frame as an estimator takes it."""

    image_rgb: npt.NDArray[np.uint8]
    """(H, W, 3) uint8 RGB, cropped to the zone region and resized."""
    zones_m: npt.NDArray[np.float32]
    """(R, C) zone mean depth in metres, 0 where invalid; the zones tile the image."""
    valid: npt.NDArray[np.bool_]
    """(R, C) zone validity."""


def stack_frames(
    frames: Sequence[FrameInput],
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Return the frames as a model takes them: images (B, H, W, 3) uint8, zones (B, R, C)
    float32 metres and validity (B, R, C) bool."""
    images = np.stack([f.image_rgb for f in frames])
    zones = np.stack([f.zones_m for f in frames]).astype(np.float32, copy=False)
    valid = np.stack([f.valid for f in frames]).astype(bool, copy=False)
    return images, zones, valid


class DepthEstimator(Protocol):
    """Dense metric depth from laid-out frames."""

    name: str

    def estimate(self, frames: Sequence[FrameInput]) -> list[npt.NDArray[np.float32]]:
        """Return one (H, W) float32 depth map in metres per frame, NaN where there is none."""
        ...


class BaselineEstimator:
    """Upsample the zones with a classic method (nearest, bilinear, guided filter)."""

    def __init__(self, method: str, cfg: BaselineConfig | None = None) -> None:
        if method not in BASELINES:
            raise UsageError(f"unknown baseline {method!r}; choose from {', '.join(BASELINES)}")
        self.name = method
        self.cfg = cfg or BaselineConfig()

    def estimate(self, frames: Sequence[FrameInput]) -> list[npt.NDArray[np.float32]]:
        """Return one depth map per frame at its image's size."""
        return [
            upsample_zones(self.name, f.zones_m, f.valid, f.image_rgb, self.cfg) for f in frames
        ]


class ModelEstimator:
    """Run a trained DepthNet with MMS scale recovery from the zones, a batch at a time.

    `autocast` is the dtype to run the convolutions in (None: float32); the scale recovery runs
    in float32 either way (`metric_depth` casts the disparity first). `channels_last` stores
    activations NHWC, which oneDNN's bf16/AMX kernels and GPU tensor cores prefer.
    """

    def __init__(
        self,
        model: LoadedModel,
        device: torch.device,
        autocast: torch.dtype | None = None,
        channels_last: bool = False,
    ) -> None:
        import torch

        from selftof.models.predict import FrameDepth

        self.name = "selftof"
        self.model = model
        self.device = device
        self.autocast = autocast
        self.channels_last = channels_last
        self.net = model.net.to(device).eval()
        if channels_last:
            self.net = self.net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.graph = FrameDepth(self.net, channels_last)

    def _autocast(self) -> AbstractContextManager[object]:
        import torch

        if self.autocast is None:
            return nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=self.autocast)

    def estimate(self, frames: Sequence[FrameInput]) -> list[npt.NDArray[np.float32]]:
        """Return one depth map per frame at the model input size; NaN for a frame whose zones
        give no scale."""
        import torch

        if not frames:
            return []
        images, zones, valid = stack_frames(frames)
        with torch.inference_mode(), self._autocast():
            depth = self.graph(
                torch.from_numpy(images).to(self.device),
                torch.from_numpy(zones).to(self.device),
                torch.from_numpy(valid).to(self.device),
            )
            out = depth.float().cpu().numpy()
        return [np.asarray(d, np.float32) for d in out]


class OnnxEstimator:
    """Run an ONNX graph `selftof export --format onnx` wrote (DepthNet and MMS) with
    onnxruntime on the CPU, a batch at a time; the same inputs and output as `ModelEstimator`.
    `threads`: onnxruntime's intra-op threads (None: one per core)."""

    def __init__(self, model: OnnxModel, threads: int | None = None) -> None:
        from selftof.models.onnx import ONNX_INPUTS, onnx_session

        self.name = "selftof"
        self.model = model
        self.session = onnx_session(model.path, threads)
        self._inputs = ONNX_INPUTS

    def estimate(self, frames: Sequence[FrameInput]) -> list[npt.NDArray[np.float32]]:
        """Return one depth map per frame at the model input size; NaN for a frame whose zones
        give no scale."""
        if not frames:
            return []
        feeds = dict(zip(self._inputs, stack_frames(frames), strict=True))
        (depth,) = self.session.run(None, feeds)
        return [np.asarray(d, np.float32) for d in depth]
