"""Turn recordings into a training dataset: `ingest_logs(paths, out_dir, cfg) -> IngestSummary`.

Per log, in one pass over its camera, ToF and ground-truth topics: camera frames are decoded,
cropped to the zone region and resized to the model input (the layout), and appended to the
image array on disk; ToF frames are decoded into zones, reordered to the image's order and kept
(small); ground truth is resized like the image; ground-truth camera poses (a PoseStamped
topic, when the log has one) are kept as 4x4 `world_T_cam`. After the pass, frames are paired
with the nearest ToF frame (and the pose of their own stamp), triplets chosen, still ones dropped
and a validation part split off. The dataset format is `selftof.data.store`'s.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from selftof._version import __version__
from selftof.config import to_dict
from selftof.data.config import IngestConfig
from selftof.data.imported import ImportConfig, ImportSummary, ingest_imported, source_kind
from selftof.data.layout import ZoneLayout, ZoneRegion
from selftof.data.plan import LogPlan, plan_log, try_decode_tof
from selftof.data.store import DATASET_OUTPUT, DatasetWriter, GrowingArray
from selftof.data.sync import LOG_TIME_WARNING, median_period_ns, pair_nearest, time_base
from selftof.data.triplets import motion, select_triplets, split_by_time
from selftof.errors import InputError, UsageError
from selftof.io.decode import (
    decode_camera,
    decode_depth,
    decode_pose,
)
from selftof.io.errors import DecodeError
from selftof.io.outputs import check_output
from selftof.io.reader import open_log
from selftof.io.source import check_distinct
from selftof.types import ProgressCallback

__all__ = ["IngestSummary", "LogSummary", "ingest_logs"]

log = logging.getLogger(__name__)

# Logs are hashed in pieces of this many bytes, so hashing needs no memory to speak of.
_HASH_CHUNK = 1 << 22


@dataclass
class LogSummary:
    """What happened to one log."""

    path: str
    topics: dict[str, str | None]
    camera_frames: int = 0
    corrupt_frames: int = 0
    tof_frames: int = 0
    corrupt_tof: int = 0
    gt_frames: int = 0
    pose_frames: int = 0
    """Camera frames paired with a ground-truth pose."""
    synced: int = 0
    triplets: int = 0
    no_sources: int = 0
    still: int = 0
    split_gap: int = 0
    salvage: str | None = None


@dataclass(frozen=True)
class IngestSummary:
    """What `ingest_logs` wrote."""

    out_dir: Path
    logs: tuple[LogSummary, ...]
    frames: int
    triplets: int
    train: int
    val: int
    min_motion: float = 0.0

    def to_text(self) -> str:
        """Return a few readable lines: frames read, synced, triplets, and what was dropped."""

        def total(name: str) -> int:
            return sum(int(getattr(s, name)) for s in self.logs)

        lines = [
            f"wrote {self.out_dir}: {len(self.logs)} log(s), {total('camera_frames')} camera "
            f"frames read, {total('synced')} synced with ToF, {self.triplets} triplets "
            f"({self.train} train, {self.val} validation)",
        ]
        dropped = [
            (total("corrupt_frames"), "corrupt camera frames skipped"),
            (total("corrupt_tof"), "corrupt ToF messages skipped"),
            (total("camera_frames") - total("synced"), "frames without a ToF frame in time"),
            (total("no_sources"), "targets without source frames at the offset"),
            (total("still"), f"still triplets (motion < {self.min_motion:g})"),
            (total("split_gap"), "triplets dropped at the train/validation boundary"),
        ]
        parts = [f"{n} {what}" for n, what in dropped if n]
        if parts:
            lines.append("dropped: " + "; ".join(parts))
        poses = total("pose_frames")
        if poses:
            lines.append(f"ground-truth poses: {poses} camera frames have one")
        lines.extend(f"salvaged: {s.salvage}" for s in self.logs if s.salvage)
        return "\n".join(lines)


@dataclass
class _Frames:
    """Per-message records of one log, filled during its pass."""

    stamp_ns: list[int] = field(default_factory=list)
    log_ns: list[int] = field(default_factory=list)
    tof_stamp_ns: list[int] = field(default_factory=list)
    tof_log_ns: list[int] = field(default_factory=list)
    tof_depth: list[npt.NDArray[np.float32]] = field(default_factory=list)
    tof_sigma: list[npt.NDArray[np.float32]] = field(default_factory=list)
    tof_valid: list[npt.NDArray[np.bool_]] = field(default_factory=list)
    gt_stamp_ns: list[int] = field(default_factory=list)
    gt_log_ns: list[int] = field(default_factory=list)
    gt_rows: list[int] = field(default_factory=list)
    pose_stamp_ns: list[int] = field(default_factory=list)
    pose_log_ns: list[int] = field(default_factory=list)
    world_T_cam: list[npt.NDArray[np.float64]] = field(default_factory=list)
    has_sigma: bool = True


def _file_hashes(path: Path) -> list[dict[str, Any]]:
    """Return name, size and sha256 of a log's files."""
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    out = []
    for f in files:
        digest = hashlib.sha256()
        with f.open("rb") as stream:
            while chunk := stream.read(_HASH_CHUNK):
                digest.update(chunk)
        name = str(f.relative_to(path)) if path.is_dir() else f.name
        out.append({"name": name, "bytes": f.stat().st_size, "sha256": digest.hexdigest()})
    return out


