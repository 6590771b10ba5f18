"""`selftof evaluate --protocol paper`: score methods as the papers' own code scores them.

The methods run exactly as in the default protocol (the dataset's model-size images and zones,
the zones dropped by the paper's fixed masks instead of selftof's seeded ones), but every
prediction is scored the paper's way (`selftof.evaluation.protocol`): resized to the ground
truth's own resolution (`eval_depth_m.npy` of a dataset made from NYU Depth v2 or ZJU-L5), in
the Eigen crop for NYU, with the paper's depth range, median scaling for scale-ambiguous methods
over each region's pixels, and in-zone / out-of-zone regions made from the zone mask by nearest
sampling. Regions all, in-zone and out-of-zone are reported at every drop rate (the authors'
`--eval_in_zone` / `--eval_out_zone` runs).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from selftof.data.frames import GroundTruthFrames
from selftof.data.imported import paper_targets
from selftof.errors import DatasetError, UsageError
from selftof.evaluation.metrics import EvalProtocol, median_scale_factor
from selftof.evaluation.protocol import (
    PROTOCOLS,
    PaperProtocol,
    crop_mask,
    fixed_drop_masks,
    paper_metrics,
    place_prediction,
    resize_prediction,
    zone_region_mask,
)
from selftof.evaluation.report import DepthBinErrors
from selftof.inference.estimate import DepthEstimator, estimate_batch
from selftof.inference.evaluate import (
    EvaluateConfig,
    Evaluation,
    _selected_rows,
    metric_rows,
)
from selftof.types import ProgressCallback

__all__ = ["PAPER_REGIONS", "evaluate_paper", "paper_protocol_of", "paper_title"]

PAPER_REGIONS: tuple[str, ...] = ("all", "in_zone", "out_of_zone")
"""Regions reported at every drop rate under the paper protocol."""


def paper_protocol_of(
    frames: GroundTruthFrames,
) -> tuple[PaperProtocol, dict[str, Any], npt.NDArray[np.float32]]:
    """Return the dataset's paper protocol, its manifest record and its `eval_depth_m`."""
    record, eval_depth = paper_targets(frames.root, frames.manifest)
    protocol = PROTOCOLS.get(str(record.get("name")))
    if protocol is None:
        raise DatasetError(
            f"{frames.root}: unknown paper protocol {record.get('name')!r}; this selftof knows "
            f"{', '.join(PROTOCOLS)}"
        )
    return protocol, record, eval_depth


def evaluate_paper(
    frames: GroundTruthFrames,
    methods: Sequence[DepthEstimator],
    cfg: EvaluateConfig,
    progress: ProgressCallback | None = None,
) -> Evaluation:
    """Score every method on the frames at every drop rate under the dataset's paper protocol.

    Frames without a valid zone are skipped for every method; a frame with no scored pixel in a
    region is left out of that region's mean (as the authors' `continue`).
    """
    names = [m.name for m in methods]
    if not names or len(set(names)) != len(names):
        raise UsageError(f"evaluate: need methods of distinct names, got {names}")
    protocol, record, eval_depth = paper_protocol_of(frames)
    eval_size = (int(record["eval_size"][0]), int(record["eval_size"][1]))
    x0, y0, x1, y1 = (int(v) for v in record["region_px"])
    region = (x0, y0, x1, y1)
    offset = (int(record.get("offset_px", [0, 0])[0]), int(record.get("offset_px", [0, 0])[1]))
    crop = crop_mask(eval_size, protocol, offset)
    scoring = EvalProtocol(min_depth_m=protocol.min_depth_m, max_depth_m=protocol.max_depth_m)
    gt_index = np.load(frames.root / "gt_index.npy", mmap_mode="r", allow_pickle=False)
    n_frames = int(frames.manifest["frames"])
    keeps = {
        rate: fixed_drop_masks(n_frames, rate, frames.grid, protocol.drop_seed)
        for rate in cfg.drop_rates
    }
    edges = np.arange(0.0, protocol.max_depth_m + cfg.depth_bin_m / 2, cfg.depth_bin_m)
    if edges[-1] < protocol.max_depth_m:
        edges = np.append(edges, edges[-1] + cfg.depth_bin_m)
    selected = _selected_rows(frames, cfg.max_frames)
    usable = frames.zone_valid(selected).reshape(len(selected), -1).any(axis=1)
    rows = selected[usable]
    per_image: dict[tuple[float, str, str], list[dict[str, float] | None]] = {
        (rate, name, m.name): []
        for rate in cfg.drop_rates
        for name in PAPER_REGIONS
        for m in methods
    }
    bins = {(m.name, rate): DepthBinErrors(edges) for m in methods for rate in cfg.drop_rates}
    done, total = 0, len(rows) * len(cfg.drop_rates)
    for batch in frames.batches(cfg.batch_size, rows):
        model_size = (int(batch.images.shape[1]), int(batch.images.shape[2]))
        covered = crop & zone_region_mask(np.ones(frames.grid, bool), model_size, region, eval_size)
        for rate in cfg.drop_rates:
            valid = batch.tof_valid & keeps[rate][batch.rows]
            seen = batch.with_zones(
                np.where(valid, batch.tof_depth_m, 0.0).astype(np.float32), valid
            )
            outputs = {m.name: estimate_batch(m, seen) for m in methods}
            for i, row in enumerate(batch.rows):
                gt = np.asarray(eval_depth[int(gt_index[int(row)])], np.float64)
                in_zone = zone_region_mask(valid[i], model_size, region, eval_size)
                masks = {
                    "all": covered,
                    "in_zone": covered & in_zone,
                    "out_of_zone": covered & ~in_zone,
                }
                for m in methods:
                    resized = resize_prediction(outputs[m.name][i], (y1 - y0, x1 - x0), protocol)
                    pred = place_prediction(resized, region, eval_size)
                    for name in PAPER_REGIONS:
                        per_image[(rate, name, m.name)].append(
                            paper_metrics(pred, gt, m.scale_aware, protocol, masks[name])
                        )
                    factor = (
                        1.0 if m.scale_aware else median_scale_factor(pred, gt, scoring, covered)
                    )
                    if factor is not None:
                        bins[(m.name, rate)].add(pred * factor, gt, scoring, covered)
            done += len(batch)
            if progress is not None:
                progress(done, total)
    result_rows = metric_rows(per_image, methods)
    return Evaluation(
        rows=tuple(result_rows),
        depth_edges_m=edges,
        depth_bins=bins,
        methods=tuple((m.name, m.label, m.scale_aware) for m in methods),
        drop_rates=tuple(cfg.drop_rates),
        frames=len(rows),
        frames_without_zones=int(np.count_nonzero(~usable)),
        snapshots=(),
    )


def paper_title(frames: GroundTruthFrames) -> str:
    """Return one line saying how the paper protocol scored this dataset, for the table."""
    protocol, record, _ = paper_protocol_of(frames)
    height, width = record["eval_size"]
    crop = protocol.crop_px
    where = (
        f"crop rows {crop[0]}:{crop[1]}, columns {crop[2]}:{crop[3]} of the source image"
        if crop
        else "no crop"
    )
    return (
        f"paper protocol {protocol.name} ({protocol.source}): predictions resized to the "
        f"{width}x{height} ground truth ({protocol.resize}), {where}, "
        f"{protocol.min_depth_m:g}-{protocol.max_depth_m:g} m, drop masks of seed "
        f"{protocol.drop_seed}"
    )
