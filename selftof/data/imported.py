"""Published depth data sets as selftof datasets: NYU Depth v2 and DELTAR's ZJU-L5.

`ingest_imported(paths, out_dir, cfg, imports)` is what `selftof ingest` does with such inputs
(`source_kind` tells them from logs). The readers (`selftof.data.nyu`, `selftof.data.zjul5`) yield
`ImportedFrame`s; this module simulates zones where the data set has none (DELTAR's histogram
peak, `selftof.geometry.tof_histogram`), chooses triplets for video, and writes the dataset
folder of `selftof.data.store`, so `selftof train` and `selftof evaluate` read it as any other.
Two arrays only these datasets have, for `selftof evaluate --protocol paper`:

| file | shape, dtype | what |
| --- | --- | --- |
| `eval_depth_m.npy` | (G, He, We) float32 | ground truth at the paper's scoring size, 0: none |
| `source_index.npy` | (N,) int64 | the frame's index in its source (file order, 0-based) |

and the manifest's `protocol` names the paper protocol (`selftof.evaluation.protocol`), the
ground truth's size and the region of it the model input covers. A reader error (truncated or
malformed file) discards the folder being built: nothing is written.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from selftof._version import __version__
from selftof.config import to_dict
from selftof.data.config import IngestConfig
from selftof.data.store import DATASET_OUTPUT, DatasetWriter, GrowingArray
from selftof.data.triplets import motion, select_triplets, split_by_time
from selftof.errors import DatasetError, UsageError
from selftof.io.outputs import check_output
from selftof.types import Intrinsics, ProgressCallback

__all__ = [
    "HDF5_SIGNATURE",
    "ImportConfig",
    "ImportPlan",
    "ImportedFrame",
    "ingest_imported",
    "is_hdf5",
    "paper_targets",
    "simulate_zones",
    "source_kind",
]

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
"""First bytes of an HDF5 file; MATLAB v7.3 .mat files put them after a 512-byte header."""
ZONE_GRID = (8, 8)
"""The VL53L5CX's zones, the grid SelfToF and DELTAR simulate."""


@dataclass(frozen=True)
class ImportConfig:
    """How a published data set becomes a dataset (beside `IngestConfig`'s size and triplets)."""

    test_split: bool = False
    """Only the official test frames: NYU's 654 labelled test images (`nyu_test_split.txt`),
    ZJU-L5's `test` list."""
    zone_range_m: float = 100.0
    """Histogram range of the simulated zones: SelfToF's runs lift DELTAR's 4 m sensor range to
    100 m (`--oracle` in its experiment files); 4.0 is DELTAR's."""
    zone_noise_m: float = 0.0
    """Standard deviation of Gaussian noise added to each simulated zone mean (0: none, as the
    papers simulate)."""
    seed: int = 0
    """Seed of that noise; the same seed and frame give the same noise."""

    def __post_init__(self) -> None:
        """Refuse a range or noise that cannot be simulated."""
        if not (np.isfinite(self.zone_range_m) and 0.04 < self.zone_range_m <= 1000.0):
            raise UsageError(f"--zone-range must be in (0.04, 1000] m, got {self.zone_range_m}")
        if not (np.isfinite(self.zone_noise_m) and 0.0 <= self.zone_noise_m <= 10.0):
            raise UsageError(f"--zone-noise must be in [0, 10] m, got {self.zone_noise_m}")
        if self.seed < 0:
            raise UsageError(f"--seed must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class ImportedFrame:
    """One frame of a published data set, already at the model input size (H, W)."""

    image_rgb: npt.NDArray[np.uint8]
    """(H, W, 3) RGB."""
    source_index: int
    """Index of the frame in its source, 0-based (file order)."""
    sequence: int
    """Which recording (scene) of the source it comes from."""
    stamp_ns: int
    """Time stamp (the frame's index where the format has no time)."""
    gt_depth_m: npt.NDArray[np.float32] | None = None
    """(H, W) ground truth, 0 where invalid; None for frames without."""
    eval_depth_m: npt.NDArray[np.float32] | None = None
    """(He, We) ground truth at the resolution the paper scores; None: no paper protocol."""
    zones: tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.bool_]] | None = (
        None
    )
    """Recorded (mean m, sigma m, valid), (R, C) each; None: simulate them from `sim_depth_m`."""
    sim_depth_m: npt.NDArray[np.float32] | None = None
    """(H, W) depth the zones are simulated from (None with recorded zones)."""


