"""Stream a log into a Rerun recording: camera, intrinsics, ToF zones, ground truth, enhanced depth.

`view_log` reads the log once, in log-time order, and logs each message as it comes (memory stays
bounded: only the last few camera frames are held, to pair them with depth images of the same
stamp). It logs on two timelines, the log's own time (`log_time`) and the camera frame index
(`frame`). Topics:

- camera, camera info, ToF (and a ToF image's camera info), ground-truth depth: found as `ingest`
  finds them (`selftof.io.detect`), or named by the user;
- the ground-truth pose: `/ground_truth/pose` (geometry_msgs/PoseStamped, `world_T_cam`), else the
  log's only PoseStamped topic;
- enhanced depth: `/selftof/depth` (32FC1 metres) with `/selftof/camera_info`, which
  `selftof enhance` adds to a copy of the log.

(`selftof.viz.topics.find_view_topics` chooses them.)

The recording goes to an `.rrd` file (written atomically: a hidden temporary file beside it,
renamed when complete; the output rule of `selftof.io.outputs`, `RECORDING_OUTPUT`), to a
spawned native viewer, or to a gRPC server with the web viewer.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import shutil
import sys
import uuid
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal
from urllib.parse import quote

import numpy as np
import numpy.typing as npt
import rerun as rr

from selftof.data.layout import ZoneLayout, make_layout
from selftof.errors import InputError, UsageError
from selftof.io.decode import (
    COMPRESSED_SCHEMAS,
    canonical_schema,
    decode_camera,
    decode_depth,
    decode_intrinsics,
    decode_pose,
    decode_tof,
    message_stamp_ns,
    tof_fov_from_intrinsics,
)
from selftof.io.detect import TopicChoice
from selftof.io.errors import DecodeError
from selftof.io.outputs import OutputKind, check_output, staged_output
from selftof.io.reader import LogMessage, LogReader, open_log
from selftof.types import Intrinsics, ProgressCallback, ToFFrame
from selftof.viz.config import ViewConfig
from selftof.viz.depth import resample_depth
from selftof.viz.errors import NoDisplayError
from selftof.viz.rerun_log import (
    blueprint,
    log_abs_rel,
    log_camera_pose,
    log_encoded_image,
    log_enhanced_depth,
    log_ground_truth,
    log_image,
    log_pinhole,
    log_tof,
    log_world_axes,
    set_time,
)
from selftof.viz.topics import ENHANCED_DEPTH_TOPIC, GT_POSE_TOPIC, ViewTopics, find_view_topics

__all__ = [
    "ENHANCED_DEPTH_TOPIC",
    "GT_POSE_TOPIC",
    "RECORDING_OUTPUT",
    "ViewOutput",
    "ViewResult",
    "ViewTopics",
    "find_view_topics",
    "view_log",
]

log = logging.getLogger(__name__)

APPLICATION_ID = "selftof"
_NS_PER_S = 1_000_000_000
_JPEG_MAGIC = b"\xff\xd8"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# `rr.serve_web_viewer`'s port when given none.
_RERUN_WEB_PORT = 9090
_MAX_PORT = 65535
_MAX_TIME_S = 1e7
"""The latest --start / --end taken (115 days into a log), so nanosecond counts stay integers."""
_FLUSH_EVERY_FRAMES = 10
"""Camera frames logged between two waits for the recording's sink (see `_stream`)."""
_SAVE_FLUSH_TICK_S = 3600.0
"""The batcher's time-based flush of a saved recording: in effect never (see `_open_recording`)."""
# The first bytes of a Rerun recording (`.rrd`): how `--force` recognises one it may replace.
_RRD_MAGIC = b"RRF"

ViewMode = Literal["save", "spawn", "serve"]


@dataclass(frozen=True)
class ViewOutput:
    """Where the recording goes: an `.rrd` file, a spawned viewer, or a served web viewer."""

    mode: ViewMode = "save"
    path: Path | None = None
    """The `.rrd` file, for mode "save"."""
    overwrite: bool = False
    """Replace an existing `.rrd` file."""
    grpc_port: int | None = None
    """Port of the gRPC server (mode "serve"; None: Rerun's default, 9876)."""
    web_port: int | None = None
    """Port of the web viewer (mode "serve"; None: Rerun's default, 9090)."""