def _scaled(layout: ZoneLayout, sx: float, sy: float) -> ZoneLayout:
    """Return the layout for a source image `sx`, `sy` times the camera's size (ground truth)."""
    r = layout.region
    region = ZoneRegion(r.x0 * sx, r.y0 * sy, r.width * sx, r.height * sy)
    return dataclasses.replace(layout, region=region)


def _read_log(
    plan: LogPlan,
    cfg: IngestConfig,
    images: GrowingArray,
    gt_array: GrowingArray | None,
    summary: LogSummary,
    tick: Callable[[], None],
) -> _Frames:
    """Stream one log: decode, crop and store camera frames (and ground truth), decode zones."""
    camera = plan.detection.topic("camera")
    tof = plan.detection.topic("tof")
    gt = plan.detection.topic("gt") if gt_array is not None else None
    pose = plan.detection.topic("pose")
    layout = plan.layout
    size = (plan.k_source.width, plan.k_source.height)
    gt_layouts: dict[tuple[int, int], ZoneLayout] = {}
    frames = _Frames()
    for message in plan.reader.messages([t for t in (camera, tof, gt, pose) if t]):
        tick()
        if message.topic == camera:
            try:
                frame = decode_camera(message)
            except DecodeError as err:
                summary.corrupt_frames += 1
                log.debug("skipping a camera frame: %s", err)
                continue
            height, width = frame.image_rgb.shape[:2]
            if (width, height) != size:
                summary.corrupt_frames += 1
                log.debug("skipping a %dx%d frame of a %dx%d camera", width, height, *size)
                continue
            images.append(layout.image(frame.image_rgb))
            frames.stamp_ns.append(frame.stamp_ns)
            frames.log_ns.append(message.log_time_ns)
            summary.camera_frames += 1
        elif message.topic == tof:
            zones = try_decode_tof(message, cfg)
            if zones is None or zones.grid != layout.grid:
                summary.corrupt_tof += 1
                continue
            frames.tof_stamp_ns.append(zones.stamp_ns)
            frames.tof_log_ns.append(message.log_time_ns)
            frames.tof_depth.append(layout.arrange(zones.depth_m))
            frames.tof_valid.append(layout.arrange(zones.valid))
            if zones.sigma_m.size:
                frames.tof_sigma.append(layout.arrange(zones.sigma_m))
            else:
                frames.has_sigma = False
                frames.tof_sigma.append(np.zeros_like(frames.tof_depth[-1]))
            summary.tof_frames += 1
        elif gt_array is not None and message.topic == gt:
            try:
                depth = decode_depth(message)
            except DecodeError as err:
                log.debug("skipping a ground-truth frame: %s", err)
                continue
            gh, gw = depth.depth_m.shape
            gt_layout = gt_layouts.get((gw, gh))
            if gt_layout is None:
                gt_layout = gt_layouts[(gw, gh)] = _scaled(layout, gw / size[0], gh / size[1])
            frames.gt_rows.append(gt_array.append(gt_layout.depth(depth.depth_m)))
            frames.gt_stamp_ns.append(depth.stamp_ns)
            frames.gt_log_ns.append(message.log_time_ns)
            summary.gt_frames += 1
        elif pose is not None and message.topic == pose:
            try:
                frame_pose = decode_pose(message)
            except DecodeError as err:
                log.debug("skipping a pose: %s", err)
                continue
            frames.world_T_cam.append(frame_pose.world_T_cam)
            frames.pose_stamp_ns.append(frame_pose.stamp_ns)
            frames.pose_log_ns.append(message.log_time_ns)
    return frames


