"""Depth estimators: a trained DepthNet (torch or onnxruntime) or a classic baseline.

One abstraction (`DepthEstimator`) serves both loops: `selftof enhance` runs one over a log's
frames, `selftof evaluate` scores several on a dataset's (`estimate_batch`). An estimator takes
frames already laid out by the zone layout (the image cropped to the zones' region and resized,
the zones in the model's order) and returns dense depth at the size of the images it was given:
metres, NaN where there is none, or the net's relative units for a model without scale recovery
(`scale_aware` False), which the evaluation median-scales per image.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol, TypeVar

import numpy as np
import numpy.typing as npt

from selftof.errors import UsageError
from selftof.evaluation.baselines import BaselineConfig, upsample_zones
from selftof.evaluation.methods import BASELINES, METHODS, MODEL_METHOD

if TYPE_CHECKING:  # torch loads only when a model runs: baselines start fast
    import torch

    from selftof.data.frames import FrameBatch
    from selftof.models.loading import LoadedModel
    from selftof.models.onnx import OnnxModel

__all__ = [
    "METHODS",
    "MODEL_METHOD",
    "BaselineEstimator",
    "DepthEstimator",
    "FrameInput",
    "ModelEstimator",
    "OnnxEstimator",
    "estimate_batch",
    "stack_frames",
]

FloatArray = npt.NDArray[np.float32]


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
    """Dense depth from laid-out frames."""

    name: str
    """Key in the results (`selftof`, `nearest`, `guided@r5,eps1`, ...)."""
    label: str
    """What tables and figures call it."""
    scale_aware: bool
    """False: the output has no metric scale and is median-scaled per image when scored."""

    def estimate(self, frames: Sequence[FrameInput]) -> list[FloatArray]:
        """Return one (H, W) float32 depth map per frame at its image's size, NaN where there
        is none."""
        ...


def estimate_batch(estimator: DepthEstimator, batch: FrameBatch) -> FloatArray:
    """Return (B, H, W) depth of a dataset batch's images and (possibly dropped) zones."""
    frames = [
        FrameInput(np.asarray(image, np.uint8), zones, valid)
        for image, zones, valid in zip(
            batch.images, batch.tof_depth_m, batch.tof_valid, strict=True
        )
    ]
    return np.stack(estimator.estimate(frames)).astype(np.float32, copy=False)


class BaselineEstimator:
    """Upsample the zones with a classic method (nearest, bilinear, guided filter), at each
    frame's image size; `key` names it in results (several guided settings side by side)."""

    scale_aware = True

    def __init__(self, method: str, cfg: BaselineConfig | None = None, key: str | None = None):
        if method not in BASELINES:
            raise UsageError(f"unknown baseline {method!r}; choose from {', '.join(BASELINES)}")
        self.method = method
        self.name = key or method
        self.label = key or method
        self.cfg = cfg or BaselineConfig()

    def estimate(self, frames: Sequence[FrameInput]) -> list[FloatArray]:
        """Return one depth map per frame at its image's size."""
        return [
            upsample_zones(self.method, f.zones_m, f.valid, f.image_rgb, self.cfg) for f in frames
        ]


_Pixel = TypeVar("_Pixel", np.uint8, np.float32)


def _resize(array: npt.NDArray[_Pixel], size: tuple[int, int]) -> npt.NDArray[_Pixel]:
    """Resize an image or depth map to (height, width): area averaging to shrink (no aliasing),
    bilinear to enlarge."""
    import cv2

    height, width = size
    if array.shape[:2] == (height, width):
        return array
    shrink = height < array.shape[0] or width < array.shape[1]
    interpolation = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    out = cv2.resize(array, (width, height), interpolation=interpolation)
    return np.asarray(out, array.dtype)


def _at_input_size(
    frames: Sequence[FrameInput],
    input_size: tuple[int, int],
    run: Callable[[Sequence[FrameInput]], list[FloatArray]],
) -> list[FloatArray]:
    """Run a model on the frames at its (height, width) input size and return the depth at each
    frame's own size (`_resize` both ways; frames at the input size pass untouched)."""
    if not frames:
        return []
    if all(f.image_rgb.shape[:2] == tuple(input_size) for f in frames):
        return run(frames)
    sized = [replace(f, image_rgb=_resize(f.image_rgb, input_size)) for f in frames]
    depths = run(sized)
    return [_resize(d, f.image_rgb.shape[:2]) for d, f in zip(depths, frames, strict=True)]


