"""The enhancement pipeline: three threads joined by queues bounded in bytes.

- `FrameReader` (a thread): reads the log's records (`PassthroughReader`), pairs camera frames
  with ToF frames (`StreamPairer`), decodes and lays out the paired frames, and hands records
  and frames on in output order;
- `run_batches` (the caller's thread): runs the depth estimator on frames in batches and passes
  everything on, still in order;
- `RecordWriter` (a thread): writes the copied records and, per frame, the depth image at the
  output size, its CameraInfo and the point cloud.

A failing thread stops the others (`Worker`, `Stopped`); the caller re-raises its error.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from selftof.data.config import IngestConfig
from selftof.data.layout import ZoneLayout
from selftof.data.plan import try_decode_tof
from selftof.data.stream import Pair, StreamPairer, StreamSyncConfig
from selftof.data.sync import TimeBase
from selftof.inference.estimate import DepthEstimator, FrameInput
from selftof.inference.points import backproject, point_cloud_msg
from selftof.io.decode import decode_camera, message_stamp_ns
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
from selftof.io.reader import Decoder, LogMessage
from selftof.io.writer import LogWriter, camera_info_msg, image_msg
from selftof.types import Intrinsics, ProgressCallback

__all__ = [
    "END",
    "ByteQueue",
    "Counts",
    "Frame",
    "FrameReader",
    "OutputSpec",
    "RecordWriter",
    "Stopped",
    "SyncPlan",
    "Worker",
    "raise_worker_error",
    "run_batches",
]

log = logging.getLogger(__name__)

MB = 1 << 20
# How long a blocked queue operation waits before it looks whether the run was stopped.
_POLL_S = 0.1

Status = Literal["ok", "no_tof", "no_zones", "corrupt"]


@dataclass(frozen=True)
class OutputSpec:
    """What the pipeline adds to the log, and how much it may hold."""

    depth_topic: str
    info_topic: str
    cloud_topic: str | None
    """None: no point clouds."""
    points_stride: int
    points_rgb: bool
    batch_size: int
    max_backlog_bytes: float
    """Most message bytes held while frames wait for their pair or their batch."""
    stream: StreamSyncConfig


ArrangedZones = tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]
"""A ToF frame's zone depth (m) and validity, (R, C) each, in the image's zone order."""


@dataclass(frozen=True)
class SyncPlan(TimeBase):
    """How frames are paired: ingest's time base and tolerance (`selftof.data.sync.time_base`)."""

    camera_messages: int | None
    """For the progress bar; None when the log does not say."""


@dataclass
class Frame:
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
class Counts:
    """What happened to the frames and records, for the summary."""

    camera: int = 0
    enhanced: int = 0
    no_tof: int = 0
    no_zones: int = 0
    corrupt: int = 0
    messages: int = 0
    channels: int = 0


END = object()


class Stopped(Exception):
    """The run was stopped (an error or an interruption elsewhere)."""


class ByteQueue:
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
        """Add an item, waiting while the queue is full."""
        size = _size_of(item)
        with self._cond:
            while self._items and self._bytes + size > self._max_bytes:
                if self._stop.is_set():
                    raise Stopped
                self._cond.wait(_POLL_S)
            if self._stop.is_set():
                raise Stopped
            self._items.append((item, size))
            self._bytes += size
            self._cond.notify_all()

    def get(self) -> Any:
        """Take the oldest item, waiting while there is none."""
        with self._cond:
            while not self._items:
                if self._stop.is_set():
                    raise Stopped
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
    if isinstance(item, Frame):
        arrays = [item.color, item.depth_m, item.inputs.image_rgb if item.inputs else None]
        return sum(a.nbytes for a in arrays if a is not None) + _RECORD_BYTES
    return _RECORD_BYTES


