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

Frames are paired with ToF frames exactly as ingest pairs them (`StreamPairer` is
`pair_nearest` in one pass; the tolerance and the time base come from a first, light pass over
the ToF and camera topics, as ingest derives them), laid out with ingest's zone layout, and
enhanced by a trained DepthNet (`method="selftof"`) or a classic baseline.

One pass, constant memory, three threads joined by bounded queues: a reader (records, pairing,
image decoding and layout), the caller's thread (the network, in batches) and a writer
(resampling, messages, compression, the file). The output is written to a temporary file and
renamed into place only when complete (`LogWriter`); an error or an interruption leaves nothing.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from selftof._version import __version__
from selftof.config import to_dict
from selftof.data.config import IngestConfig
from selftof.data.ingest import _plan, _try_tof
from selftof.data.layout import ZoneLayout
from selftof.data.stream import Pair, StreamPairer, StreamSyncConfig, sync_tolerance_ns
from selftof.errors import InputError, UsageError
from selftof.evaluation.baselines import BASELINES, BaselineConfig
from selftof.inference.estimate import (
    BaselineEstimator,
    DepthEstimator,
    FrameInput,
    ModelEstimator,
)
from selftof.inference.points import backproject, point_cloud_msg
from selftof.io.decode import decode_camera, message_stamp_ns
from selftof.io.detect import NONE, TopicChoice
from selftof.io.errors import DecodeError
from selftof.io.passthrough import (
    PassthroughReader,
    RawAttachment,
    RawChannel,
    RawMessage,
    RawMetadata,
    RawRecord,
    RawSchema,
)
from selftof.io.reader import LogMessage, LogReader, open_log
from selftof.io.writer import LogWriter, camera_info_msg, image_msg
from selftof.types import Intrinsics, ProgressCallback

__all__ = ["METHODS", "EnhanceConfig", "EnhanceSummary", "enhance_log", "parse_output_size"]

log = logging.getLogger(__name__)

METHODS: tuple[str, ...] = ("selftof", *BASELINES)
"""`selftof` (a trained model) and the classic baselines."""

_MB = 1 << 20
# How long a blocked queue operation waits before it looks whether the run was stopped.
_POLL_S = 0.1

Status = Literal["ok", "no_tof", "no_zones", "corrupt"]


@dataclass(frozen=True)
class EnhanceConfig:
    """What `enhance_log` does, besides the paths."""

    method: str = "selftof"
    """selftof (a trained DepthNet, `model`) or a baseline: nearest, bilinear, guided."""
    model: str | None = None
    """Checkpoint file or training run directory, for method selftof."""
    ingest: IngestConfig = field(default_factory=lambda: IngestConfig(topics=TopicChoice(gt=NONE)))
    """Topics, intrinsics, zone layout, ToF validity and sync tolerance, as ingest takes them.
    The layout's size is the baselines' working size; a model runs at its own input size."""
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
        if self.queue_mb <= 0 or self.max_backlog_mb <= 0:
            raise UsageError("queue_mb and max_backlog_mb must be positive")
        if not self.depth_topic:
            raise UsageError("the depth topic needs a name")
        if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", self.device):
            raise UsageError(f"unknown device {self.device!r}; choose auto, cpu, cuda or cuda:N")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise UsageError(f"unknown precision {self.precision!r}; choose auto, fp32 or bf16")
        parse_output_size(self.output_size)

    @property
    def info_topic(self) -> str:
        """Return the CameraInfo topic of the depth images."""
        return self.camera_info_topic or _sibling(self.depth_topic, "camera_info")

    @property
    def cloud_topic(self) -> str:
        """Return the point cloud topic."""
        return self.points_topic or _sibling(self.depth_topic, "points")


def _sibling(topic: str, name: str) -> str:
    """Return the topic `name` in the namespace of `topic` (/selftof/depth -> /selftof/name)."""
    head, _, _ = topic.rpartition("/")
    return f"{head}/{name}" if head or topic.startswith("/") else name