@dataclass
class ViewResult:
    """What was logged, and where."""

    topics: ViewTopics
    camera_frames: int = 0
    tof_frames: int = 0
    depth_frames: int = 0
    gt_frames: int = 0
    poses: int = 0
    undecodable: int = 0
    """Messages skipped because they could not be decoded."""
    abs_rel_means: list[float] = field(default_factory=list)
    """Per-frame mean abs-rel of the enhanced depth against ground truth."""
    output: Path | None = None
    url: str | None = None
    """The web viewer's address (mode "serve")."""
    recording: rr.RecordingStream | None = field(default=None, repr=False)
    """The live `rr.RecordingStream` (a served recording lives as long as it)."""

    @property
    def mean_abs_rel(self) -> float | None:
        """Return the mean over frames of the per-frame abs-rel, None without any."""
        return float(np.mean(self.abs_rel_means)) if self.abs_rel_means else None

    def close(self) -> None:
        """Stop serving or streaming the recording."""
        if self.recording is not None:
            self.recording.disconnect()
            self.recording = None


def _encoded_image(message: LogMessage) -> tuple[bytes, str] | None:
    """Return the bytes and media type of a JPEG or PNG camera message, None for others."""
    if canonical_schema(message.schema) not in COMPRESSED_SCHEMAS:
        return None
    data = message.decode().data
    if not isinstance(data, bytes | bytearray | memoryview | np.ndarray):
        return None  # e.g. Foxglove JSON's base64 text: decoded to RGB instead
    raw = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    if raw.startswith(_JPEG_MAGIC):
        return raw, "image/jpeg"
    if raw.startswith(_PNG_MAGIC):
        return raw, "image/png"
    return None


def _viewer_executable() -> str:
    """Return the `rerun` viewer that ships with the SDK (beside this Python), else on PATH."""
    beside = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if beside.is_file():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise InputError("the Rerun viewer (`rerun`) is not installed; use --save OUT.rrd")
    return found


def _check_display() -> None:
    """Raise NoDisplayError where a native viewer window cannot open (Linux without X/Wayland)."""
    if not sys.platform.startswith("linux"):
        return
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return
    raise NoDisplayError(
        "no display to open the Rerun viewer on (DISPLAY and WAYLAND_DISPLAY are unset); "
        "use --save OUT.rrd to write a recording, or --serve to view it in a browser"
    )


def _is_recording(path: Path) -> str | None:
    """Return None for a Rerun recording (its file magic), else why it is not one."""
    try:
        with path.open("rb") as f:
            head = f.read(len(_RRD_MAGIC))
    except OSError as err:
        return f"cannot be read ({err.strerror or err})"
    return None if head == _RRD_MAGIC else "is not a Rerun recording"


RECORDING_OUTPUT = OutputKind(
    "a Rerun recording", "selftof view", folder=False, recognise=_is_recording, suffix=".rrd"
)
"""What `view_log` saves, for `selftof.io.outputs`: `--force` replaces only a recording."""


def _save_path(output: ViewOutput) -> Path:
    """Return the `.rrd` path of a save."""
    if output.path is None:
        raise UsageError("saving a recording needs an output path")
    return Path(output.path)


@dataclass
class _Frame:
    """A kept camera frame, held to pair it with depth images of its stamp."""

    index: int
    image_rgb: npt.NDArray[np.uint8]
    enhanced_m: npt.NDArray[np.float32] | None = None
    enhanced_K: Intrinsics | None = None
    gt_depth_m: npt.NDArray[np.float32] | None = None


