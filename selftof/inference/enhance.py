"""Enhance a log: the same recording with dense metric depth added (`selftof enhance`).

`enhance_log(log, out, cfg)` writes an MCAP file holding every schema, channel, message (log
time, publish time, sequence and bytes unchanged), metadata record and attachment of the input,
plus, for every camera frame:

- `/selftof/depth` (`EnhanceConfig.depth_topic`): `sensor_msgs/msg/Image` 32FC1 in metres, NaN
  where no depth is defined, with the camera frame's header and log time;
- `/selftof/camera_info`: the CameraInfo of exactly that image (the zone layout's crop and the
  resize applied), so back-projecting the depth with it gives the right 3D points;
- with `points`, `/selftof/points`: a `sensor_msgs/msg/PointCloud2` in the camera frame;

and a metadata record `selftof.enhance` naming the model, its sha256, the settings and the
selftof version.

Topics and the zone layout are chosen by ingest's own planning code; frames are paired with
ToF frames as ingest pairs them (`StreamPairer` gives `pair_nearest`'s pairs in one pass; the
tolerance comes from a first pass over the small ToF messages, as ingest derives it) and
enhanced by a trained DepthNet (`method="selftof"`) or a classic baseline.

The settings and the summary are `selftof.inference.enhance_config`'s, the planning (topics,
layouts, estimator, pairing) `selftof.inference.enhance_plan`'s. The log is read once more, in
time order and in constant memory, by the three threads of `selftof.inference.pipeline`. The
output is written to a temporary file and renamed into place only when complete (`LogWriter`);
an error or an interruption leaves nothing behind.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from selftof._version import __version__
from selftof.config import to_dict
from selftof.errors import UsageError
from selftof.evaluation.methods import METHODS, MODEL_METHOD
from selftof.inference.enhance_config import EnhanceConfig, EnhanceSummary, parse_output_size
from selftof.inference.enhance_plan import EnhancePlan, plan_enhance
from selftof.inference.pipeline import (
    MB,
    ByteQueue,
    Counts,
    FrameReader,
    OutputSpec,
    RecordWriter,
    Worker,
    raise_worker_error,
    run_batches,
)
from selftof.io.outputs import check_output
from selftof.io.passthrough import PassthroughReader
from selftof.io.reader import open_log
from selftof.io.writer import LogWriter, log_output
from selftof.types import ProgressCallback

__all__ = [
    "ENHANCE_PRODUCER",
    "METHODS",
    "EnhanceConfig",
    "EnhanceSummary",
    "enhance_log",
    "parse_output_size",
]

ENHANCE_PRODUCER = "selftof.enhance"
"""The metadata record an enhanced log carries (provenance), which marks it as enhance's own."""
ENHANCED_LOG = log_output("mcap", ENHANCE_PRODUCER, "selftof enhance")
"""What `enhance_log` writes, for `selftof.io.outputs`: `force` replaces only an enhanced log."""

log = logging.getLogger(__name__)


@contextmanager
def _torch_threads(threads: int | None) -> Iterator[None]:
    """Run the block with `threads` torch CPU threads (unchanged when None), then restore."""
    if threads is None:
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _output_spec(cfg: EnhanceConfig) -> OutputSpec:
    """Return what the pipeline needs of the config."""
    return OutputSpec(
        depth_topic=cfg.depth_topic,
        info_topic=cfg.info_topic,
        cloud_topic=cfg.cloud_topic if cfg.points else None,
        points_stride=cfg.points_stride,
        points_rgb=cfg.points_rgb,
        batch_size=cfg.batch_size,
        max_backlog_bytes=cfg.max_backlog_mb * MB,
        stream=cfg.stream,
    )


def _run(
    plan: EnhancePlan,
    cfg: EnhanceConfig,
    source: PassthroughReader,
    writer: LogWriter,
    progress: ProgressCallback | None,
) -> Counts:
    """Run the reader and writer threads around the estimator, in the caller's thread."""
    spec = _output_spec(cfg)
    estimation = plan.estimation
    out_layout = estimation.out_layout
    k = plan.camera_k
    counts = Counts()
    stop = threading.Event()
    frames_q = ByteQueue(cfg.queue_mb * MB, stop)
    writes_q = ByteQueue(cfg.queue_mb * MB, stop)
    reading = FrameReader(
        source,
        frames_q,
        plan.camera,
        plan.tof,
        plan.decoders,
        plan.sync,
        spec,
        plan.ingest,
        plan.ingest_plan.layout,
        estimation.work_layout,
        out_layout,
        (k.width, k.height),
    )
    box = out_layout.valid_box(k.width, k.height)
    writing = RecordWriter(writer, writes_q, spec, out_layout, plan.depth_k, box, counts)
    threads = [
        Worker("selftof-enhance-read", reading.run, stop),
        Worker("selftof-enhance-write", writing.run, stop),
    ]
    for thread in threads:
        thread.start()
    try:
        run_batches(
            estimation.estimator, frames_q, writes_q, threads, spec, counts, plan.sync, progress
        )
        for thread in threads:
            thread.join()
    except BaseException:
        stop.set()
        for thread in threads:
            thread.join()
        raise_worker_error(threads)
        raise
    raise_worker_error(threads)
    return counts