def parse_output_size(text: str) -> str | tuple[int, int]:
    """Return "model", "native" or (width, height) from an output-size setting."""
    if text in ("model", "native"):
        return text
    parts = text.lower().split("x")
    try:
        width, height = (int(p) for p in parts)
    except ValueError:
        raise UsageError(f"output size must be model, native or WxH, got {text!r}") from None
    if width < 1 or height < 1:
        raise UsageError(f"output size must be positive, got {text!r}")
    return width, height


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

    @property
    def frames_per_s(self) -> float:
        """Return camera frames handled per second, end to end."""
        return self.camera_frames / self.seconds if self.seconds > 0 else 0.0

    def to_text(self) -> str:
        """Return a few readable lines: what was enhanced, skipped, copied, and how fast."""
        model = (
            f" ({self.model_path}, sha256 {self.model_sha256[:12]})" if self.model_sha256 else ""
        )
        width, height = self.depth_size
        lines = [
            f"wrote {self.output} ({self.output_bytes / _MB:.1f} MiB): {self.enhanced} of "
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


@dataclass(frozen=True)
class _SyncPlan:
    """How frames are paired: ingest's time base and tolerance."""

    use_log_time: bool
    tolerance_ns: int
    camera_messages: int | None
    """For the progress bar; None when the log does not say."""


def _sync_plan(
    reader: LogReader, camera: str, tof: str, layout: ZoneLayout, cfg: IngestConfig
) -> _SyncPlan:
    """Settle the pairing as ingest does, from a pass over the ToF topic.

    Ingest pairs by log time when any camera or ToF stamp is 0, and takes half the median ToF
    period as the tolerance unless one is given (selftof/data/ingest.py). The ToF stamps are
    read first (all of them, unless the tolerance is given: then the first); camera stamps are
    judged by the first frame, as reading them all would cost a second pass over the images.
    """
    first_camera = reader.first(camera)
    if first_camera is None:
        raise InputError(f"{reader.path}: the camera topic {camera} has no messages")
    try:
        camera_unstamped = message_stamp_ns(first_camera.decode()) == 0
    except DecodeError:
        camera_unstamped = False
    tof_stamps: list[int] = []
    tof_log: list[int] = []
    stream = reader.messages([tof])
    try:
        for message in stream:
            zones = _try_tof(message, cfg)
            if zones is not None and zones.grid == layout.grid:
                tof_stamps.append(zones.stamp_ns)
                tof_log.append(message.log_time_ns)
                if cfg.sync.tolerance_s is not None:
                    break
    finally:
        stream.close()
    if not tof_stamps:
        raise InputError(f"{reader.path}: no readable ToF message on {tof}")
    use_log_time = camera_unstamped or 0 in tof_stamps
    if use_log_time:
        log.warning("%s: messages without header stamps; pairing by log time", reader.path)
    stamps = np.asarray(tof_log if use_log_time else tof_stamps, np.int64)
    counts = {t.name: t.count for t in reader.topics()}
    return _SyncPlan(
        use_log_time, sync_tolerance_ns(stamps, cfg.sync.tolerance_s), counts.get(camera)
    )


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


def _check_paths(log_path: Path, out: Path, force: bool) -> None:
    """Refuse to write over the input, inside an input folder, or over a file without force."""
    source, target = log_path.resolve(), out.resolve()
    if source == target or source in target.parents:
        raise UsageError(f"output {out} would overwrite or go inside the input {log_path}")
    if out.exists() and not force:
        raise UsageError(f"{out} already exists; pass --force to replace it")
    if out.is_dir():
        raise UsageError(f"{out} is a folder; name an .mcap file")


# -- the frames --------------------------------------------------------------------------------


@dataclass
class _Frame:
    """One camera frame on its way through the pipeline."""

    index: int
    message: LogMessage | None
    time_ns: int
    """The stamp pairing uses (header stamp, or log time)."""
    stamp_ns: int = 0
    frame_id: str = ""
    log_time_ns: int = 0
    publish_time_ns: int = 0
    status: Status = "corrupt"
    inputs: FrameInput | None = None
    color: npt.NDArray[np.uint8] | None = None
    """(H, W, 3) RGB at the output size, for point colours."""
    depth_m: npt.NDArray[np.float32] | None = None
    """(h, w) depth at the estimator's size, set by the network."""
    ready: bool = False


@dataclass
class _Counts:
    camera: int = 0
    enhanced: int = 0
    no_tof: int = 0
    no_zones: int = 0
    corrupt: int = 0
    messages: int = 0
    channels: int = 0


_END = object()


class _Stopped(Exception):
    """The run was stopped (an error or an interruption elsewhere)."""


class _Queue:
    """A queue bounded in bytes whose blocking calls give up when the run is stopped.

    It always takes one item, however large, so that no item can block the run for good.
    """

    def __init__(self, max_bytes: float, stop: threading.Event) -> None:
        self._items: deque[tuple[Any, int]] = deque()
        self._bytes = 0
        self._max_bytes = max_bytes
        self._stop = stop
        self._cond = threading.Condition()

    def put(self, item: Any) -> None:
        size = _size_of(item)
        with self._cond:
            while self._items and self._bytes + size > self._max_bytes:
                if self._stop.is_set():
                    raise _Stopped
                self._cond.wait(_POLL_S)
            if self._stop.is_set():
                raise _Stopped
            self._items.append((item, size))
            self._bytes += size
            self._cond.notify_all()

    def get(self) -> Any:
        with self._cond:
            while not self._items:
                if self._stop.is_set():
                    raise _Stopped
                self._cond.wait(_POLL_S)
            item, size = self._items.popleft()
            self._bytes -= size
            self._cond.notify_all()
            return item


# What a record without a payload counts for in a queue's byte bound.
_RECORD_BYTES = 256


def _size_of(item: Any) -> int:
    """Return about how many bytes an item holds."""
    if isinstance(item, RawMessage | RawAttachment | RawSchema):
        return len(item.data) + _RECORD_BYTES
    if isinstance(item, _Frame):
        arrays = [item.color, item.depth_m, item.inputs.image_rgb if item.inputs else None]
        return sum(a.nbytes for a in arrays if a is not None) + _RECORD_BYTES
    return _RECORD_BYTES


class _Worker(threading.Thread):
    """A thread that records its error and stops the run when it fails."""

    def __init__(self, name: str, target: Callable[[], None], stop: threading.Event) -> None:
        super().__init__(name=name, daemon=True)
        self._run = target
        self._stop_event = stop
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._run()
        except _Stopped:
            pass
        except BaseException as err:  # handed to the caller's thread, which re-raises it
            self.error = err
            self._stop_event.set()


class _Reader:
    """Read the log's records, pair and lay out the camera frames, hand on in output order."""

    def __init__(
        self,
        source: PassthroughReader,
        out: _Queue,
        camera: str,
        tof: str,
        decoders: dict[str, Any],
        sync: _SyncPlan,
        cfg: EnhanceConfig,
        ingest: IngestConfig,
        layout: ZoneLayout,
        work_layout: ZoneLayout,
        out_layout: ZoneLayout,
        camera_size: tuple[int, int],
    ) -> None:
        self.source = source
        self.out = out
        self.camera, self.tof = camera, tof
        self.decoders = decoders
        self.sync = sync
        self.cfg = cfg
        self.ingest = ingest
        self.layout = layout
        self.work_layout = work_layout
        self.out_layout = out_layout
        self.camera_size = camera_size
        self.pairer: StreamPairer[_Frame, tuple[Any, Any]] = StreamPairer(
            sync.tolerance_ns, cfg.stream
        )
        self.backlog: deque[RawRecord | _Frame] = deque()
        self.backlog_bytes = 0
        self.frames = 0
        self._cap_bytes = cfg.max_backlog_mb * _MB
        self._warned_unstamped = False

    def run(self) -> None:
        for record in self.source.records():
            released: list[Pair[_Frame, tuple[Any, Any]]] = []
            self.backlog.append(record)
            if isinstance(record, RawMessage):
                self.backlog_bytes += len(record.data)
                released = self._take(record)
            for pair in released:
                self._prepare(pair)
            while self.backlog_bytes > self._cap_bytes and self.pairer.pending:
                for pair in self.pairer.release_oldest():
                    self._prepare(pair)
            self._drain()
        for pair in self.pairer.flush():
            self._prepare(pair)
        self._drain()
        self.out.put(_END)

    def _message(self, record: RawMessage) -> LogMessage:
        schema = record.channel.schema.name if record.channel.schema is not None else ""
        return LogMessage(
            record.channel.topic,
            schema,
            record.log_time_ns,
            record.source_data,
            self.decoders[record.channel.topic],
        )

    def _take(self, record: RawMessage) -> list[Pair[_Frame, tuple[Any, Any]]]:
        """Feed one message to the pairer; return the pairs it makes final."""
        topic = record.channel.topic
        if topic == self.camera:
            return self._take_camera(record)
        if topic == self.tof:
            zones = _try_tof(self._message(record), self.ingest)
            if zones is not None and zones.grid == self.layout.grid:
                t = record.log_time_ns if self.sync.use_log_time else zones.stamp_ns
                arranged = (self.layout.arrange(zones.depth_m), self.layout.arrange(zones.valid))
                return self.pairer.add_tof(t, record.log_time_ns, arranged)
        return self.pairer.advance(record.log_time_ns)

    def _take_camera(self, record: RawMessage) -> list[Pair[_Frame, tuple[Any, Any]]]:
        frame = _Frame(self.frames, None, record.log_time_ns)
        frame.log_time_ns, frame.publish_time_ns = record.log_time_ns, record.publish_time_ns
        self.frames += 1
        self.backlog.append(frame)
        message = self._message(record)
        try:
            decoded = message.decode()
        except DecodeError as err:
            log.debug("skipping a camera frame: %s", err)
            frame.ready = True
            return self.pairer.advance(record.log_time_ns)
        # Decode once: the frame's image is read from this same object later.
        frame.message = LogMessage(
            message.topic, message.schema, message.log_time_ns, message.raw, lambda _: decoded
        )
        frame.stamp_ns = message_stamp_ns(decoded)
        frame.time_ns = record.log_time_ns if self.sync.use_log_time else frame.stamp_ns
        if frame.time_ns == 0 and not self._warned_unstamped:
            # Ingest, reading the whole log first, would pair all of it by log time.
            log.warning(
                "camera frame at log time %d ns has no header stamp; it gets no ToF frame",
                record.log_time_ns,
            )
            self._warned_unstamped = True
        return self.pairer.add_camera(frame.time_ns, record.log_time_ns, frame)

    def _prepare(self, pair: Pair[_Frame, tuple[Any, Any]]) -> None:
        """Decode and lay out a paired frame's image and zones."""
        frame = pair.camera
        frame.ready = True
        message, frame.message = frame.message, None  # its bytes are not needed after this
        assert message is not None
        try:
            camera = decode_camera(message)
        except DecodeError as err:
            log.debug("skipping a camera frame: %s", err)
            return
        frame.frame_id = camera.frame_id
        height, width = camera.image_rgb.shape[:2]
        if (width, height) != self.camera_size:
            log.debug("skipping a %dx%d frame of a %dx%d camera", width, height, *self.camera_size)
            return
        if pair.tof is None:
            frame.status = "no_tof"
        elif not pair.tof[1].any():
            frame.status = "no_zones"
        else:
            frame.status = "ok"
            image = self.work_layout.image(camera.image_rgb)
            frame.inputs = FrameInput(image, pair.tof[0], pair.tof[1])
            if self.cfg.points and self.cfg.points_rgb:
                same = self.work_layout is self.out_layout
                frame.color = image if same else self.out_layout.image(camera.image_rgb)

    def _drain(self) -> None:
        """Hand on the backlog up to the first frame still waiting for its pair."""
        while self.backlog:
            head = self.backlog[0]
            if isinstance(head, _Frame) and not head.ready:
                return
            self.backlog.popleft()
            if isinstance(head, RawMessage):
                self.backlog_bytes -= len(head.data)
            self.out.put(head)


class _Writer:
    """Write the copied records and the new channels, in the order they come."""

    def __init__(
        self,
        log_writer: LogWriter,
        items: _Queue,
        cfg: EnhanceConfig,
        work_size: tuple[int, int],
        out_layout: ZoneLayout,
        depth_k: Intrinsics,
        valid_box: tuple[int, int, int, int],
        counts: _Counts,
    ) -> None:
        self.log = log_writer
        self.items = items
        self.cfg = cfg
        self.work_size = work_size
        self.out_size = (out_layout.width, out_layout.height)
        self.depth_k = depth_k
        self.valid_box = valid_box
        self.counts = counts
        self._schemas: dict[RawSchema, int] = {}
        self._channels: dict[RawChannel, int] = {}

    def run(self) -> None:
        while True:
            item = self.items.get()
            if item is _END:
                return
            if isinstance(item, _Frame):
                self._write_frame(item)
            elif isinstance(item, RawMessage):
                channel = self._channel(item.channel)
                self.log.write_raw(
                    channel, item.data, item.log_time_ns, item.publish_time_ns, item.sequence
                )
                self.counts.messages += 1
            elif isinstance(item, RawChannel):
                self._channel(item)
            elif isinstance(item, RawSchema):
                self._schema(item)
            elif isinstance(item, RawMetadata):
                self.log.add_metadata(item.name, dict(item.data))
            elif isinstance(item, RawAttachment):
                self.log.add_attachment(
                    item.name, item.media_type, item.data, item.log_time_ns, item.create_time_ns
                )

    def _schema(self, schema: RawSchema) -> int:
        found = self._schemas.get(schema)
        if found is None:
            found = self._schemas[schema] = self.log.register_schema(
                schema.name, schema.encoding, schema.data
            )
        return found

    def _channel(self, channel: RawChannel) -> int:
        found = self._channels.get(channel)
        if found is None:
            schema_id = self._schema(channel.schema) if channel.schema is not None else 0
            found = self._channels[channel] = self.log.register_channel(
                channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
            )
            self.counts.channels += 1
        return found

    def _output_depth(self, frame: _Frame) -> npt.NDArray[np.float32]:
        """Return the frame's depth at the output size, NaN outside the camera image."""
        import cv2

        width, height = self.out_size
        if frame.depth_m is None:
            return np.full((height, width), np.nan, np.float32)
        depth = frame.depth_m
        if (depth.shape[1], depth.shape[0]) != (width, height):
            shrink = width < depth.shape[1] or height < depth.shape[0]
            interpolation = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
            depth = np.asarray(cv2.resize(depth, (width, height), interpolation=interpolation))
        out = np.full((height, width), np.nan, np.float32)
        x0, y0, x1, y1 = self.valid_box
        out[y0:y1, x0:x1] = depth[y0:y1, x0:x1]
        return out

    def _write_frame(self, frame: _Frame) -> None:
        if frame.status == "corrupt":
            return
        depth = self._output_depth(frame)
        stamp, frame_id, t = frame.stamp_ns, frame.frame_id, frame.log_time_ns
        publish = frame.publish_time_ns
        self.log.write(self.cfg.depth_topic, image_msg(stamp, frame_id, depth, "32FC1"), t, publish)
        self.log.write(
            self.cfg.info_topic, camera_info_msg(stamp, frame_id, self.depth_k), t, publish
        )
        if self.cfg.points:
            points, rows, cols = backproject(depth, self.depth_k, self.cfg.points_stride)
            colors = None
            if self.cfg.points_rgb:
                colors = (
                    frame.color[rows, cols]
                    if frame.color is not None
                    else np.zeros((len(points), 3), np.uint8)
                )
            self.log.write(
                self.cfg.cloud_topic, point_cloud_msg(stamp, frame_id, points, colors), t, publish
            )


# -- the run ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Estimation:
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


def _estimation(cfg: EnhanceConfig, layout_for: Callable[[int, int], ZoneLayout]) -> _Estimation:
    """Load the model (or set up the baseline) and return it with the layout it works at."""
    if cfg.method != "selftof":
        layout = layout_for(cfg.ingest.layout.width, cfg.ingest.layout.height)
        out_layout = _output_layout(layout, parse_output_size(cfg.output_size))
        # Baselines need no model input: they work straight at the output size.
        baseline = BaselineEstimator(cfg.method, cfg.baseline)
        return _Estimation(baseline, out_layout, out_layout, "cpu", "fp32")
    if cfg.model is None:
        raise UsageError(
            "method selftof needs a trained model and none is bundled yet: pass "
            "--model RUN_DIR_OR_CKPT, or use --method nearest, bilinear or guided"
        )
    from selftof.inference.device import autocast_dtype, resolve_device
    from selftof.models.loading import load_depth_model

    device = resolve_device(cfg.device)
    model = load_depth_model(cfg.model, device)
    if model.config.scale_recovery == "none" or not model.config.uses_tof:
        raise UsageError(
            f"{model.path}: a {model.config.name} model has no metric scale from the zones; "
            "enhance needs a SelfToF / SelfToF* model"
        )
    height, width = model.input_size
    layout = layout_for(width, height)
    if layout.model_grid != tuple(model.config.grid):
        rows, cols = model.config.grid
        raise InputError(
            f"{model.path} expects {rows}x{cols} zones; the log's ToF gives "
            f"{layout.model_grid[0]}x{layout.model_grid[1]}"
        )
    dtype = autocast_dtype(cfg.precision, device)
    channels_last = dtype is not None or device.type == "cuda"
    estimator = ModelEstimator(model, device, dtype, channels_last)
    record = {
        "model_path": str(model.path),
        "model_sha256": model.sha256,
        "model_step": str(model.step),
        "model_preset": model.config.name,
        "model_config": json.dumps(to_dict(model.config)),
        "model_input_size": f"{width}x{height}",
    }
    precision = "fp32" if dtype is None else str(dtype).removeprefix("torch.")
    out_layout = _output_layout(layout, parse_output_size(cfg.output_size))
    return _Estimation(
        estimator, layout, out_layout, str(device), precision, str(model.path), model.sha256, record
    )


def _first_decoder(reader: LogReader, topic: str) -> Any:
    first = reader.first(topic)
    if first is None:
        raise InputError(f"{reader.path}: {topic} has no messages")
    return first.decoder


def enhance_log(
    log_path: str | Path,
    out_path: str | Path,
    cfg: EnhanceConfig | None = None,
    progress: ProgressCallback | None = None,
    force: bool = False,
) -> EnhanceSummary:
    """Write `out_path`: the log at `log_path` with dense metric depth added (see the module).

    Never writes over the input; refuses an existing output unless `force`; writes atomically.
    `progress(done, total)` counts camera frames.
    """
    start = time.monotonic()
    cfg = cfg or EnhanceConfig()
    log_path, out = Path(log_path), Path(out_path)
    _check_paths(log_path, out, force)
    # Ground truth plays no part; leaving it out keeps detection from asking which depth
    # image is ground truth in a log that is enhanced already.
    ingest = replace(cfg.ingest, topics=replace(cfg.ingest.topics, gt=NONE))
    new_topics = [cfg.depth_topic, cfg.info_topic] + ([cfg.cloud_topic] if cfg.points else [])
    if len(set(new_topics)) != len(new_topics):
        raise UsageError(f"the depth, camera info and points topics must differ: {new_topics}")

    with open_log(log_path) as reader:
        existing = {t.name for t in reader.topics()} & set(new_topics)
        if existing:
            raise UsageError(
                f"{log_path} already has {', '.join(sorted(existing))}; choose other topics "
                "with --depth-topic (an enhanced log can be enhanced again under new names)"
            )
        plans: dict[tuple[int, int], Any] = {}

        def layout_for(width: int, height: int) -> ZoneLayout:
            """Plan the log (ingest's code) for a working size; return its layout."""
            sized = replace(ingest, layout=replace(ingest.layout, width=width, height=height))
            plans[(width, height)] = plan = _plan(log_path, reader, sized)
            layout: ZoneLayout = plan.layout
            return layout

        estimation = _estimation(cfg, layout_for)
        (plan,) = plans.values()
        camera, tof = plan.detection.topic("camera"), plan.detection.topic("tof")
        assert camera is not None and tof is not None
        layout: ZoneLayout = plan.layout
        work_layout, out_layout = estimation.work_layout, estimation.out_layout
        k_source: Intrinsics = plan.k_source
        depth_k = out_layout.intrinsics(k_source)
        sync = _sync_plan(reader, camera, tof, layout, ingest)
        decoders = {t: _first_decoder(reader, t) for t in (camera, tof)}

        counts = _Counts()
        stop = threading.Event()
        frames_q = _Queue(cfg.queue_mb * _MB, stop)
        writes_q = _Queue(cfg.queue_mb * _MB, stop)
        with (
            PassthroughReader(log_path) as source,
            LogWriter(out, "mcap", overwrite=force, compression=cfg.compression) as writer,
        ):
            reading = _Reader(
                source,
                frames_q,
                camera,
                tof,
                decoders,
                sync,
                cfg,
                ingest,
                layout,
                work_layout,
                out_layout,
                (k_source.width, k_source.height),
            )
            writing = _Writer(
                writer,
                writes_q,
                cfg,
                (work_layout.width, work_layout.height),
                out_layout,
                depth_k,
                out_layout.valid_box(k_source.width, k_source.height),
                counts,
            )
            threads = [
                _Worker("selftof-enhance-read", reading.run, stop),
                _Worker("selftof-enhance-write", writing.run, stop),
            ]
            for thread in threads:
                thread.start()
            try:
                _run_estimator(
                    estimation.estimator, frames_q, writes_q, threads, cfg, counts, sync, progress
                )
                for thread in threads:
                    thread.join()
                _raise_worker_error(threads)
            except BaseException:
                stop.set()
                for thread in threads:
                    thread.join()
                _raise_worker_error(threads)
                raise
            salvage = "; ".join(s.describe() for s in source.salvaged) or None
            if salvage:
                log.warning("%s", salvage)
            writer.add_metadata(
                "selftof.enhance",
                _provenance(cfg, estimation, plan, camera, tof, out_layout, depth_k, counts),
            )
            byte_exact = source.byte_exact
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
        depth_size=(out_layout.width, out_layout.height),
        depth_intrinsics=depth_k,
        topics=tuple(new_topics),
        output_bytes=out.stat().st_size,
        seconds=time.monotonic() - start,
        device=estimation.device,
        precision=estimation.precision,
        salvage=salvage,
    )


