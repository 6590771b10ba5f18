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

The log is read once more, in time order and in constant memory, by the three threads of
`selftof.inference.pipeline`. The output is written to a temporary file and renamed into
place only when complete (`LogWriter`); an error or an interruption leaves nothing behind.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from selftof._version import __version__
from selftof.config import check_frame_memory, parse_size, to_dict
from selftof.data.config import IngestConfig
from selftof.data.layout import ZoneLayout
from selftof.data.plan import LogPlan, plan_log, try_decode_tof
from selftof.data.stream import StreamSyncConfig
from selftof.data.sync import LOG_TIME_WARNING, time_base
from selftof.errors import InputError, UsageError
from selftof.evaluation.baselines import BaselineConfig
from selftof.evaluation.methods import METHODS, MODEL_METHOD
from selftof.inference.estimate import BaselineEstimator, DepthEstimator, ModelEstimator
from selftof.inference.pipeline import (
    MB,
    ByteQueue,
    Counts,
    FrameReader,
    OutputSpec,
    RecordWriter,
    SyncPlan,
    Worker,
    raise_worker_error,
    run_batches,
)
from selftof.io.decode import message_stamp_ns
from selftof.io.detect import NONE, sibling_topic
from selftof.io.errors import DecodeError
from selftof.io.outputs import check_output
from selftof.io.passthrough import PassthroughReader
from selftof.io.reader import Decoder, LogMessage, LogReader, open_log
from selftof.io.writer import LogWriter, log_output
from selftof.types import Intrinsics, ProgressCallback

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
OUTPUT_BYTES_PER_PIXEL = 32
"""Memory held per depth pixel of a frame in flight (depth, its message, resampling buffers),
so an output size that cannot fit is refused before any work."""

log = logging.getLogger(__name__)

BACKENDS: tuple[str, ...] = ("torch", "onnxruntime")
"""What runs a trained model."""


