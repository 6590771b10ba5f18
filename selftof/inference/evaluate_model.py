"""A trained DepthNet as an evaluation method, through enhance's inference path."""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import numpy.typing as npt
import torch

from selftof.data.frames import FrameBatch
from selftof.errors import UsageError
from selftof.inference.estimate import FrameInput, ModelEstimator
from selftof.inference.evaluate import MODEL_METHOD
from selftof.models.loading import LoadedModel
from selftof.models.predict import metric_depth

__all__ = ["ModelMethod"]

FloatArray = npt.NDArray[np.float32]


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


class ModelMethod:
    """Predict with a loaded DepthNet as `selftof enhance` does (`ModelEstimator`: MMS scale
    recovery from the zones, float32), so the scores are those of the depth enhance writes.

    A model without scale recovery (the `monodepth2` preset) has no metric output, which enhance
    marks missing; here its net's relative depth is taken instead and median-scaled per image by
    the evaluation, its label saying "(median-scaled)". When the frames' size differs from the
    model's input size, each image is resized to the model's size and the depth back to the
    frame's (area averaging to shrink, bilinear to enlarge).
    """

    name = MODEL_METHOD

    def __init__(self, model: LoadedModel, grid: tuple[int, int]) -> None:
        if model.config.uses_tof and tuple(model.config.grid) != tuple(grid):
            raise UsageError(
                f"the model {model.path} takes a {model.config.grid[0]}x{model.config.grid[1]} "
                f"zone grid, the frames have {grid[0]}x{grid[1]}"
            )
        self.model = model
        self.scale_aware = model.config.scale_recovery != "none"
        preset = model.config.name
        self.label = preset if self.scale_aware else f"{preset} (median-scaled)"
        device = next(model.net.parameters()).device
        self.device = device
        self.estimator = ModelEstimator(model, device) if self.scale_aware else None

    def predict(self, batch: FrameBatch) -> FloatArray:
        """Return (B, H, W) depth: metres when scale-aware, the net's relative units if not."""
        frame_size = batch.images.shape[1:3]
        images = [_resize(image, self.model.input_size) for image in batch.images]
        if self.estimator is not None:
            frames = [
                FrameInput(np.asarray(image, np.uint8), zones, valid)
                for image, zones, valid in zip(
                    images, batch.tof_depth_m, batch.tof_valid, strict=True
                )
            ]
            depths = self.estimator.estimate(frames)
        else:
            depths = self._relative_depth(np.stack(images).astype(np.uint8), batch)
        return np.stack([_resize(d, frame_size) for d in depths]).astype(np.float32)

    def _relative_depth(self, images: npt.NDArray[np.uint8], batch: FrameBatch) -> list[FloatArray]:
        """Return the net's unscaled depth of (B, H, W, 3) images, one (H, W) map each (the
        zones still go in: a ToF-input net without scale recovery needs them)."""
        with torch.inference_mode():
            image = torch.from_numpy(images).to(self.device).permute(0, 3, 1, 2)
            image = image.float().div_(255.0).contiguous()
            zones = torch.from_numpy(batch.tof_depth_m).to(self.device)[:, None]
            valid = torch.from_numpy(batch.tof_valid).to(self.device)[:, None]
            depth = metric_depth(self.model.net, image, zones, valid).depth_m[:, 0].float()
            out = depth.cpu().numpy()
        return [np.asarray(d, np.float32) for d in out]