def _raise_worker_error(threads: list[_Worker]) -> None:
    for thread in threads:
        if thread.error is not None:
            raise thread.error


def _run_estimator(
    estimator: DepthEstimator,
    frames_q: _Queue,
    writes_q: _Queue,
    threads: list[_Worker],
    cfg: EnhanceConfig,
    counts: _Counts,
    sync: _SyncPlan,
    progress: ProgressCallback | None,
) -> None:
    """Take frames in order, run the estimator in batches, pass everything on in order."""
    batch: list[_Frame] = []
    held: list[Any] = []  # items behind the batch's first frame, written after it
    held_bytes = 0
    cap_bytes = cfg.max_backlog_mb * _MB

    def run_batch() -> None:
        nonlocal held_bytes
        if batch:
            depths = estimator.estimate([f.inputs for f in batch if f.inputs is not None])
            for frame, depth in zip(batch, depths, strict=True):
                frame.depth_m = depth
        frames = 0
        for item in held:
            if isinstance(item, _Frame):
                _count(item, counts)
                frames += 1
            writes_q.put(item)
        batch.clear()
        held.clear()
        held_bytes = 0
        if frames and progress is not None:
            progress(counts.camera, sync.camera_messages)

    while True:
        try:
            item = frames_q.get()
        except _Stopped:
            _raise_worker_error(threads)
            raise
        if item is _END:
            break
        held.append(item)
        if isinstance(item, RawMessage):
            held_bytes += len(item.data)
        if isinstance(item, _Frame) and item.status == "ok":
            batch.append(item)
        if len(batch) >= cfg.batch_size or held_bytes > cap_bytes or not batch:
            run_batch()
    run_batch()
    writes_q.put(_END)