def _sync_log(
    plan: LogPlan,
    cfg: IngestConfig,
    frames: _Frames,
    images: npt.NDArray[np.uint8],
    base_row: int,
    summary: LogSummary,
) -> dict[str, npt.NDArray[Any]]:
    """Pair one log's frames with ToF frames and ground truth; choose and split its triplets.

    `images` holds all frames stored so far; this log's are rows `base_row` on. Returns the
    log's per-frame arrays and its triplets as dataset rows.
    """
    n = len(frames.stamp_ns)
    if n == 0:
        raise InputError(
            f"{plan.path}: no readable camera frame ({summary.corrupt_frames} corrupt)"
        )
    if not frames.tof_stamp_ns:
        raise InputError(f"{plan.path}: no readable ToF message ({summary.corrupt_tof} corrupt)")
    base = time_base(frames.stamp_ns, frames.tof_stamp_ns, frames.tof_log_ns, cfg.sync.tolerance_s)
    if base.use_log_time:
        log.warning(LOG_TIME_WARNING, plan.path)

    def times(stamp_ns: list[int], log_ns: list[int]) -> npt.NDArray[np.int64]:
        return base.time_ns(np.asarray(stamp_ns, np.int64), np.asarray(log_ns, np.int64))

    cam = times(frames.stamp_ns, frames.log_ns)
    tof = times(frames.tof_stamp_ns, frames.tof_log_ns)
    gt_stamps = times(frames.gt_stamp_ns, frames.gt_log_ns)
    pose_stamps = times(frames.pose_stamp_ns, frames.pose_log_ns)
    order = np.argsort(tof, kind="stable")
    pair = pair_nearest(cam, tof[order], base.tolerance_ns)
    paired = pair >= 0
    source = order[np.where(paired, pair, 0)]
    depth = np.stack(frames.tof_depth)[source]
    sigma = np.stack(frames.tof_sigma)[source]
    valid = np.stack(frames.tof_valid)[source] & paired[:, None, None]
    depth[~paired] = 0.0
    sigma[~paired] = 0.0
    offset = np.where(paired, tof[source] - cam, 0)
    summary.synced = int(paired.sum())

    gt_index = np.full(n, -1, np.int64)
    if gt_stamps.size:
        gt_order = np.argsort(gt_stamps, kind="stable")
        # Ground truth belongs to the camera frame of the same stamp; allow half a frame.
        gt_pair = pair_nearest(cam, gt_stamps[gt_order], median_period_ns(cam) // 2)
        rows = np.asarray(frames.gt_rows, np.int64)[gt_order]
        gt_index = np.where(gt_pair >= 0, rows[np.maximum(gt_pair, 0)], -1)

    world_T_cam = np.full((n, 4, 4), np.nan, np.float64)
    if pose_stamps.size:
        pose_order = np.argsort(pose_stamps, kind="stable")
        # A ground-truth pose belongs to the camera frame of its stamp, as ground-truth depth.
        pose_pair = pair_nearest(cam, pose_stamps[pose_order], median_period_ns(cam) // 2)
        poses = np.stack(frames.world_T_cam)[pose_order]
        has_pose = pose_pair >= 0
        world_T_cam[has_pose] = poses[pose_pair[has_pose]]
        summary.pose_frames = int(has_pose.sum())

    synced = np.flatnonzero(paired)
    synced = synced[np.argsort(cam[synced], kind="stable")]
    t = cfg.triplets
    local, summary.no_sources = select_triplets(
        cam[synced], t.stride, t.offset_s, t.offset_tolerance
    )
    triplets = synced[local] if local.size else np.zeros((0, 3), np.int64)
    if triplets.size and t.min_motion > 0:
        moving = motion(images, triplets + base_row) >= t.min_motion
        summary.still = int(np.count_nonzero(~moving))
        triplets = triplets[moving]
    triplets, split, summary.split_gap = split_by_time(triplets, cam, t.val_fraction)
    summary.triplets = len(triplets)
    return {
        "stamp_ns": cam,
        "K": np.broadcast_to(plan.k_model.K.astype(np.float32), (n, 3, 3)),
        "tof_depth_m": depth.astype(np.float32),
        "tof_sigma_m": sigma.astype(np.float32),
        "tof_valid": valid,
        "tof_offset_ns": offset.astype(np.int64),
        "gt_index": gt_index.astype(np.int64),
        "world_T_cam": world_T_cam,
        "triplets": (triplets + base_row).astype(np.int64),
        "split": split,
    }


def _layout_record(plan: LogPlan) -> dict[str, Any]:
    layout = plan.layout
    r = layout.region
    return {
        "region_px": [r.x0, r.y0, r.width, r.height],
        "valid_box_px": list(layout.valid_box(plan.k_source.width, plan.k_source.height)),
        "tof_fov_deg": list(plan.tof_fov_deg) if plan.tof_fov_deg else None,
        "tof_grid": list(layout.grid),
    }


def ingest_logs(
    paths: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    cfg: IngestConfig | None = None,
    progress: ProgressCallback | None = None,
    force: bool = False,
    imports: ImportConfig | None = None,
) -> IngestSummary | ImportSummary:
    """Read logs and write one dataset folder; return what was read, kept and dropped.

    The output rule of `selftof.io.outputs` applies: never over or inside an input; an existing
    `out_dir` is replaced only with `force` and only when it is a dataset (`DATASET_OUTPUT`); an
    empty folder is used as it is. The dataset appears only complete, never half-written.
    Published data sets (NYU Depth v2, ZJU-L5: `selftof.data.imported.source_kind`) go to
    `ingest_imported` with `imports`.
    """
    cfg = cfg or IngestConfig()
    if not paths:
        raise UsageError("no logs to ingest")
    log_paths = [Path(p) for p in paths]
    check_distinct(log_paths)
    if any(source_kind(p) is not None for p in log_paths):
        return ingest_imported(log_paths, out_dir, cfg, imports, progress, force)
    if imports is not None and imports != ImportConfig():
        raise UsageError(
            "--test-split, --zone-range, --zone-noise and --seed are for published data sets "
            "(NYU Depth v2, ZJU-L5), not logs"
        )
    inputs = (*log_paths, cfg.layout.boxes_path)
    out = check_output(out_dir, DATASET_OUTPUT, inputs=inputs, force=force)
    size = (cfg.layout.height, cfg.layout.width)
    with contextlib.ExitStack() as stack:
        plans = []
        for path in log_paths:
            reader = stack.enter_context(open_log(path))
            plans.append(plan_log(path, reader, cfg))
        grids = {p.layout.model_grid for p in plans}
        if len(grids) > 1:
            raise InputError(f"the logs have different ToF grids: {sorted(grids)}")
        (grid,) = grids
        totals = [p.total for p in plans]
        total = None if any(t is None for t in totals) else sum(t or 0 for t in totals)
        done = 0

        def tick() -> None:
            nonlocal done
            done += 1
            if progress is not None:
                progress(done, total)

        writer = stack.enter_context(DatasetWriter(out, force, inputs))
        images = writer.growing("images", (*size, 3), np.uint8)
        any_gt = any(p.detection.topic("gt") for p in plans)
        gt_array = writer.growing("gt_depth_m", size, np.float32) if any_gt else None
        per_log: list[dict[str, npt.NDArray[Any]]] = []
        summaries: list[LogSummary] = []
        sources: list[dict[str, Any]] = []
        has_sigma = True
        for index, plan in enumerate(plans):
            summary = LogSummary(str(plan.path), dict(plan.detection.chosen))
            base_row = images.rows
            frames = _read_log(plan, cfg, images, gt_array, summary, tick)
            arrays = _sync_log(plan, cfg, frames, images.view(), base_row, summary)
            arrays["sequence"] = np.full(len(frames.stamp_ns), index, np.int32)
            has_sigma = has_sigma and frames.has_sigma
            salvaged = plan.reader.salvaged
            summary.salvage = "; ".join(s.describe() for s in salvaged) or None
            per_log.append(arrays)
            summaries.append(summary)
            sources.append(
                {
                    "path": str(plan.path),
                    "files": _file_hashes(plan.path),
                    "topics": dict(plan.detection.chosen),
                    "camera_intrinsics": dataclasses.asdict(plan.k_source),
                    "model_intrinsics": dataclasses.asdict(plan.k_model),
                    "layout": _layout_record(plan),
                    "counts": {
                        k: v
                        for k, v in dataclasses.asdict(summary).items()
                        if k not in ("path", "topics")
                    },
                }
            )
        pose_frames = sum(s.pose_frames for s in summaries)
        for name in per_log[0]:
            if name == "world_T_cam" and not pose_frames:
                continue  # optional: only datasets with ground-truth poses hold the array
            writer.save(name, np.concatenate([a[name] for a in per_log]))
        split = np.concatenate([a["split"] for a in per_log])
        train, val = int(np.count_nonzero(split == 0)), int(np.count_nonzero(split == 1))
        gt_frames = gt_array.rows if gt_array is not None else 0
        manifest = {
            "created_by": f"selftof {__version__}",
            "image_size": {"width": cfg.layout.width, "height": cfg.layout.height},
            "grid": {"rows": grid[0], "cols": grid[1]},
            "frames": images.rows,
            "triplets": train + val,
            "splits": {"train": train, "val": val},
            "has_gt": gt_frames > 0,
            "gt_frames": gt_frames,
            "has_sigma": has_sigma,
            "has_pose": pose_frames > 0,
            "pose_frames": pose_frames,
            "sources": sources,
            "config": to_dict(cfg),
        }
        writer.commit(manifest)
    return IngestSummary(
        out, tuple(summaries), images.rows, train + val, train, val, cfg.triplets.min_motion
    )