class _Logger:
    """The state of one pass over a log: intrinsics, layout, and recent frames by stamp."""

    def __init__(
        self, rec: rr.RecordingStream, topics: ViewTopics, cfg: ViewConfig, stride: int
    ) -> None:
        self.rec = rec
        self.topics = topics
        self.cfg = cfg
        self.stride = stride
        self.result = ViewResult(topics)
        self.camera_K: Intrinsics | None = None
        self.logged_K: Intrinsics | None = None
        self.depth_K: Intrinsics | None = None
        self.tof_fov_deg: tuple[float, float] | None = None
        self.layout: ZoneLayout | None = None
        self.layout_key: tuple[Any, ...] | None = None
        self.camera_seen = 0
        self.frame = 0
        self.kept: OrderedDict[int, _Frame] = OrderedDict()
        self.skipped: OrderedDict[int, None] = OrderedDict()
        self.pending: OrderedDict[tuple[int, str], tuple[LogMessage, int, Any]] = OrderedDict()
        self.warned: set[str] = set()

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self.warned:
            self.warned.add(key)
            log.warning(text)

    def _remember(self, table: OrderedDict[Any, Any], key: Any, value: Any) -> None:
        """Insert into a table of recent entries, dropping the oldest past the window."""
        table[key] = value
        while len(table) > self.cfg.match_window:
            table.popitem(last=False)

    def _time(self, message: LogMessage, frame: int | None = None) -> None:
        set_time(self.rec, message.log_time_ns, self.frame if frame is None else frame)

    # -- messages that are always decoded (small) ----------------------------------------------

    def intrinsics(self, message: LogMessage) -> None:
        """Keep the latest camera, enhanced-depth or ToF intrinsics."""
        k = decode_intrinsics(message)
        if message.topic == self.topics.camera_info:
            if self.cfg.intrinsics is None:
                self.camera_K = k
        elif message.topic == self.topics.depth_info:
            self.depth_K = k
        elif message.topic == self.topics.tof_info:
            self.tof_fov_deg = tof_fov_from_intrinsics(k)

    # -- messages in the time range ------------------------------------------------------------

    def camera(self, message: LogMessage) -> None:
        """Log a kept camera frame (every `stride`-th), remember the stamps of skipped ones."""
        index = self.camera_seen
        self.camera_seen += 1
        if index % self.stride:
            stamp = message_stamp_ns(message.decode())
            self._remember(self.skipped, stamp, None)
            for key in [k for k in self.pending if k[0] == stamp]:
                del self.pending[key]
            return
        frame = decode_camera(message)
        if self.cfg.intrinsics is not None:
            fx, fy, cx, cy = self.cfg.intrinsics
            height, width = frame.image_rgb.shape[:2]
            self.camera_K = Intrinsics(fx, fy, cx, cy, width, height)
        self.frame = index
        self._time(message)
        if self.camera_K is not None and self.camera_K != self.logged_K:
            if (self.camera_K.width, self.camera_K.height) != frame.image_rgb.shape[1::-1]:
                self._warn_once(
                    "info-size",
                    f"{self.topics.camera_info} is {self.camera_K.width}x{self.camera_K.height}"
                    f" but {self.topics.camera} images are {frame.image_rgb.shape[1]}x"
                    f"{frame.image_rgb.shape[0]}; the 3D view and zones may be misplaced",
                )
            log_pinhole(self.rec, self.camera_K)
            self.logged_K = self.camera_K
        encoded = _encoded_image(message)
        if encoded is not None:
            # A compressed image is logged as it is: a tenth of the size, the same pixels.
            log_encoded_image(self.rec, *encoded)
        else:
            log_image(self.rec, frame.image_rgb, self.cfg)
        self.result.camera_frames += 1
        self._remember(self.kept, frame.stamp_ns, _Frame(index, frame.image_rgb))
        for key in [k for k in self.pending if k[0] == frame.stamp_ns]:
            pending_message, stamp, depth_m = self.pending.pop(key)
            self._log_depth(pending_message, depth_m, self.kept.get(stamp))

    def tof(self, message: LogMessage) -> None:
        """Log a ToF frame with the zone layout of the current camera intrinsics."""
        tof = decode_tof(message, frozenset(self.cfg.tof.valid_status), self.cfg.tof.max_range_m)
        self._time(message)
        log_tof(self.rec, tof, self._layout(tof), self.camera_K, self.cfg)
        self.result.tof_frames += 1

    def _layout(self, tof: ToFFrame) -> ZoneLayout | None:
        """Return the zone layout for this ToF frame (rebuilt when intrinsics or grid change)."""
        if self.camera_K is None:
            if self.topics.camera_info is None and self.cfg.intrinsics is None:
                self._warn_once(
                    "no-info",
                    "the log has no camera info (pass --intrinsics): ToF zones are not drawn "
                    "on the image",
                )
            return None
        fov = tof.fov_deg or self.tof_fov_deg
        key = (self.camera_K, tof.grid, fov)
        if key != self.layout_key:
            self.layout = make_layout(self.cfg.layout, self.camera_K, tof.grid, fov)
            self.layout_key = key
        return self.layout

    def pose(self, message: LogMessage) -> None:
        """Place the camera in the world."""
        world_T_cam = decode_pose(message).world_T_cam
        self._time(message)
        log_camera_pose(self.rec, world_T_cam)
        self.result.poses += 1

    def depth(self, message: LogMessage) -> None:
        """Log an enhanced or ground-truth depth image with the camera frame of its stamp."""
        depth = decode_depth(message)
        stamp = depth.stamp_ns
        if stamp in self.kept:
            self._log_depth(message, depth.depth_m, self.kept[stamp])
        elif stamp not in self.skipped:
            # Its camera frame has not come yet (same stamp, the order of topics is free).
            self.pending[(stamp, message.topic)] = (message, stamp, depth.depth_m)
            while len(self.pending) > self.cfg.match_window:
                self._unpaired(self.pending.popitem(last=False)[1])

    def undecodable(self, message: LogMessage, err: DecodeError) -> None:
        """Count a message that cannot be decoded; warn once per topic."""
        self.result.undecodable += 1
        self._warn_once(f"bad-{message.topic}", f"skipping undecodable messages: {err}")

    def finish(self) -> ViewResult:
        """Log what never met its camera frame, and return the tally."""
        while self.pending:
            self._unpaired(self.pending.popitem(last=False)[1])
        return self.result

    def _unpaired(self, entry: tuple[LogMessage, int, npt.NDArray[np.float32]]) -> None:
        """Log a depth image whose camera frame never came (only when every frame is shown)."""
        message, _, depth_m = entry
        self._warn_once(
            f"unpaired-{message.topic}",
            f"{message.topic}: some images have no camera frame of the same stamp; "
            "they are shown on their own",
        )
        if self.stride == 1:
            self._log_depth(message, depth_m, None)

    def _log_depth(
        self, message: LogMessage, depth_m: npt.NDArray[np.float32], frame: _Frame | None
    ) -> None:
        self._time(message, frame.index if frame is not None else None)
        if message.topic == self.topics.depth:
            self._enhanced(depth_m, frame)
        else:
            log_ground_truth(self.rec, depth_m, self.cfg)
            self.result.gt_frames += 1
            if frame is not None:
                frame.gt_depth_m = depth_m
        if frame is not None:
            self._abs_rel(frame)

    def _abs_rel(self, frame: _Frame) -> None:
        """Log the error of the enhanced depth once both it and ground truth are in, comparing
        on the enhanced depth's pixel grid (ground truth sampled there, nearest)."""
        pred, gt = frame.enhanced_m, frame.gt_depth_m
        if pred is None or gt is None:
            return
        k = self.camera_K
        if frame.enhanced_K is not None and k is not None:
            gt_K = k if gt.shape == (k.height, k.width) else k.resize(gt.shape[1], gt.shape[0])
            gt = resample_depth(gt, gt_K, frame.enhanced_K)
        elif gt.shape != pred.shape:
            return
        mean = log_abs_rel(self.rec, pred, gt, self.cfg)
        if mean is not None:
            self.result.abs_rel_means.append(mean)

    def _enhanced(self, depth_m: npt.NDArray[np.float32], frame: _Frame | None) -> None:
        height, width = depth_m.shape
        depth_K, camera_K = self.depth_K, self.camera_K
        if depth_K is None or (depth_K.width, depth_K.height) != (width, height):
            depth_K = None
            if camera_K is not None:
                self._warn_once(
                    "resized-depth-K",
                    f"no {self.topics.depth_info or 'camera info'} of the enhanced depth's size: "
                    "assuming the depth "
                    "is the camera image resized",
                )
                depth_K = camera_K.resize(width, height)
            else:
                self._warn_once("no-depth-K", "enhanced depth has no intrinsics: not drawn in 3D")
        image = frame.image_rgb if frame is not None else None
        log_enhanced_depth(self.rec, depth_m, depth_K, camera_K, image, self.cfg)
        self.result.depth_frames += 1
        if frame is not None:
            frame.enhanced_m, frame.enhanced_K = depth_m, depth_K