def _count(frame: _Frame, counts: _Counts) -> None:
    counts.camera += 1
    if frame.status == "ok":
        if frame.depth_m is not None and bool(np.isfinite(frame.depth_m).any()):
            counts.enhanced += 1
        else:
            counts.no_zones += 1
    elif frame.status == "no_tof":
        counts.no_tof += 1
    elif frame.status == "no_zones":
        counts.no_zones += 1
    else:
        counts.corrupt += 1


def _provenance(
    cfg: EnhanceConfig,
    estimation: _Estimation,
    plan: Any,
    camera: str,
    tof: str,
    out_layout: ZoneLayout,
    depth_k: Intrinsics,
    counts: _Counts,
) -> dict[str, str]:
    """Return the `selftof.enhance` metadata record: what made the new channels, and how."""
    region = out_layout.region
    record = {
        "selftof_version": __version__,
        "method": cfg.method,
        "depth_topic": cfg.depth_topic,
        "camera_info_topic": cfg.info_topic,
        "points_topic": cfg.cloud_topic if cfg.points else "",
        "camera_topic": camera,
        "tof_topic": tof,
        "depth_size": f"{out_layout.width}x{out_layout.height}",
        "depth_intrinsics": json.dumps([depth_k.fx, depth_k.fy, depth_k.cx, depth_k.cy]),
        "zone_region_px": json.dumps([region.x0, region.y0, region.width, region.height]),
        "tof_fov_deg": json.dumps(plan.tof_fov_deg),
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