class ModelEstimator:
    """Run a trained DepthNet with its scale recovery from the zones, a batch at a time.

    A model with scale recovery (MMS) gives metres, all NaN for a frame whose zones give no
    scale (`selftof.models.predict.FrameDepth`, the graph enhance runs and ONNX exports). A model
    without it (the `monodepth2` preset) gives the net's relative depth (`scale_aware` False,
    labelled "(median-scaled)"); enhance refuses such a model. Frames of another size than the
    model's input are resized to it and the depth back (area averaging to shrink, bilinear to
    enlarge).

    `device`: where to run (None: where the net's weights are). `grid`: the frames' zone grid,
    refused when a ToF-input model was made for another. `autocast` is the dtype to run the
    convolutions in (None: float32); the scale recovery runs in float32 either way
    (`metric_depth` casts the disparity first). `channels_last` stores activations NHWC, which
    oneDNN's bf16/AMX kernels and GPU tensor cores prefer. `flip_average` (None: what the
    model's config says) averages each frame's depth with its mirror image's, at twice the
    compute (`selftof.models.config.ModelConfig.flip_average`).
    """

    def __init__(
        self,
        model: LoadedModel,
        device: torch.device | None = None,
        autocast: torch.dtype | None = None,
        channels_last: bool = False,
        grid: tuple[int, int] | None = None,
        flip_average: bool | None = None,
    ) -> None:
        import torch

        from selftof.models.predict import FrameDepth

        config = model.config
        if grid is not None and config.uses_tof and tuple(config.grid) != tuple(grid):
            raise UsageError(
                f"the model {model.path} takes a {config.grid[0]}x{config.grid[1]} "
                f"zone grid, the frames have {grid[0]}x{grid[1]}"
            )
        self.name = MODEL_METHOD
        self.scale_aware = config.scale_recovery != "none"
        self.label = config.name if self.scale_aware else f"{config.name} (median-scaled)"
        self.model = model
        self.device = device if device is not None else next(model.net.parameters()).device
        self.autocast = autocast
        self.channels_last = channels_last
        self.net = model.net.to(self.device).eval()
        if channels_last:
            self.net = self.net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.graph = FrameDepth(self.net, channels_last, flip_average)
        self.flip_average = self.graph.flip_average

    def _autocast(self) -> AbstractContextManager[object]:
        import torch

        if self.autocast is None:
            return nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=self.autocast)

    def estimate(self, frames: Sequence[FrameInput]) -> list[FloatArray]:
        """Return one depth map per frame at its image's size: metres (NaN for a frame whose
        zones give no scale), or relative depth without scale recovery."""
        return _at_input_size(frames, self.model.input_size, self._estimate)

    def _estimate(self, frames: Sequence[FrameInput]) -> list[FloatArray]:
        """Return the depth of frames at the model's input size."""
        import torch

        from selftof.models.predict import metric_depth

        images, zones, valid = stack_frames(frames)
        with torch.inference_mode(), self._autocast():
            image = torch.from_numpy(images).to(self.device)
            zones_t = torch.from_numpy(zones).to(self.device)
            valid_t = torch.from_numpy(valid).to(self.device)
            if self.scale_aware:
                depth = self.graph(image, zones_t, valid_t)
            else:
                # The zones still go in: a ToF-input net without scale recovery needs them.
                x = image.permute(0, 3, 1, 2).float().div_(255.0).contiguous()
                depth = metric_depth(
                    self.net, x, zones_t[:, None], valid_t[:, None], None, self.flip_average
                ).depth_m[:, 0]
            out = depth.float().cpu().numpy()
        return [np.asarray(d, np.float32) for d in out]


class OnnxEstimator:
    """Run an ONNX graph `selftof export --format onnx` wrote (DepthNet and MMS) with
    onnxruntime on the CPU, a batch at a time; the same inputs and output as `ModelEstimator`.
    `threads`: onnxruntime's intra-op threads (None: one per core)."""

    scale_aware = True

    def __init__(self, model: OnnxModel, threads: int | None = None) -> None:
        from selftof.models.onnx import ONNX_INPUTS, onnx_session

        self.name = MODEL_METHOD
        self.label = model.config.name
        self.model = model
        self.session = onnx_session(model.path, threads)
        self._inputs = ONNX_INPUTS

    def estimate(self, frames: Sequence[FrameInput]) -> list[FloatArray]:
        """Return one depth map per frame at its image's size; NaN for a frame whose zones
        give no scale."""
        return _at_input_size(frames, self.model.input_size, self._estimate)

    def _estimate(self, frames: Sequence[FrameInput]) -> list[FloatArray]:
        feeds = dict(zip(self._inputs, stack_frames(frames), strict=True))
        (depth,) = self.session.run(None, feeds)
        return [np.asarray(d, np.float32) for d in depth]