@dataclass(frozen=True)
class EnhanceConfig:
    """What `enhance_log` does, besides the paths."""

    method: str = MODEL_METHOD
    """selftof (a trained DepthNet, `model`) or a baseline: nearest, bilinear, guided."""
    model: str | None = None
    """Checkpoint file, training run directory or `default`, for method selftof; None: the
    model bundled with selftof (`selftof.models.bundled`)."""
    ingest: IngestConfig = field(default_factory=IngestConfig)
    """Topics, intrinsics, zone layout, ToF validity and sync tolerance, as ingest takes them
    (ground truth is left out; triplets play no part). The layout's size is the baselines'
    working size; a model runs at its own input size."""
    depth_topic: str = "/selftof/depth"
    """Topic of the enhanced depth images."""
    camera_info_topic: str | None = None
    """Topic of their CameraInfo; None: `camera_info` beside the depth topic."""
    points: bool = False
    """Also write the depth as a point cloud."""
    points_topic: str | None = None
    """Topic of the point clouds; None: `points` beside the depth topic."""
    points_stride: int = 2
    """Take every n-th pixel in each direction for the point cloud."""
    points_rgb: bool = True
    """Colour the points with the camera image (PCL's packed `rgb` field)."""
    output_size: str = "model"
    """Depth image size: `model` (the model's input, or the layout's size for baselines),
    `native` (the zone region at the camera's resolution) or `WxH` pixels."""
    batch_size: int = 8
    """Frames per network call."""
    device: str = "auto"
    """auto (a GPU when there is one), cpu, cuda or cuda:N."""
    precision: str = "auto"
    """auto (bf16 where the hardware runs it fast), fp32 or bf16."""
    backend: Literal["torch", "onnxruntime"] = "torch"
    """What runs the model: torch (a checkpoint, run or export), or onnxruntime (an ONNX graph
    from `selftof export --format onnx`, on the CPU in fp32; the `onnx` extra)."""
    threads: int | None = None
    """CPU threads for the network; None: torch's default (one per core). Reading and writing
    take two more threads, so fewer than the cores can be faster on a many-core machine."""
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    stream: StreamSyncConfig = field(default_factory=StreamSyncConfig)
    queue_mb: float = 64.0
    """Most bytes held between the reader and the network, and between the network and the
    writer: room for a few batches of frames read ahead, so reading hides behind compute."""
    max_backlog_mb: float = 256.0
    """Most message bytes held back while frames wait for their ToF pair; past it the oldest
    frame is paired with what has arrived."""
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    """Chunk compression of the output MCAP."""

    def __post_init__(self) -> None:
        """Reject settings that cannot work."""
        if self.method not in METHODS:
            raise UsageError(f"unknown method {self.method!r}; choose {', '.join(METHODS)}")
        if self.batch_size < 1 or self.points_stride < 1:
            raise UsageError("batch size and points stride must be at least 1")
        if self.threads is not None and self.threads < 1:
            raise UsageError(f"threads must be at least 1, got {self.threads}")
        if self.queue_mb <= 0 or self.max_backlog_mb <= 0:
            raise UsageError("queue_mb and max_backlog_mb must be positive")
        if not self.depth_topic:
            raise UsageError("the depth topic needs a name")
        if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", self.device):
            raise UsageError(f"unknown device {self.device!r}; choose auto, cpu, cuda or cuda:N")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise UsageError(f"unknown precision {self.precision!r}; choose auto, fp32 or bf16")
        if self.backend not in BACKENDS:
            raise UsageError(f"unknown backend {self.backend!r}; choose {', '.join(BACKENDS)}")
        size = parse_output_size(self.output_size)
        if isinstance(size, tuple):
            check_frame_memory(*size, OUTPUT_BYTES_PER_PIXEL, "--output-size", self.batch_size)

    @property
    def info_topic(self) -> str:
        """Return the CameraInfo topic of the depth images."""
        return self.camera_info_topic or sibling_topic(self.depth_topic, "camera_info")

    @property
    def cloud_topic(self) -> str:
        """Return the point cloud topic."""
        return self.points_topic or sibling_topic(self.depth_topic, "points")


def parse_output_size(text: str) -> str | tuple[int, int]:
    """Return "model", "native" or (width, height) from an output-size setting (`WxH` or `N`,
    `selftof.config.parse_size`'s grammar)."""
    if text in ("model", "native"):
        return text
    try:
        return parse_size(text, "--output-size")
    except UsageError:
        raise UsageError(
            f"--output-size takes model, native, N or WxH (pixels, width first), got {text!r}"
        ) from None


@dataclass(frozen=True)
class EnhanceSummary:
    """What `enhance_log` wrote."""

    output: Path
    method: str
    model_path: str | None
    model_sha256: str | None
    camera_frames: int
    """Camera messages read."""
    enhanced: int
    """Frames whose depth image has depth."""
    no_tof: int
    """Frames without a ToF frame within the tolerance (all-NaN depth written)."""
    no_zones: int
    """Frames whose ToF frame has no valid zone, or no zone that gives a scale (all NaN)."""
    corrupt: int
    """Camera messages that could not be decoded, or of another size (no depth written)."""
    messages_copied: int
    channels_copied: int
    byte_exact: bool
    """Whether the copied messages keep the input's bytes (not for ROS 1 bags)."""
    depth_size: tuple[int, int]
    """(width, height) of the depth images."""
    depth_intrinsics: Intrinsics
    topics: tuple[str, ...]
    """The channels added."""
    output_bytes: int
    seconds: float
    device: str
    precision: str
    salvage: str | None = None
    model: str | None = None
    """One line naming the model (`LoadedModel.describe`), for method selftof."""

    @property
    def frames_per_s(self) -> float:
        """Return camera frames handled per second, end to end."""
        return self.camera_frames / self.seconds if self.seconds > 0 else 0.0

    def to_text(self) -> str:
        """Return a few readable lines: what was enhanced, skipped, copied, and how fast."""
        model = f", {self.model}" if self.model else ""
        width, height = self.depth_size
        lines = [
            f"wrote {self.output} ({self.output_bytes / MB:.1f} MiB): {self.enhanced} of "
            f"{self.camera_frames} camera frames enhanced with {self.method}{model}",
            f"added {', '.join(self.topics)}: {width}x{height} 32FC1 metres, NaN where no depth",
        ]
        skipped = [
            (self.no_tof, "without a ToF frame in time (NaN depth)"),
            (self.no_zones, "without a usable zone (NaN depth)"),
            (self.corrupt, "unreadable or of another size (no depth)"),
        ]
        parts = [f"{n} {what}" for n, what in skipped if n]
        if parts:
            lines.append("skipped: " + "; ".join(parts))
        how = "byte for byte" if self.byte_exact else "converted from ROS 1 to CDR"
        lines.append(
            f"copied {self.messages_copied} messages on {self.channels_copied} channels ({how})"
        )
        lines.append(
            f"throughput: {self.frames_per_s:.1f} frames/s ({self.seconds:.1f} s) on "
            f"{self.device}, {self.precision}"
        )
        if self.salvage:
            lines.append(f"salvaged: {self.salvage}")
        return "\n".join(lines)


