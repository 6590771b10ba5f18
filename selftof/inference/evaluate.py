"""Evaluate depth methods against ground truth, with the paper's protocol and sparsity study.

`evaluate_frames(frames, methods, cfg)` is the core: for every frame with ground truth and at
least one valid zone, and for every drop rate, it drops zones with one seeded mask per (frame,
rate) (the same for every method), runs each method on the remaining zones and scores it per
image (`selftof.evaluation.metrics`), over all pixels and, when zones are dropped, in the kept
and in the dropped zones apart; the means over images are the result rows. Scale-ambiguous
methods (a model without scale recovery, e.g. the `monodepth2` preset) get per-image median
scaling first, and their rows say so.

Everything happens at the dataset's model input resolution, against its ground truth: the
frames and zones a method sees are exactly those training saw. `run_evaluation` (in
`selftof.inference.evaluate_run`) wraps this for a dataset folder or a log and writes the files.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from selftof.data.frames import FRAME_SPLITS, GroundTruthFrames
from selftof.errors import UsageError
from selftof.evaluation.baselines import BaselineConfig
from selftof.evaluation.figures import FigureConfig
from selftof.evaluation.holdout import HoldoutConfig
from selftof.evaluation.methods import BASELINES
from selftof.evaluation.metrics import (
    EvalProtocol,
    depth_metrics,
    mean_metrics,
    median_scale_factor,
)
from selftof.evaluation.report import DepthBinErrors, MetricRow
from selftof.evaluation.sparsity import drop_keep_mask, zone_pixels
from selftof.inference.estimate import BaselineEstimator, DepthEstimator, estimate_batch
from selftof.types import ProgressCallback

__all__ = [
    "EvaluateConfig",
    "Evaluation",
    "FrameSnapshot",
    "evaluate_frames",
    "metric_rows",
]

FloatArray = npt.NDArray[np.float32]


@dataclass(frozen=True)
class EvaluateConfig:
    """What to evaluate and how."""

    methods: tuple[str, ...] = BASELINES
    """Methods by name (`selftof.evaluation.methods.METHODS`); `selftof` needs a model."""
    drop_rates: tuple[float, ...] = (0.0,)
    """Zone drop rates to evaluate at (the paper's sparsity study: 0, 0.2, 0.4)."""
    seed: int = 0
    """Seed of the drop masks; the same seed drops the same zones of the same frames."""
    split: str = "all"
    """Frames of a dataset to use: all, train or val (by time, as the triplet split)."""
    max_frames: int | None = None
    """Evaluate at most this many frames, evenly spaced over the selection; None: all."""
    protocol: EvalProtocol = field(default_factory=EvalProtocol)
    """Depth range and accuracy threshold; median scaling is per method, so `median_scale`
    stays off."""
    baselines: BaselineConfig = field(default_factory=BaselineConfig)
    """Guided-filter radius and eps (the published comparison's: 10 px at 256, scaled to the
    resolution, and 1.0 with the guide in [0, 1])."""
    guided_sweep: tuple[tuple[int, float], ...] = ()
    """(radius px, eps) settings of the guided filter, each scored as its own method
    `guided@r<R>,eps<E>` in place of `guided` (a sweep, e.g. to choose the best setting on a
    validation room); empty: `baselines` alone."""
    paper_protocol: bool = False
    """Score as the paper's own code does (`selftof.inference.evaluate_paper`: the ground truth
    at its resolution, the Eigen crop, the fixed drop masks), on a dataset made from NYU Depth v2
    or ZJU-L5; the depth range, guided filter and drop seed are then the paper's."""
    batch_size: int = 8
    """Frames per model forward pass."""
    flip_average: bool | None = None
    """Average the model's depth of each frame with its mirror image's
    (`selftof.models.config.ModelConfig.flip_average`); None: as the model's config says."""
    depth_bin_m: float = 0.25
    """Width of the ground-truth depth bins of the error-against-depth curves."""
    figure_frames: int = 3
    """Frames drawn as error maps (evenly spaced over the evaluated ones); 0: none."""
    figures: FigureConfig = field(default_factory=FigureConfig)
    """How the figures look."""
    holdout: HoldoutConfig = field(default_factory=HoldoutConfig)
    """The zone hold-out (`selftof.evaluation.holdout`): share of valid zones hidden, seed."""
    holdout_max_frames: int = 200
    """Frames the zone hold-out scores at most (evenly spaced); 0: no hold-out table (a dataset
    or log without ground truth needs it: it is all there is to score)."""

    def __post_init__(self) -> None:
        """Reject settings that cannot be evaluated."""
        if not self.methods:
            raise UsageError("evaluate: name at least one method")
        if len(set(self.methods)) != len(self.methods):
            raise UsageError(f"evaluate: a method is named twice in {','.join(self.methods)}")
        if not self.drop_rates:
            raise UsageError("evaluate: give at least one drop rate (0 for none)")
        if any(not 0.0 <= r < 1.0 for r in self.drop_rates):
            raise UsageError(f"evaluate: drop rates must be in [0, 1), got {self.drop_rates}")
        if len(set(self.drop_rates)) != len(self.drop_rates):
            raise UsageError(f"evaluate: a drop rate is given twice in {self.drop_rates}")
        if self.seed < 0:
            raise UsageError(f"evaluate: the seed must be >= 0, got {self.seed}")
        if self.split not in FRAME_SPLITS:
            raise UsageError(f"evaluate: split must be one of {', '.join(FRAME_SPLITS)}")
        if self.max_frames is not None and self.max_frames < 1:
            raise UsageError("evaluate: max_frames must be >= 1")
        if self.holdout_max_frames < 0:
            raise UsageError("evaluate: holdout_max_frames must be >= 0")
        if self.batch_size < 1 or self.figure_frames < 0 or self.depth_bin_m <= 0:
            raise UsageError("evaluate: need batch_size >= 1, figure_frames >= 0, depth_bin_m > 0")
        if self.protocol.median_scale:
            raise UsageError(
                "evaluate: median scaling is per method (the scale-ambiguous ones get it); "
                "leave protocol.median_scale off"
            )
        radius = self.baselines.guided_radius_px
        if (radius is not None and radius < 1) or not self.baselines.guided_eps > 0:
            raise UsageError("evaluate: the guided filter needs radius >= 1 and eps > 0")
        if any(r < 1 or not e > 0 for r, e in self.guided_sweep):
            raise UsageError("evaluate: every guided-filter setting needs radius >= 1, eps > 0")
        if self.paper_protocol and (
            self.protocol != EvalProtocol()
            or self.baselines != BaselineConfig()
            or self.guided_sweep
            or self.seed != 0
        ):
            raise UsageError(
                "evaluate: --protocol paper fixes the depth range, the guided filter (radius 10 "
                "px at 256, eps 1) and the drop masks (the authors' seed): leave --min-depth, "
                "--max-depth, --guided-radius, --guided-eps and --seed out"
            )

    def baseline_methods(self, name: str) -> list[BaselineEstimator]:
        """Return the method(s) that score the classic baseline `name` under this config."""
        if name != "guided" or not self.guided_sweep:
            return [BaselineEstimator(name, self.baselines)]
        return [
            BaselineEstimator(
                name,
                dataclasses.replace(self.baselines, guided_radius_px=radius, guided_eps=eps),
                key=f"guided@r{radius},eps{eps:g}",
            )
            for radius, eps in self.guided_sweep
        ]


@dataclass(frozen=True)
class FrameSnapshot:
    """One frame at one drop rate with every method's prediction, for its error-map figure."""

    row: int
    drop_rate: float
    image_rgb: npt.NDArray[np.uint8]
    gt_depth_m: FloatArray
    tof_depth_m: FloatArray
    """(R, C) the zones the methods saw (after the drop)."""
    tof_valid: npt.NDArray[np.bool_]
    dropped: npt.NDArray[np.bool_]
    """(R, C) zones the drop removed."""
    predictions: dict[str, npt.NDArray[np.float64]]
    """Method name to (H, W) depth after any median scaling."""
    abs_rel: dict[str, float | None]
    """Method name to the frame's abs_rel over all pixels."""


@dataclass(frozen=True)
class Evaluation:
    """What `evaluate_frames` found."""

    rows: tuple[MetricRow, ...]
    """Ordered by drop rate, then region, then method."""
    depth_edges_m: npt.NDArray[np.float64]
    """(bins + 1,) edges of the error-against-depth bins."""
    depth_bins: dict[tuple[str, float], DepthBinErrors]
    """(method name, drop rate) to its abs_rel per ground-truth depth bin (all pixels)."""
    methods: tuple[tuple[str, str, bool], ...]
    """(name, label, scale_aware) of each method, in order."""
    drop_rates: tuple[float, ...]
    frames: int
    """Frames evaluated."""
    frames_without_zones: int
    """Selected frames skipped because no zone of theirs was valid (no method has a scale)."""
    snapshots: tuple[FrameSnapshot, ...]
    """The frames drawn as error maps, at every drop rate."""


def _selected_rows(frames: GroundTruthFrames, max_frames: int | None) -> npt.NDArray[np.int64]:
    """Return the dataset rows to evaluate: all selected frames or an evenly spaced subset."""
    rows = frames.rows
    if max_frames is None or max_frames >= len(rows):
        return rows
    picks = np.unique(np.round(np.linspace(0, len(rows) - 1, max_frames)).astype(np.int64))
    return rows[picks]


def _figure_rows(rows: npt.NDArray[np.int64], count: int) -> set[int]:
    """Return `count` evenly spaced rows to draw (the first, the last and between)."""
    if count <= 0 or not len(rows):
        return set()
    picks = np.unique(np.round(np.linspace(0, len(rows) - 1, count)).astype(np.int64))
    return {int(r) for r in rows[picks]}


def _regions(drop_rate: float) -> tuple[str, ...]:
    """Return the regions reported at a drop rate (dropped zones only when dropping).

    `in_zone` is kept at rate 0 too: zones the sensor itself reported invalid (out of range, no
    target) count in `all` but in neither zone region, so `in_zone` is what compares across rates.
    """
    return ("all", "in_zone", "out_of_zone") if drop_rate > 0 else ("all", "in_zone")


def _scored(
    pred_m: npt.ArrayLike, gt_m: npt.NDArray[np.float32], scale_aware: bool, protocol: EvalProtocol
) -> npt.NDArray[np.float64]:
    """Return a prediction as it is scored: median-scaled per image over all its valid pixels
    when the method is not scale-aware (all NaN when nothing can be scaled)."""
    pred = np.asarray(pred_m, np.float64)
    if scale_aware:
        return pred
    factor = median_scale_factor(pred, gt_m, protocol)
    return pred * factor if factor is not None else np.full_like(pred, np.nan)


def _abs_rel(metrics: dict[str, float] | None) -> float | None:
    return None if metrics is None else metrics["abs_rel"]


def metric_rows(
    per_image: Mapping[tuple[float, str, str], Sequence[dict[str, float] | None]],
    methods: Sequence[DepthEstimator],
) -> list[MetricRow]:
    """Return a result row per (drop rate, region, method name) key of `per_image`, in its
    order: the mean of the key's per-image metrics (None for an image without pixels there)."""
    by_name = {m.name: m for m in methods}
    rows = []
    for (rate, region, name), images in per_image.items():
        m = by_name[name]
        mean = mean_metrics(images)
        count = int(mean.pop("count"))
        metrics = mean if count else None
        rows.append(MetricRow(m.name, m.label, m.scale_aware, rate, region, count, metrics))
    return rows


def evaluate_frames(
    frames: GroundTruthFrames,
    methods: Sequence[DepthEstimator],
    cfg: EvaluateConfig | None = None,
    progress: ProgressCallback | None = None,
) -> Evaluation:
    """Score every method on the frames at every drop rate of `cfg`; see the module docstring.

    Frames without a valid zone are skipped for every method (none would have a metric scale),
    so all methods are scored on the same frames and, at each rate, with the same zones. With
    `cfg.paper_protocol` the paper's own scoring (`selftof.inference.evaluate_paper`) does it.
    """
    cfg = cfg or EvaluateConfig()
    if cfg.paper_protocol:
        from selftof.inference.evaluate_paper import evaluate_paper

        return evaluate_paper(frames, methods, cfg, progress)
    names = [m.name for m in methods]
    if not names or len(set(names)) != len(names):
        raise UsageError(f"evaluate: need methods of distinct names, got {names}")
    # Median scaling is per method (`_scored`), before the protocol, which never does it.
    protocol = cfg.protocol
    edges = np.arange(0.0, protocol.max_depth_m + cfg.depth_bin_m / 2, cfg.depth_bin_m)
    if edges[-1] < protocol.max_depth_m:
        edges = np.append(edges, edges[-1] + cfg.depth_bin_m)
    selected = _selected_rows(frames, cfg.max_frames)
    usable = frames.zone_valid(selected).reshape(len(selected), -1).any(axis=1)
    rows = selected[usable]
    drawn = _figure_rows(rows, cfg.figure_frames)
    per_image: dict[tuple[float, str, str], list[dict[str, float] | None]] = {
        (rate, region, m.name): []
        for rate in cfg.drop_rates
        for region in _regions(rate)
        for m in methods
    }
    bins = {(m.name, rate): DepthBinErrors(edges) for m in methods for rate in cfg.drop_rates}
    snapshots: list[FrameSnapshot] = []
    done = 0
    total = len(rows) * len(cfg.drop_rates)
    for batch in frames.batches(cfg.batch_size, rows):
        height, width = batch.gt_depth_m.shape[1:]
        for rate in cfg.drop_rates:
            keep = np.stack(
                [
                    drop_keep_mask(batch.tof_valid[i], rate, cfg.seed, int(batch.rows[i]))
                    for i in range(len(batch))
                ]
            )
            valid = batch.tof_valid & keep
            dropped = batch.tof_valid & ~keep
            seen = batch.with_zones(
                np.where(valid, batch.tof_depth_m, 0.0).astype(np.float32), valid
            )
            outputs = {m.name: estimate_batch(m, seen) for m in methods}
            for i in range(len(batch)):
                gt = batch.gt_depth_m[i]
                masks = {
                    "all": None,
                    "in_zone": zone_pixels(valid[i], height, width),
                    "out_of_zone": zone_pixels(dropped[i], height, width),
                }
                scored = {}
                for m in methods:
                    scored[m.name] = _scored(outputs[m.name][i], gt, m.scale_aware, protocol)
                    for region in _regions(rate):
                        per_image[(rate, region, m.name)].append(
                            depth_metrics(scored[m.name], gt, protocol, masks[region])
                        )
                    bins[(m.name, rate)].add(scored[m.name], gt, protocol)
                row = int(batch.rows[i])
                if row in drawn:
                    snapshots.append(
                        FrameSnapshot(
                            row=row,
                            drop_rate=rate,
                            image_rgb=batch.images[i],
                            gt_depth_m=gt,
                            tof_depth_m=seen.tof_depth_m[i],
                            tof_valid=valid[i],
                            dropped=dropped[i],
                            predictions=scored,
                            abs_rel={
                                m.name: _abs_rel(per_image[(rate, "all", m.name)][-1])
                                for m in methods
                            },
                        )
                    )
            done += len(batch)
            if progress is not None:
                progress(done, total)
    result_rows = metric_rows(per_image, methods)
    snapshots.sort(key=lambda s: (s.row, cfg.drop_rates.index(s.drop_rate)))
    return Evaluation(
        rows=tuple(result_rows),
        depth_edges_m=edges,
        depth_bins=bins,
        methods=tuple((m.name, m.label, m.scale_aware) for m in methods),
        drop_rates=tuple(cfg.drop_rates),
        frames=len(rows),
        frames_without_zones=int(np.count_nonzero(~usable)),
        snapshots=tuple(snapshots),
    )