def _open_recording(
    output: ViewOutput,
    topics: ViewTopics,
    name: str,
    on_url: Callable[[str], None] | None,
    save_to: Path | None,
) -> tuple[rr.RecordingStream, str | None]:
    """Start a recording on its sink (`save_to`, the staged `.rrd` file, for mode "save");
    return it and the web URL."""
    # A saved recording is cut into chunks where `_stream` flushes (or at the batcher's 2 MiB),
    # not every 200 ms of wall time as for a live viewer: a chunk repeats its schema, so a slow
    # machine would otherwise write a larger file of the same frames.
    batcher = (
        rr.ChunkBatcherConfig(flush_tick=_SAVE_FLUSH_TICK_S) if output.mode == "save" else None
    )
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4()), batcher_config=batcher)
    # The SDK stamps every row with the wall clock on a `log_time` timeline of its own; that
    # timeline is the log's time here.
    rec.set_log_time_enabled(False)
    layout = blueprint(
        has_tof=topics.tof is not None,
        has_enhanced=topics.depth is not None,
        has_gt=topics.gt is not None,
    )
    url: str | None = None
    if output.mode == "save":
        assert save_to is not None
        rec.save(save_to, default_blueprint=layout)
    elif output.mode == "spawn":
        rr.spawn(executable_path=_viewer_executable(), default_blueprint=layout, recording=rec)
    elif output.mode == "serve":
        grpc_url = rec.serve_grpc(grpc_port=output.grpc_port, default_blueprint=layout)
        rr.serve_web_viewer(web_port=output.web_port, open_browser=False, connect_to=grpc_url)
        web_port = output.web_port or _RERUN_WEB_PORT
        url = f"http://localhost:{web_port}/?url={quote(grpc_url, safe='')}"
        if on_url is not None:
            on_url(url)
    else:
        raise UsageError(f"unknown view output {output.mode!r}; choose save, spawn or serve")
    rec.send_recording_name(name)
    return rec, url