# -- planning --------------------------------------------------------------------------------


def _sync_plan(
    reader: LogReader,
    first_camera: LogMessage,
    tof: str,
    layout: ZoneLayout,
    cfg: IngestConfig,
) -> SyncPlan:
    """Settle the pairing as ingest does (`selftof.data.sync.time_base`), from a pass over the
    ToF topic.

    The ToF stamps are read first (all of them, unless the tolerance is given: then the first);
    camera stamps are judged by the first frame, as reading them all would cost a second pass
    over the images.
    """
    try:
        camera_stamps = [message_stamp_ns(first_camera.decode())]
    except DecodeError:
        camera_stamps = []
    tof_stamps: list[int] = []
    tof_log: list[int] = []
    stream = reader.messages([tof])
    try:
        for message in stream:
            zones = try_decode_tof(message, cfg)
            if zones is not None and zones.grid == layout.grid:
                tof_stamps.append(zones.stamp_ns)
                tof_log.append(message.log_time_ns)
                if cfg.sync.tolerance_s is not None:
                    break
    finally:
        stream.close()
    if not tof_stamps:
        raise InputError(f"{reader.path}: no readable ToF message on {tof}")
    base = time_base(camera_stamps, tof_stamps, tof_log, cfg.sync.tolerance_s)
    if base.use_log_time:
        log.warning(LOG_TIME_WARNING, reader.path)
    counts = {t.name: t.count for t in reader.topics()}
    return SyncPlan(base.use_log_time, base.tolerance_ns, counts.get(first_camera.topic))


def _output_layout(layout: ZoneLayout, size: str | tuple[int, int]) -> ZoneLayout:
    """Return the layout of the depth images: the working layout at the output size."""
    if size == "model":
        return layout
    if size == "native":
        region = layout.region
        width, height = max(1, round(region.width)), max(1, round(region.height))
    else:
        assert isinstance(size, tuple)
        width, height = size
    return replace(layout, width=width, height=height)


# -- the run ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Estimation:
    """The depth estimator, where it works, and what to record about it."""

    estimator: DepthEstimator
    work_layout: ZoneLayout
    """Where the estimator works: the model input, or the output for baselines."""
    out_layout: ZoneLayout
    """Where the depth images lie."""
    device: str
    precision: str
    model_path: str | None = None
    model_sha256: str | None = None
    model_record: dict[str, str] = field(default_factory=dict)
    model: str | None = None
    """One line naming the model."""


