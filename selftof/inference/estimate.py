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

__all__ = ["BaselineEstimator", "DepthEstimator", "FrameInput", "ModelEstimator"]


@dataclass(frozen=True)
class FrameInput:
    """One frame as an estimator takes it."""

    image_rgb: npt.NDArray[np.uint8]
    """(H, W, 3) uint8 RGB, cropped to the zone region and resized."""
    zones_m: npt.NDArray[np.float32]
    """(R, C) zone mean depth in metres, 0 where invalid; the zones tile the image."""
    valid: npt.NDArray[np.bool_]
    """(R, C) zone validity."""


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

        self.name = "selftof"
        self.model = model
        self.device = device
        self.autocast = autocast
        self.channels_last = channels_last
        self.net = model.net.to(device).eval()
        if channels_last:
            self.net = self.net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]

    def _autocast(self) -> AbstractContextManager[object]:
        import torch

        if self.autocast is None:
            return nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=self.autocast)

    def estimate(self, frames: Sequence[FrameInput]) -> list[npt.NDArray[np.float32]]:
        """Return one depth map per frame at the model input size; NaN for a frame whose zones
        give no scale."""
        import torch

        from selftof.models.predict import metric_depth

        if not frames:
            return []
        # A NCHW view of NHWC memory is channels-last already; the float copy keeps that layout.
        images = torch.from_numpy(np.stack([f.image_rgb for f in frames])).to(self.device)
        image = images.permute(0, 3, 1, 2).float().div_(255.0)
        if not self.channels_last:
            image = image.contiguous()
        zones = torch.from_numpy(np.stack([f.zones_m for f in frames])).to(self.device)
        valid = torch.from_numpy(np.stack([f.valid for f in frames])).to(self.device)
        with torch.inference_mode():
            with self._autocast():
                result = metric_depth(
                    self.net, image, zones[:, None], valid[:, None], fallback_scale=float("nan")
                )
            depth = result.depth_m[:, 0].float()
            depth = torch.where(result.no_scale[:, None, None], float("nan"), depth)
            out = depth.cpu().numpy()
        return [np.asarray(d, np.float32) for d in out]
