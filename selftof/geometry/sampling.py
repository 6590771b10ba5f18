"""Index maps of image resampling, to reproduce other code's resizing exactly."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["nearest_index"]


def nearest_index(out_size: int, in_size: int) -> npt.NDArray[np.int64]:
    """Return (out_size,) source indices of PyTorch's `interpolate(mode='nearest')`.

    floor(i * (in / out)) with the scale and the product in float32, as PyTorch computes them
    (`nearest_idx` in ATen's UpSample.h, which shifts by one bit when out is exactly twice in),
    clipped to the last index.
    """
    if out_size < 1 or in_size < 1:
        raise ValueError("sizes must be positive")
    if out_size == 2 * in_size:
        return np.arange(out_size, dtype=np.int64) >> 1
    scale = np.float32(in_size) / np.float32(out_size)
    src = np.floor(np.arange(out_size, dtype=np.float32) * np.float32(scale))
    return np.minimum(src.astype(np.int64), in_size - 1)