def _estimation(
    cfg: EnhanceConfig,
    layout_for: Callable[[int, int], ZoneLayout],
    announce: Callable[[str], None] | None,
) -> _Estimation:
    """Load the model (or set up the baseline) and return it with the layout it works at;
    tell `announce` which model it is."""
    if cfg.method != MODEL_METHOD:
        layout = layout_for(cfg.ingest.layout.width, cfg.ingest.layout.height)
        out_layout = _output_layout(layout, parse_output_size(cfg.output_size))
        # Baselines need no model input: they work straight at the output size.
        baseline = BaselineEstimator(cfg.method, cfg.baseline)
        return _Estimation(baseline, out_layout, out_layout, "cpu", "fp32")
    if cfg.backend == "onnxruntime":
        return _onnx_estimation(cfg, layout_for, announce)
    from selftof.device import autocast_dtype, resolve_device
    from selftof.models.bundled import DEFAULT_MODEL, read_manifest
    from selftof.models.loading import load_depth_model
    from selftof.models.onnx import is_onnx_file

    if cfg.model is not None and is_onnx_file(cfg.model):
        raise UsageError(
            f"{cfg.model} is an ONNX graph; run it with --backend onnxruntime (or give a "
            "checkpoint, a run or an export .pt to the torch backend)"
        )
    if cfg.model is None and not read_manifest().bundled:
        raise UsageError(
            "method selftof needs a trained model and none is bundled with this selftof: pass "
            "--model RUN_DIR_OR_CKPT, or use --method nearest, bilinear or guided"
        )
    device = resolve_device(cfg.device)
    model = load_depth_model(cfg.model or DEFAULT_MODEL, device)
    described = model.describe()
    if announce is not None:
        announce(described)
    if model.config.scale_recovery == "none" or not model.config.uses_tof:
        raise UsageError(
            f"{model.path}: a {model.config.name} model has no metric scale from the zones; "
            "enhance needs a SelfToF / SelfToF* model"
        )
    layout = _model_layout(model.path, model.config, model.input_size, layout_for)
    dtype = autocast_dtype(cfg.precision, device)
    channels_last = dtype is not None or device.type == "cuda"
    estimator = ModelEstimator(model, device, dtype, channels_last)
    record = _model_record(model, described, {"model_bundled": model.bundled or ""})
    precision = "fp32" if dtype is None else str(dtype).removeprefix("torch.")
    out_layout = _output_layout(layout, parse_output_size(cfg.output_size))
    return _Estimation(
        estimator,
        layout,
        out_layout,
        str(device),
        precision,
        str(model.path),
        model.sha256,
        record,
        described,
    )


def _model_record(model: Any, described: str, extra: dict[str, str]) -> dict[str, str]:
    """Return the provenance entries of a loaded model (a checkpoint's or an ONNX graph's),
    `extra` after the first."""
    height, width = model.input_size
    return {
        "model": described,
        **extra,
        "model_path": str(model.path),
        "model_sha256": model.sha256,
        "model_weights": model.weights_precision,
        "model_provenance": json.dumps(model.provenance),
        "model_step": str(model.step),
        "model_preset": model.config.name,
        "model_config": json.dumps(to_dict(model.config)),
        "model_input_size": f"{width}x{height}",
    }


def _model_layout(
    path: Path,
    config: Any,
    input_size: tuple[int, int],
    layout_for: Callable[[int, int], ZoneLayout],
) -> ZoneLayout:
    """Return the layout at a model's input size; refuse a log whose zones it was not made for."""
    height, width = input_size
    layout = layout_for(width, height)
    if layout.model_grid != tuple(config.grid):
        rows, cols = config.grid
        raise InputError(
            f"{path} expects {rows}x{cols} zones; the log's ToF gives "
            f"{layout.model_grid[0]}x{layout.model_grid[1]}"
        )
    return layout