def enhance_log(
    log_path: str | Path,
    out_path: str | Path,
    cfg: EnhanceConfig | None = None,
    progress: ProgressCallback | None = None,
    force: bool = False,
    announce: Callable[[str], None] | None = None,
) -> EnhanceSummary:
    """Write `out_path`: the log at `log_path` with dense metric depth added (see the module).

    The output rule of `selftof.io.outputs` applies (`ENHANCED_LOG`): never over or inside an
    input (the log, the model, the zone-box file); an existing output is replaced only with
    `force` and only if `enhance_log` wrote it; written atomically.
    `progress(done, total)` counts camera frames; `announce(line)` is told which model runs
    (`LoadedModel.describe`) once it is loaded, before any frame is read.
    """
    start = time.monotonic()
    cfg = cfg or EnhanceConfig()
    log_path, out = Path(log_path), Path(out_path)
    inputs = (
        log_path,
        cfg.model if cfg.method == MODEL_METHOD else None,
        cfg.ingest.layout.boxes_path,
    )
    check_output(out, ENHANCED_LOG, inputs=inputs, force=force)
    new_topics = [cfg.depth_topic, cfg.info_topic] + ([cfg.cloud_topic] if cfg.points else [])
    if len(set(new_topics)) != len(new_topics):
        raise UsageError(f"the depth, camera info and points topics must differ: {new_topics}")

    with open_log(log_path) as reader, _torch_threads(cfg.threads):
        existing = {t.name for t in reader.topics()} & set(new_topics)
        if existing:
            raise UsageError(
                f"{log_path} already has {', '.join(sorted(existing))}; choose other topics "
                "with --depth-topic (an enhanced log can be enhanced again under new names)"
            )
        plan = plan_enhance(log_path, reader, cfg, announce)
        with (
            PassthroughReader(log_path) as source,
            LogWriter(
                out,
                "mcap",
                overwrite=force,
                compression=cfg.compression,
                producer=ENHANCE_PRODUCER,
                command="selftof enhance",
            ) as writer,
        ):
            counts = _run(plan, cfg, source, writer, progress)
            salvage = "; ".join(s.describe() for s in source.salvaged) or None
            if salvage:
                log.warning("%s", salvage)
            writer.add_metadata(ENHANCE_PRODUCER, _provenance(cfg, plan, counts))
            byte_exact = source.byte_exact
    estimation = plan.estimation
    return EnhanceSummary(
        output=out,
        method=cfg.method,
        model_path=estimation.model_path,
        model_sha256=estimation.model_sha256,
        camera_frames=counts.camera,
        enhanced=counts.enhanced,
        no_tof=counts.no_tof,
        no_zones=counts.no_zones,
        corrupt=counts.corrupt,
        messages_copied=counts.messages,
        channels_copied=counts.channels,
        byte_exact=byte_exact,
        depth_size=(estimation.out_layout.width, estimation.out_layout.height),
        depth_intrinsics=plan.depth_k,
        topics=tuple(new_topics),
        output_bytes=out.stat().st_size,
        seconds=time.monotonic() - start,
        device=estimation.device,
        precision=estimation.precision,
        salvage=salvage,
        model=estimation.model,
    )


def _provenance(cfg: EnhanceConfig, plan: EnhancePlan, counts: Counts) -> dict[str, str]:
    """Return the `selftof.enhance` metadata record: what made the new channels, and how."""
    estimation = plan.estimation
    out_layout = estimation.out_layout
    region = out_layout.region
    k = plan.depth_k
    record = {
        "selftof_version": __version__,
        "method": cfg.method,
        "source": str(plan.log_path),
        "depth_topic": cfg.depth_topic,
        "camera_info_topic": cfg.info_topic,
        "points_topic": cfg.cloud_topic if cfg.points else "",
        "camera_topic": plan.camera,
        "tof_topic": plan.tof,
        "depth_size": f"{out_layout.width}x{out_layout.height}",
        "depth_intrinsics": json.dumps([k.fx, k.fy, k.cx, k.cy]),
        "zone_region_px": json.dumps([region.x0, region.y0, region.width, region.height]),
        "tof_fov_deg": json.dumps(plan.ingest_plan.tof_fov_deg),
        "sync_tolerance_ns": str(plan.sync.tolerance_ns),
        "sync_time_base": "log time" if plan.sync.use_log_time else "header stamps",
        "device": estimation.device,
        "precision": estimation.precision,
        "frames": str(counts.camera),
        "frames_enhanced": str(counts.enhanced),
        "frames_no_tof": str(counts.no_tof),
        "frames_no_zones": str(counts.no_zones),
        "frames_corrupt": str(counts.corrupt),
        "settings": json.dumps(to_dict(cfg)),
    }
    record.update(estimation.model_record)
    return record