@dataclass
class ImportPlan:
    """One opened source: what it is, its geometry, and its frames (read lazily)."""

    path: Path
    kind: str
    """`nyu-labelled`, `nyu-raw` or `zju-l5`."""
    k_source: Intrinsics
    """Intrinsics of the source image (after any fixed crop)."""
    k_model: Intrinsics
    layout: dict[str, Any]
    """The layout record of the manifest (region, grid)."""
    total: int
    """Frames that will be yielded."""
    frames: Callable[[], Iterator[ImportedFrame]]
    protocol: dict[str, Any] | None = None
    """The manifest's `protocol` record, for data sets with a paper protocol."""
    video: bool = False
    """Frames are video: choose triplets."""
    info: dict[str, Any] = field(default_factory=dict)
    """More for the manifest's source record (split file, counts)."""


def is_hdf5(path: Path) -> bool:
    """Return whether a file starts like HDF5 (at byte 0, or 512 for a MATLAB v7.3 file)."""
    try:
        with path.open("rb") as f:
            head = f.read(512 + len(HDF5_SIGNATURE))
    except OSError:
        return False
    return head.startswith(HDF5_SIGNATURE) or head[512:] == HDF5_SIGNATURE


def source_kind(path: str | os.PathLike[str]) -> str | None:
    """Return which published data set a path is, or None (a log).

    A `.mat` file or another HDF5 file is NYU's labelled set; a folder with `data.json` is
    ZJU-L5; a folder of `r-*.ppm` frames (or of such scene folders) is NYU's raw video.
    """
    p = Path(path)
    if p.is_file():
        if p.suffix.lower() in (".mat", ".h5", ".hdf5") or is_hdf5(p):
            return "nyu-labelled"
        return None
    if p.is_dir():
        if (p / "data.json").is_file():
            return "zju-l5"
        if any(p.glob("r-*.ppm")) or any(
            q.is_dir() and any(q.glob("r-*.ppm")) for q in p.iterdir()
        ):
            return "nyu-raw"
    return None


