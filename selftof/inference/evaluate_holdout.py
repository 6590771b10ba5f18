"""The zone hold-out of `selftof evaluate`: every method scored against the ToF alone.

For every selected frame with enough valid zones, the same seeded zones are hidden from every
method (`selftof.evaluation.holdout.hidden_zones`); each method predicts from the remaining zones
and is scored on the hidden ones (`HoldoutScore`). Needs no ground truth, so a log without a
depth topic still gets this table. Methods without metric scale (scale_aware False) have no
hold-out score: their depth is not in metres until ground truth scales it.

Where the frames have ground truth, each row also says the true abs_rel of the same predictions
over the hidden zones' pixels (`true_abs_rel`), so a user with some ground truth can see how well
the signal follows it on their own data (docs/model-card.md measures it on simulated rooms).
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
from selftof.evaluation.metrics import depth_metrics
from selftof.evaluation.sparsity import zone_pixels
from selftof.inference.estimate import DepthEstimator, estimate_batch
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
    methods: Sequence[DepthEstimator],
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
    truth: dict[str, list[float]] = {m.name: [] for m in scored}
    done = 0
    for batch in frames.batches(batch_size, rows) if len(rows) else ():
        hidden = hidden_zones(batch.tof_valid, batch.rows, cfg.share, cfg.seed)
        shown = batch.tof_valid & ~hidden
        seen = batch.with_zones(np.where(shown, batch.tof_depth_m, 0.0).astype(np.float32), shown)
        height, width = batch.gt_depth_m.shape[1:]
        for method in scored:
            depth_m = estimate_batch(method, seen)
            scores[method.name].add(depth_m, batch.tof_depth_m, hidden, cfg)
            for i in range(len(batch)):
                if not hidden[i].any():
                    continue
                metrics = depth_metrics(
                    depth_m[i], batch.gt_depth_m[i], mask=zone_pixels(hidden[i], height, width)
                )
                if metrics is not None:
                    truth[method.name].append(metrics["abs_rel"])
        done += len(batch)
        if progress is not None:
            progress(done, len(rows))
    rows_out = []
    for m in methods:
        summary = scores[m.name].summary() if m.name in scores else None
        if summary is not None and truth.get(m.name):
            summary["true_abs_rel"] = float(np.mean(truth[m.name]))
        rows_out.append(HoldoutRow(m.name, m.label, summary))
    return rows_out
