"""The zone hold-out of `selftof evaluate`: every method scored against the ToF alone.

For every selected frame with enough valid zones, the same seeded zones are hidden from every
method (`selftof.evaluation.holdout.hidden_zones`); each method predicts from the remaining zones
and is scored on the hidden ones (`HoldoutScore`). Needs no ground truth, so a log without a
depth topic still gets this table. Methods without metric scale (scale_aware False) have no
hold-out score: their depth is not in metres until ground truth scales it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from selftof.data.frames import GroundTruthFrames
from selftof.evaluation.holdout import (
    MIN_VALID_ZONES,
    HoldoutConfig,
    HoldoutRow,
    HoldoutScore,
    hidden_zones,
)
from selftof.inference.evaluate import DepthMethod
from selftof.types import ProgressCallback

__all__ = ["evaluate_holdout", "holdout_rows"]

DEFAULT_MAX_FRAMES = 200
"""Frames scored at most (evenly spaced): the hold-out is a second pass over every method."""


def holdout_rows(
    frames: GroundTruthFrames, max_frames: int | None = DEFAULT_MAX_FRAMES
) -> npt.NDArray[np.int64]:
    """Return the dataset rows the hold-out scores: frames with enough valid zones to hide
    some, evenly spaced down to `max_frames`."""
    rows = frames.rows
    enough = frames.zone_valid(rows).reshape(len(rows), -1).sum(axis=1) >= MIN_VALID_ZONES
    rows = rows[enough]
    if max_frames is not None and max_frames < len(rows):
        picks = np.unique(np.round(np.linspace(0, len(rows) - 1, max_frames)).astype(np.int64))
        rows = rows[picks]
    return rows


def evaluate_holdout(
    frames: GroundTruthFrames,
    methods: Sequence[DepthMethod],
    cfg: HoldoutConfig | None = None,
    *,
    batch_size: int = 8,
    max_frames: int | None = DEFAULT_MAX_FRAMES,
    progress: ProgressCallback | None = None,
) -> list[HoldoutRow]:
    """Return one hold-out row per method (metrics None where nothing could be scored)."""
    cfg = cfg or HoldoutConfig()
    rows = holdout_rows(frames, max_frames)
    scored = [m for m in methods if m.scale_aware]
    scores = {m.name: HoldoutScore() for m in scored}
    done = 0
    for batch in frames.batches(batch_size, rows) if len(rows) else ():
        hidden = hidden_zones(batch.tof_valid, batch.rows, cfg.share, cfg.seed)
        shown = batch.tof_valid & ~hidden
        seen = batch.with_zones(np.where(shown, batch.tof_depth_m, 0.0).astype(np.float32), shown)
        for method in scored:
            scores[method.name].add(method.predict(seen), batch.tof_depth_m, hidden, cfg)
        done += len(batch)
        if progress is not None:
            progress(done, len(rows))
    return [
        HoldoutRow(m.name, m.label, scores[m.name].summary() if m.name in scores else None)
        for m in methods
    ]
