"""Seeded zone drops for the sparsity evaluation, and zone masks at pixel resolution.

The paper's sparsity study (Table III) fills a random part of the zones with zeros and reports the
error; here, as there, each evaluated frame gets one fixed mask per drop rate, and every method
sees the same mask. The mask is a pure function of (seed, frame index, rate), so a rerun with the
same seed drops the same zones.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from selftof.errors import UsageError

__all__ = ["drop_keep_mask", "zone_pixels"]

BoolArray = npt.NDArray[np.bool_]


def drop_keep_mask(valid: npt.ArrayLike, rate: float, seed: int, frame_index: int) -> BoolArray:
    """Return which zones of one frame survive a random drop at `rate` (True = kept).

    `valid` is the frame's (R, C) zone validity. Each zone gets one uniform draw from a generator
    seeded by (seed, frame_index) alone and is dropped where the draw is below `rate`. Because
    the draw does not depend on the rate, masks nest: a zone dropped at 0.2 is dropped at 0.4
    too, so the rates differ only in the extra zones they drop. A mask that would remove every
    valid zone keeps the valid zone with the largest draw (the paper redraws such a mask; keeping
    one zone needs no loop and no frame is left without a metric scale). Invalid zones are
    returned as kept: there is nothing to drop.
    """
    if not 0.0 <= rate < 1.0:
        raise UsageError(f"drop rate must be in [0, 1), got {rate}")
    if seed < 0 or frame_index < 0:
        raise UsageError("seed and frame index must be non-negative")
    v = np.asarray(valid, dtype=bool)
    if rate == 0.0:
        return np.ones(v.shape, bool)
    draw = np.random.default_rng([seed, frame_index]).random(v.shape)
    keep = (draw >= rate) | ~v
    if v.any() and not (keep & v).any():
        best = np.argmax(np.where(v, draw, -1.0))
        keep.reshape(-1)[best] = True
    return keep


def zone_pixels(zone_mask: npt.ArrayLike, height: int, width: int) -> BoolArray:
    """Return an (R, C) zone mask at (height, width) pixels: each zone fills its block.

    Zones tile the image as everywhere in selftof (row-major R x C blocks); pixel row y belongs
    to zone row floor(y * R / height), as in `selftof.evaluation.baselines`' nearest upsampling.
    """
    m = np.asarray(zone_mask, dtype=bool)
    rows, cols = m.shape
    zy = (np.arange(height) * rows) // height
    zx = (np.arange(width) * cols) // width
    return np.asarray(m[zy[:, None], zx[None, :]], dtype=bool)