def simulate_zones(
    depth_m: npt.NDArray[np.float32],
    grid: tuple[int, int],
    cfg: ImportConfig,
    frame_index: int,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Return (mean m, sigma m, valid), (R, C) each, of one (H, W) depth map's zones.

    DELTAR's histogram peak (`zone_peak_stats`) over `cfg.zone_range_m`; with `zone_noise_m`,
    Gaussian noise seeded by (seed, frame_index) is added to each valid mean (kept positive).
    """
    import torch

    from selftof.geometry.tof_histogram import zone_peak_stats

    stats = zone_peak_stats(
        torch.from_numpy(np.ascontiguousarray(depth_m, np.float32))[None, None],
        grid,
        max_range_m=cfg.zone_range_m,
    )
    mean = stats.mean_m[0].numpy().astype(np.float32)
    sigma = stats.sigma_m[0].numpy().astype(np.float32)
    valid = stats.valid[0].numpy().astype(bool)
    if cfg.zone_noise_m > 0:
        noise = np.random.default_rng([cfg.seed, frame_index]).normal(0.0, cfg.zone_noise_m, grid)
        mean = np.where(valid, np.maximum(mean + noise, 1e-3), 0.0).astype(np.float32)
    return mean, sigma, valid


@dataclass(frozen=True)
class ImportSummary:
    """What `ingest_imported` wrote."""

    out_dir: Path
    kind: str
    sources: int
    frames: int
    gt_frames: int
    valid_zones: float
    """Mean valid zones per frame."""
    triplets: int
    train: int
    val: int
    still: int = 0
    no_sources: int = 0

    def to_text(self) -> str:
        """Return a few readable lines."""
        lines = [
            f"wrote {self.out_dir}: {self.kind}, {self.sources} source(s), {self.frames} frames "
            f"({self.gt_frames} with ground truth, {self.valid_zones:.1f} valid zones a frame), "
            f"{self.triplets} triplets ({self.train} train, {self.val} validation)"
        ]
        dropped = [
            (self.no_sources, "targets without source frames at the offset"),
            (self.still, "still triplets"),
        ]
        parts = [f"{n} {what}" for n, what in dropped if n]
        if parts:
            lines.append("dropped: " + "; ".join(parts))
        return "\n".join(lines)


def _plan(path: Path, kind: str, cfg: IngestConfig, imports: ImportConfig) -> ImportPlan:
    if kind == "nyu-labelled":
        from selftof.data.nyu import plan_labelled

        return plan_labelled(path, cfg, imports)
    if kind == "nyu-raw":
        from selftof.data.nyu import plan_raw

        return plan_raw(path, cfg, imports)
    from selftof.data.zjul5 import plan_zjul5

    return plan_zjul5(path, cfg, imports)


def ingest_imported(
    paths: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    cfg: IngestConfig | None = None,
    imports: ImportConfig | None = None,
    progress: ProgressCallback | None = None,
    force: bool = False,
) -> ImportSummary:
    """Write one dataset folder from published data-set files (all of one kind).

    The output rule is `selftof ingest`'s (`DATASET_OUTPUT`: never over an input, `--force`
    replaces only a dataset); a read error leaves nothing behind.
    """
    cfg = cfg or IngestConfig()
    imports = imports or ImportConfig()
    sources = [Path(p) for p in paths]
    if not sources:
        raise UsageError("nothing to ingest")
    kinds = {source_kind(p) for p in sources}
    if None in kinds or len(kinds) > 1:
        raise UsageError(
            "give published data sets of one kind (NYU labelled .mat, NYU raw scene folders, or "
            "ZJU-L5 folders), not a mix with each other or with logs"
        )
    (kind,) = kinds
    assert kind is not None
    if kind == "nyu-labelled" and len(sources) > 1:
        raise UsageError("give one NYU labelled .mat file")
    from selftof.data.ingest import _file_hashes  # ingest imports this module: not at the top

    out = check_output(out_dir, DATASET_OUTPUT, inputs=sources, force=force)
    plans = [_plan(p, kind, cfg, imports) for p in sources]
    total = sum(p.total for p in plans)
    height, width = cfg.layout.height, cfg.layout.width
    grid = ZONE_GRID
    with contextlib.ExitStack() as stack:
        writer = stack.enter_context(DatasetWriter(out, force, sources))
        images = writer.growing("images", (height, width, 3), np.uint8)
        eval_size: tuple[int, int] | None = None
        if plans[0].protocol:
            eval_height, eval_width = plans[0].protocol["eval_size"]
            eval_size = (int(eval_height), int(eval_width))
        # Made at the first frame with ground truth: a dataset without any has no such arrays.
        gt: GrowingArray | None = None
        eval_gt: GrowingArray | None = None
        per: dict[str, list[Any]] = {
            k: []
            for k in (
                "stamp_ns",
                "sequence",
                "source_index",
                "tof_depth_m",
                "tof_sigma_m",
                "tof_valid",
                "gt_index",
                "K",
            )
        }
        triplets: list[npt.NDArray[np.int64]] = []
        splits: list[npt.NDArray[np.uint8]] = []
        counts = {"still": 0, "no_sources": 0}
        done = 0
        sequence_base = 0
        source_records = []
        for plan in plans:
            if plan.protocol and tuple(plan.protocol["eval_size"]) != eval_size:
                raise UsageError(f"{plan.path}: its ground truth differs in size from the first")
            first_row = images.rows
            sequences: set[int] = set()
            for frame in plan.frames():
                row = images.append(frame.image_rgb)
                if frame.zones is not None:
                    mean, sigma, valid = frame.zones
                else:
                    assert frame.sim_depth_m is not None
                    mean, sigma, valid = simulate_zones(frame.sim_depth_m, grid, imports, row)
                per["tof_depth_m"].append(mean)
                per["tof_sigma_m"].append(sigma)
                per["tof_valid"].append(valid)
                per["stamp_ns"].append(frame.stamp_ns)
                per["sequence"].append(sequence_base + frame.sequence)
                per["source_index"].append(frame.source_index)
                per["K"].append(plan.k_model.K.astype(np.float32))
                sequences.add(frame.sequence)
                gt_row = -1
                if frame.gt_depth_m is not None:
                    if gt is None:
                        gt = writer.growing("gt_depth_m", (height, width), np.float32)
                        if eval_size is not None:
                            eval_gt = writer.growing("eval_depth_m", eval_size, np.float32)
                    gt_row = gt.append(frame.gt_depth_m)
                    if eval_gt is not None:
                        eval_gt.append(
                            frame.eval_depth_m
                            if frame.eval_depth_m is not None
                            else np.zeros(eval_gt.row_shape, np.float32)
                        )
                per["gt_index"].append(gt_row)
                done += 1
                if progress is not None:
                    progress(done, total)
            if plan.video:
                _video_triplets(plan, cfg, per, images.view(), first_row, triplets, splits, counts)
            sequence_base += max(sequences, default=-1) + 1
            source_records.append(
                {
                    "path": str(plan.path),
                    "kind": plan.kind,
                    "files": _file_hashes(plan.path),
                    "topics": {},
                    "camera_intrinsics": dataclasses.asdict(plan.k_source),
                    "model_intrinsics": dataclasses.asdict(plan.k_model),
                    "layout": plan.layout,
                    "counts": {"frames": images.rows - first_row},
                    **plan.info,
                }
            )
        if images.rows == 0:
            raise UsageError("the sources hold no frame to ingest")
        n = images.rows
        trip = np.concatenate(triplets) if triplets else np.zeros((0, 3), np.int64)
        split = np.concatenate(splits) if splits else np.zeros(0, np.uint8)
        writer.save("stamp_ns", np.asarray(per["stamp_ns"], np.int64))
        writer.save("sequence", np.asarray(per["sequence"], np.int32))
        writer.save("source_index", np.asarray(per["source_index"], np.int64))
        writer.save("K", np.stack(per["K"]).astype(np.float32))
        writer.save("tof_depth_m", np.stack(per["tof_depth_m"]).astype(np.float32))
        writer.save("tof_sigma_m", np.stack(per["tof_sigma_m"]).astype(np.float32))
        valid_all = np.stack(per["tof_valid"]).astype(bool)
        writer.save("tof_valid", valid_all)
        writer.save("tof_offset_ns", np.zeros(n, np.int64))
        writer.save("gt_index", np.asarray(per["gt_index"], np.int64))
        writer.save("triplets", trip.astype(np.int64))
        writer.save("split", split.astype(np.uint8))
        train, val = int(np.count_nonzero(split == 0)), int(np.count_nonzero(split == 1))
        gt_frames = gt.rows if gt is not None else 0
        manifest = {
            "created_by": f"selftof {__version__}",
            "image_size": {"width": width, "height": height},
            "grid": {"rows": grid[0], "cols": grid[1]},
            "frames": n,
            "triplets": train + val,
            "splits": {"train": train, "val": val},
            "has_gt": gt_frames > 0,
            "gt_frames": gt_frames,
            "has_sigma": True,
            "has_pose": False,
            "pose_frames": 0,
            "sources": source_records,
            "config": {**to_dict(cfg), "import": to_dict(imports)},
            "protocol": plans[0].protocol if gt_frames else None,
        }
        writer.commit(manifest)
    return ImportSummary(
        out,
        kind,
        len(plans),
        n,
        gt_frames,
        float(valid_all.reshape(n, -1).sum(axis=1).mean()),
        train + val,
        train,
        val,
        counts["still"],
        counts["no_sources"],
    )


def _video_triplets(
    plan: ImportPlan,
    cfg: IngestConfig,
    per: dict[str, list[Any]],
    images: npt.NDArray[np.uint8],
    first_row: int,
    triplets: list[npt.NDArray[np.int64]],
    splits: list[npt.NDArray[np.uint8]],
    counts: dict[str, int],
) -> None:
    """Choose and split triplets per sequence of one source's frames (rows `first_row` on)."""
    stamps = np.asarray(per["stamp_ns"][first_row:], np.int64)
    seqs = np.asarray(per["sequence"][first_row:], np.int64)
    t = cfg.triplets
    for seq in np.unique(seqs):
        rows = np.flatnonzero(seqs == seq)
        rows = rows[np.argsort(stamps[rows], kind="stable")]
        local, missing = select_triplets(stamps[rows], t.stride, t.offset_s, t.offset_tolerance)
        counts["no_sources"] += missing
        chosen = rows[local] if local.size else np.zeros((0, 3), np.int64)
        if chosen.size and t.min_motion > 0:
            moving = motion(images, chosen + first_row) >= t.min_motion
            counts["still"] += int(np.count_nonzero(~moving))
            chosen = chosen[moving]
        kept, codes, _ = split_by_time(chosen, stamps, t.val_fraction)
        triplets.append((kept + first_row).astype(np.int64))
        splits.append(codes)


def paper_targets(
    root: str | os.PathLike[str], manifest: dict[str, Any]
) -> tuple[dict[str, Any], npt.NDArray[np.float32]]:
    """Return a dataset's protocol record and its `eval_depth_m` (G, He, We), memory-mapped.

    Raise DatasetError for a dataset without them (one not made from a published data set).
    """
    record = manifest.get("protocol")
    path = Path(root) / "eval_depth_m.npy"
    if not isinstance(record, dict) or not path.is_file():
        raise DatasetError(
            f"{root} has no ground truth at a paper's resolution: --protocol paper needs a "
            "dataset ingested from NYU Depth v2's labelled .mat or from ZJU-L5 (docs/datasets.md)"
        )
    try:
        depth: npt.NDArray[np.float32] = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as err:
        raise DatasetError(f"{root}: cannot read {path.name}: {err}") from err
    expected = manifest.get("arrays", {}).get("eval_depth_m", {}).get("shape")
    if expected is None or list(depth.shape) != expected or depth.ndim != 3:
        raise DatasetError(f"{root}: {path.name} does not match the manifest")
    if list(depth.shape[1:]) != list(record.get("eval_size", [])):
        raise DatasetError(f"{root}: {path.name} is not of the protocol's size")
    return record, depth