def view_log(
    path: str | os.PathLike[str],
    output: ViewOutput,
    *,
    cfg: ViewConfig | None = None,
    choice: TopicChoice | None = None,
    pose_topic: str | None = None,
    depth_topic: str = ENHANCED_DEPTH_TOPIC,
    stride: int = 1,
    start_s: float | None = None,
    end_s: float | None = None,
    progress: ProgressCallback | None = None,
    on_url: Callable[[str], None] | None = None,
) -> ViewResult:
    """Log a log to Rerun: every `stride`-th camera frame between `start_s` and `end_s` seconds
    after the log's first message, with the ToF, poses, ground truth and enhanced depth.

    `on_url(url)` is called with the web viewer's address once it serves (mode "serve"). A saved
    recording is complete when this returns; a served one lives until `result.close()`.
    """
    cfg = cfg or ViewConfig()
    if stride < 1:
        raise UsageError(f"--stride must be at least 1, got {stride}")
    for option, value in (("--start", start_s), ("--end", end_s)):
        if value is not None and not (math.isfinite(value) and 0 <= value <= _MAX_TIME_S):
            raise UsageError(f"{option} must be from 0 to {_MAX_TIME_S:g} s, got {value}")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise UsageError(f"--end ({end_s} s) must come after --start ({start_s} s)")
    if output.mode == "spawn":
        _check_display()
    if output.mode == "serve":
        for option, port in (("--grpc-port", output.grpc_port), ("--web-port", output.web_port)):
            if port is not None and not 1 <= port <= _MAX_PORT:
                raise UsageError(f"{option} must be a port from 1 to {_MAX_PORT}, got {port}")
    log_path = Path(path)
    inputs = (log_path, cfg.layout.boxes_path)
    if output.mode == "save":
        check_output(_save_path(output), RECORDING_OUTPUT, inputs=inputs, force=output.overwrite)
    start_ns = round((start_s or 0.0) * _NS_PER_S)
    end_ns = None if end_s is None else round(end_s * _NS_PER_S)
    with contextlib.ExitStack() as stack:
        reader = stack.enter_context(open_log(log_path))
        topics = find_view_topics(reader, choice, pose_topic, depth_topic)
        total = next((t.count for t in reader.topics() if t.name == topics.camera), None)
        save_to = None
        if output.mode == "save":
            save_to = stack.enter_context(
                staged_output(
                    _save_path(output), RECORDING_OUTPUT, inputs=inputs, force=output.overwrite
                )
            )
        rec, url = _open_recording(output, topics, log_path.name, on_url, save_to)
        try:
            state = _Logger(rec, topics, cfg, stride)
            for info in (topics.camera_info, topics.depth_info, topics.tof_info):
                # Start from each topic's first intrinsics, so that images logged before
                # their info message (same stamp, any order) are placed right.
                first = reader.first(info) if info is not None else None
                if first is not None:
                    state.intrinsics(first)
            log_world_axes(rec, has_pose=topics.pose is not None)
            _stream(reader, state, start_ns, end_ns, total, progress)
            result = state.finish()
            if result.camera_frames == 0:
                raise InputError(
                    _empty_range(log_path, start_s, end_s, state.camera_seen, result.undecodable)
                )
            rec.flush()
            if save_to is not None:
                rec.disconnect()
                result.output = _save_path(output)
            else:
                result.recording = rec
            result.url = url
        except BaseException:
            rec.disconnect()
            raise
    return result