def _onnx_estimation(
    cfg: EnhanceConfig,
    layout_for: Callable[[int, int], ZoneLayout],
    announce: Callable[[str], None] | None,
) -> _Estimation:
    """Set up an ONNX graph from `selftof export --format onnx` on onnxruntime (CPU, fp32)."""
    from selftof.inference.estimate import OnnxEstimator
    from selftof.models.onnx import is_onnx_file, read_onnx_model

    if cfg.model is None or not is_onnx_file(cfg.model):
        raise UsageError(
            "--backend onnxruntime runs an ONNX graph: pass --model MODEL.onnx (made with "
            "selftof export RUN -o MODEL.onnx --format onnx)"
        )
    if cfg.device not in ("auto", "cpu"):
        raise UsageError(f"--backend onnxruntime runs on the CPU, not --device {cfg.device}")
    if cfg.precision not in ("auto", "fp32"):
        raise UsageError(f"--backend onnxruntime runs in fp32, not --precision {cfg.precision}")
    model = read_onnx_model(cfg.model)
    described = model.describe()
    if announce is not None:
        announce(described)
    layout = _model_layout(model.path, model.config, model.input_size, layout_for)
    estimator = OnnxEstimator(model, cfg.threads)
    record = {
        **_model_record(model, described, {"model_backend": cfg.backend}),
        "model_opset": str(model.opset),
    }
    out_layout = _output_layout(layout, parse_output_size(cfg.output_size))
    return _Estimation(
        estimator,
        layout,
        out_layout,
        "cpu",
        "fp32",
        str(model.path),
        model.sha256,
        record,
        described,
    )


def _first(reader: LogReader, topic: str) -> LogMessage:
    """Return a topic's first message (its decoder is the one `open_log` uses for the topic)."""
    first = reader.first(topic)
    if first is None:
        raise InputError(f"{reader.path}: {topic} has no messages")
    return first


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


@dataclass(frozen=True)
class _Plan:
    """A log, opened and settled: topics, layouts, intrinsics, pairing, the estimator."""

    log_path: Path
    reader: LogReader
    ingest: IngestConfig
    ingest_plan: LogPlan
    """Ingest's plan of the log (detection, layout, camera intrinsics)."""
    estimation: _Estimation
    sync: SyncPlan
    camera: str
    tof: str
    decoders: dict[str, Decoder]
    """Topic -> the decoder of its messages."""

    @property
    def camera_k(self) -> Intrinsics:
        """Return the camera's intrinsics (at its own resolution)."""
        return self.ingest_plan.k_source

    @property
    def depth_k(self) -> Intrinsics:
        """Return the intrinsics of the depth images."""
        return self.estimation.out_layout.intrinsics(self.camera_k)


def _plan_log(
    log_path: Path,
    reader: LogReader,
    cfg: EnhanceConfig,
    announce: Callable[[str], None] | None = None,
) -> _Plan:
    """Choose topics and layouts as ingest does, load the estimator, settle the pairing."""
    # Ground truth plays no part; leaving it out keeps detection from asking which depth
    # image is ground truth in a log that is enhanced already.
    ingest = replace(cfg.ingest, topics=replace(cfg.ingest.topics, gt=NONE))
    plans: list[LogPlan] = []

    def layout_for(width: int, height: int) -> ZoneLayout:
        """Plan the log with ingest's code for a working size; return its layout."""
        sized = replace(ingest, layout=replace(ingest.layout, width=width, height=height))
        plans.append(plan_log(log_path, reader, sized))
        return plans[-1].layout

    estimation = _estimation(cfg, layout_for, announce)
    plan = plans[-1]
    camera, tof = plan.detection.topic("camera"), plan.detection.topic("tof")
    assert camera is not None and tof is not None
    firsts = {topic: _first(reader, topic) for topic in (camera, tof)}
    sync = _sync_plan(reader, firsts[camera], tof, plan.layout, ingest)
    decoders = {topic: first.decoder for topic, first in firsts.items()}
    return _Plan(log_path, reader, ingest, plan, estimation, sync, camera, tof, decoders)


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
    plan: _Plan,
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
        plan = _plan_log(log_path, reader, cfg, announce)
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


def _provenance(cfg: EnhanceConfig, plan: _Plan, counts: Counts) -> dict[str, str]:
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