class Worker(threading.Thread):
    """A thread that records its error and stops the run when it fails."""

    def __init__(self, name: str, target: Callable[[], None], stop: threading.Event) -> None:
        super().__init__(name=name, daemon=True)
        self._run = target
        self._stop_event = stop
        self.error: BaseException | None = None

    def run(self) -> None:
        """Run the target; keep its error for the caller."""
        try:
            self._run()
        except Stopped:
            pass
        except BaseException as err:  # handed to the caller's thread, which re-raises it
            self.error = err
            self._stop_event.set()


class FrameReader:
    """Read the log's records, pair and lay out the camera frames, hand on in output order."""

    def __init__(
        self,
        source: PassthroughReader,
        out: ByteQueue,
        camera: str,
        tof: str,
        decoders: dict[str, Decoder],
        sync: SyncPlan,
        spec: OutputSpec,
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
        self.spec = spec
        self.ingest = ingest
        self.layout = layout
        self.work_layout = work_layout
        self.out_layout = out_layout
        self.camera_size = camera_size
        self.pairer: StreamPairer[Frame, ArrangedZones] = StreamPairer(
            sync.tolerance_ns, spec.stream
        )
        self.backlog: deque[RawRecord | Frame] = deque()
        self.backlog_bytes = 0
        self.frames = 0
        self._cap_bytes = spec.max_backlog_bytes
        self._warned_unstamped = False

    def run(self) -> None:
        """Read the whole log; end with END."""
        for record in self.source.records():
            released: list[Pair[Frame, ArrangedZones]] = []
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
        self.out.put(END)

    def _message(self, record: RawMessage) -> LogMessage:
        """Return a record as `open_log` would give it, to decode with ingest's decoders."""
        schema = record.channel.schema.name if record.channel.schema is not None else ""
        return LogMessage(
            record.channel.topic,
            schema,
            record.log_time_ns,
            record.source_data,
            self.decoders[record.channel.topic],
        )

    def _take(self, record: RawMessage) -> list[Pair[Frame, ArrangedZones]]:
        """Feed one message to the pairer; return the pairs it makes final."""
        topic = record.channel.topic
        if topic == self.camera:
            return self._take_camera(record)
        if topic == self.tof:
            zones = try_decode_tof(self._message(record), self.ingest)
            if zones is not None and zones.grid == self.layout.grid:
                t = self.sync.time_ns(zones.stamp_ns, record.log_time_ns)
                arranged = (self.layout.arrange(zones.depth_m), self.layout.arrange(zones.valid))
                return self.pairer.add_tof(t, record.log_time_ns, arranged)
        return self.pairer.advance(record.log_time_ns)

    def _take_camera(self, record: RawMessage) -> list[Pair[Frame, ArrangedZones]]:
        """Queue a camera frame in the backlog and give it to the pairer."""
        frame = Frame(self.frames, None, record.log_time_ns)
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
        frame.time_ns = self.sync.time_ns(frame.stamp_ns, record.log_time_ns)
        if frame.time_ns == 0 and not self._warned_unstamped:
            # Ingest, reading the whole log first, would pair all of it by log time.
            log.warning(
                "camera frame at log time %d ns has no header stamp; it gets no ToF frame",
                record.log_time_ns,
            )
            self._warned_unstamped = True
        return self.pairer.add_camera(frame.time_ns, record.log_time_ns, frame)

    def _prepare(self, pair: Pair[Frame, ArrangedZones]) -> None:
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
            if self.spec.cloud_topic is not None and self.spec.points_rgb:
                same = self.work_layout is self.out_layout
                frame.color = image if same else self.out_layout.image(camera.image_rgb)

    def _drain(self) -> None:
        """Hand on the backlog up to the first frame still waiting for its pair."""
        while self.backlog:
            head = self.backlog[0]
            if isinstance(head, Frame) and not head.ready:
                return
            self.backlog.popleft()
            if isinstance(head, RawMessage):
                self.backlog_bytes -= len(head.data)
            self.out.put(head)


class RecordWriter:
    """Write the copied records and the new channels, in the order they come."""

    def __init__(
        self,
        log_writer: LogWriter,
        items: ByteQueue,
        spec: OutputSpec,
        out_layout: ZoneLayout,
        depth_k: Intrinsics,
        valid_box: tuple[int, int, int, int],
        counts: Counts,
    ) -> None:
        self.log = log_writer
        self.items = items
        self.spec = spec
        self.out_size = (out_layout.width, out_layout.height)
        self.depth_k = depth_k
        self.valid_box = valid_box
        self.counts = counts
        self._schemas: dict[RawSchema, int] = {}
        self._channels: dict[RawChannel, int] = {}

    def run(self) -> None:
        """Write items until END."""
        while True:
            item = self.items.get()
            if item is END:
                return
            if isinstance(item, Frame):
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
        """Return the output id of a schema, registering it on first sight."""
        found = self._schemas.get(schema)
        if found is None:
            found = self._schemas[schema] = self.log.register_schema(
                schema.name, schema.encoding, schema.data
            )
        return found

    def _channel(self, channel: RawChannel) -> int:
        """Return the output id of a channel, registering it on first sight."""
        found = self._channels.get(channel)
        if found is None:
            schema_id = self._schema(channel.schema) if channel.schema is not None else 0
            found = self._channels[channel] = self.log.register_channel(
                channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
            )
            self.counts.channels += 1
        return found

    def _output_depth(self, frame: Frame) -> npt.NDArray[np.float32]:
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

    def _write_frame(self, frame: Frame) -> None:
        """Write a frame's depth image, its CameraInfo and its point cloud (not for corrupt
        frames, which have no header to give them)."""
        if frame.status == "corrupt":
            return
        depth = self._output_depth(frame)
        stamp, frame_id, t = frame.stamp_ns, frame.frame_id, frame.log_time_ns
        publish = frame.publish_time_ns
        self.log.write(
            self.spec.depth_topic, image_msg(stamp, frame_id, depth, "32FC1"), t, publish
        )
        self.log.write(
            self.spec.info_topic, camera_info_msg(stamp, frame_id, self.depth_k), t, publish
        )
        if self.spec.cloud_topic is not None:
            points, rows, cols = backproject(depth, self.depth_k, self.spec.points_stride)
            colors = None
            if self.spec.points_rgb:
                colors = (
                    frame.color[rows, cols]
                    if frame.color is not None
                    else np.zeros((len(points), 3), np.uint8)
                )
            self.log.write(
                self.spec.cloud_topic, point_cloud_msg(stamp, frame_id, points, colors), t, publish
            )


def raise_worker_error(threads: list[Worker]) -> None:
    """Raise the first error a worker thread met, if any."""
    for thread in threads:
        if thread.error is not None:
            raise thread.error


def run_batches(
    estimator: DepthEstimator,
    frames_q: ByteQueue,
    writes_q: ByteQueue,
    threads: list[Worker],
    spec: OutputSpec,
    counts: Counts,
    sync: SyncPlan,
    progress: ProgressCallback | None,
) -> None:
    """Take frames in order, run the estimator in batches, pass everything on in order."""
    batch: list[Frame] = []
    held: list[Any] = []  # items behind the batch's first frame, written after it
    held_bytes = 0
    cap_bytes = spec.max_backlog_bytes

    def run_batch() -> None:
        nonlocal held_bytes
        if batch:
            depths = estimator.estimate([f.inputs for f in batch if f.inputs is not None])
            for frame, depth in zip(batch, depths, strict=True):
                frame.depth_m = depth
        frames = 0
        for item in held:
            if isinstance(item, Frame):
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
        except Stopped:
            raise_worker_error(threads)
            raise
        if item is END:
            break
        held.append(item)
        if isinstance(item, RawMessage):
            held_bytes += len(item.data)
        if isinstance(item, Frame) and item.status == "ok":
            batch.append(item)
        if len(batch) >= spec.batch_size or held_bytes > cap_bytes or not batch:
            run_batch()
    run_batch()
    writes_q.put(END)


def _count(frame: Frame, counts: Counts) -> None:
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