def _empty_range(
    log_path: Path, start_s: float | None, end_s: float | None, seen: int, undecodable: int
) -> str:
    """Return why a playback holds no camera frame: none in the time range, or none readable."""
    if seen == 0:
        return f"{log_path}: no camera frame in the log; nothing to show"
    if not start_s and end_s is None:
        return (
            f"{log_path}: none of its {seen} camera frames could be decoded "
            f"({undecodable} undecodable messages); nothing to show"
        )
    chosen = f"from {start_s or 0:g} s" + (f" to {end_s:g} s" if end_s is not None else "")
    return (
        f"{log_path}: no camera frame {chosen} after the log's start (it holds {seen} camera "
        "frames, all outside that range or undecodable): choose another --start / --end"
    )


def _stream(
    reader: LogReader,
    state: _Logger,
    start_ns: int,
    end_ns: int | None,
    total: int | None,
    progress: ProgressCallback | None,
) -> None:
    """Feed the log's messages of the chosen topics to `state`, in log-time order."""
    topics = state.topics
    infos = {topics.camera_info, topics.depth_info, topics.tof_info} - {None}
    depths = {topics.depth, topics.gt} - {None}
    t0: int | None = None
    stream = reader.messages(topics.names())
    try:
        for message in stream:
            if t0 is None:
                t0 = message.log_time_ns
            since_ns = message.log_time_ns - t0
            if end_ns is not None and since_ns > end_ns:
                break
            if message.topic in infos:
                # Intrinsics before the range still describe the frames in it.
                state.intrinsics(message)
                continue
            if since_ns < start_ns:
                if message.topic == topics.camera:
                    state.camera_seen += 1
                continue
            try:
                if message.topic == topics.camera:
                    state.camera(message)
                    # The SDK queues what it has not yet written or sent; waiting for it every
                    # few camera frames keeps memory bounded on logs of any length, and lets it
                    # write those frames' rows as one chunk per entity (a chunk per row repeats
                    # its schema: 6 of the demo recording's 59 MB when flushed every frame).
                    if state.result.camera_frames % _FLUSH_EVERY_FRAMES == 0:
                        state.rec.flush()
                    if progress is not None:
                        progress(state.camera_seen, total)
                elif message.topic == topics.tof:
                    state.tof(message)
                elif message.topic == topics.pose:
                    state.pose(message)
                elif message.topic in depths:
                    state.depth(message)
            except DecodeError as err:
                # One corrupt message (a cut JPEG, a bad encoding) should not end the playback.
                state.undecodable(message, err)
    finally:
        stream.close()
