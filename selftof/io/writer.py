"""Write robot logs: MCAP (ros2 profile, CDR), ROS 2 sqlite3 bags and ROS 1 bags.

`LogWriter` is a context manager. It writes into a hidden temporary folder beside the output and
moves the finished log into place only when the `with` block ends cleanly, so an error or an
interruption never leaves a complete-looking file and never touches an existing one.

Typed messages are rosbags message objects built from `selftof.io.msgdefs.typestore()` (helpers
below build the common ones); the writer serialises them to CDR, and for ROS 1 converts the CDR
bytes to ROS 1's wire format and declares the ROS 1 definitions (CameraInfo's `D`/`K`/`R`/`P`, a
Header with `seq`). For MCAP it embeds each schema as `ros2msg` text with its dependencies, which
mcap-ros2-support, rosbags and Foxglove decode. MCAP output can also take raw schemas, channels
and message bytes, metadata and attachments, so a log can be copied record by record with
channels added.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Literal, cast, get_args

import numpy as np
import numpy.typing as npt

from selftof._version import __version__
from selftof.errors import UsageError
from selftof.io.msgdefs import TOF_ZONES_MSG, TOF_ZONES_TYPE, typestore
from selftof.io.outputs import OutputKind, folder_recogniser, staged_output
from selftof.types import Intrinsics

__all__ = [
    "LOG_FORMATS",
    "LogFormat",
    "LogWriter",
    "camera_info_msg",
    "compressed_image_msg",
    "header_msg",
    "image_msg",
    "log_output",
    "mcap_metadata",
    "pose_stamped_msg",
    "ros1_typestore",
]

LogFormat = Literal["mcap", "sqlite3", "ros1"]
LOG_FORMATS: tuple[str, ...] = get_args(LogFormat)

_NS_PER_S = 1_000_000_000
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_BAG_MAGIC = b"#ROSBAG V2.0"
# MCAP chunks of a few camera frames keep seeking cheap and compression effective.
_MCAP_CHUNK_BYTES = 4 * 1024 * 1024


@cache
def ros1_typestore() -> Any:
    """Return a rosbags ROS 1 (Noetic) typestore that also knows selftof's own messages."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(TOF_ZONES_MSG, TOF_ZONES_TYPE))
    return store


@dataclass
class _Topic:
    msgtype: str
    handle: Any  # MCAP channel id or rosbags connection
    sequence: int = 0


def _mcap_marks(path: Path) -> list[str] | None:
    """Return the names of an MCAP file's metadata records in order, None if it is no MCAP with
    a summary."""
    from mcap.reader import SeekingReader

    try:
        with path.open("rb") as f:
            if f.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
                return None
            f.seek(0)
            summary = SeekingReader(f).get_summary()
    except Exception:  # a cut or foreign file fails in many ways: it is not ours
        return None
    if summary is None:
        return None
    return [index.name for index in summary.metadata_indexes]


def mcap_metadata(path: Path, name: str) -> dict[str, str] | None:
    """Return the last metadata record named `name` of an MCAP file with a summary, None if
    it has none or is no readable MCAP."""
    from mcap.reader import SeekingReader

    found: dict[str, str] | None = None
    try:
        with path.open("rb") as f:
            if f.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
                return None
            f.seek(0)
            for record in SeekingReader(f).iter_metadata():
                if record.name == name:
                    found = dict(record.metadata)
    except Exception:  # a cut or foreign file fails in many ways: it holds no record of ours
        return None
    return found


def _ros1_callerid(producer: str) -> str:
    return "/" + producer.replace(".", "_")


def _ros1_marks(path: Path) -> list[str] | None:
    """Return the caller ids of a ROS 1 bag's connections, None if it is no readable bag."""
    try:
        with path.open("rb") as f:
            if f.read(len(_BAG_MAGIC)) != _BAG_MAGIC:
                return None
        from rosbags.rosbag1 import Reader

        with Reader(path) as reader:
            return [str(getattr(c.ext, "callerid", "") or "") for c in reader.connections]
    except Exception:  # rosbags raises its own errors for a damaged or foreign bag
        return None


def _sqlite3_marks(path: Path) -> list[str] | None:
    """Return a rosbag2 folder's `custom_data` producer, None if it has no metadata."""
    meta = path / "metadata.yaml"
    try:
        from ruamel.yaml import YAML

        info = YAML(typ="safe").load(meta.read_text())["rosbag2_bagfile_information"]
        custom = info.get("custom_data") or {}
    except Exception:  # no file, yaml errors, missing keys: not a bag selftof wrote
        return None
    return [str(custom[_PRODUCER_KEY])] if _PRODUCER_KEY in custom else []


_PRODUCER_KEY = "selftof.producer"
_SUFFIX = {"mcap": ".mcap", "ros1": ".bag", "sqlite3": None}
_FORMAT_WHAT = {"mcap": "an MCAP log", "ros1": "a ROS 1 bag", "sqlite3": "a ROS 2 sqlite3 bag"}


def log_output(fmt: str, producer: str | None = None, command: str = "selftof") -> OutputKind:
    """Return what a log output of format `fmt` is, for `selftof.io.outputs`.

    With a `producer` ("selftof.sim", "selftof.enhance"), an existing log is that command's own
    only when it carries the producer's mark: for MCAP the last `selftof.*` metadata record is
    named `producer` (the caller adds it), for ROS 1 bags the connections' caller id, for sqlite3
    bags the metadata's custom data (both written by `LogWriter`). Without one, any log of the
    format counts (the library's own use).
    """
    if fmt not in LOG_FORMATS:
        raise UsageError(f"unknown log format {fmt!r}; choose one of {', '.join(LOG_FORMATS)}")
    what = _FORMAT_WHAT[fmt]

    def marked(marks: list[str] | None) -> str | None:
        if marks is None:
            return f"is not {what}"
        if producer is None:
            return None
        if fmt == "mcap":
            ours = [m for m in marks if m.startswith("selftof.")]
            if ours and ours[-1] == producer:
                return None
            return f"is {what} written by {ours[-1]}" if ours else f"is {what} of another program"
        wanted = _ros1_callerid(producer) if fmt == "ros1" else producer
        return None if wanted in marks else f"is {what} of another program"

    def recognise(path: Path) -> str | None:
        if fmt == "sqlite3":
            inner = folder_recogniser(lambda p: True, ("metadata.yaml", "*.db3"), "")(path)
            return inner if inner is not None else marked(_sqlite3_marks(path))
        if path.is_dir():
            return "is a folder"
        return marked(_mcap_marks(path) if fmt == "mcap" else _ros1_marks(path))

    return OutputKind(what, command, fmt == "sqlite3", recognise, suffix=_SUFFIX[fmt])


class LogWriter:
    """Write one log atomically; use as `with LogWriter(path, "mcap") as log: log.write(...)`.

    `fmt` is "mcap" (a `.mcap` file), "sqlite3" (a ROS 2 bag folder) or "ros1" (a `.bag` file).
    The output rule of `selftof.io.outputs` applies (`log_output(fmt, producer)`): an existing
    `path` is replaced only with `overwrite`, only if it is such a log, and only on a clean exit.
    `producer` marks the log as that command's (ROS 1 and sqlite3 bags; MCAP callers add a
    metadata record of that name). `library` is recorded in the MCAP header; it holds no time,
    so equal content gives equal bytes.
    """

    def __init__(
        self,
        path: Path | str,
        fmt: str = "mcap",
        *,
        overwrite: bool = False,
        library: str = f"selftof {__version__}",
        compression: Literal["zstd", "lz4", "none"] = "zstd",
        producer: str | None = None,
        command: str = "selftof",
    ) -> None:
        self.kind = log_output(fmt, producer, command)
        self.path = Path(path)
        self.fmt = cast(LogFormat, fmt)
        self.overwrite = overwrite
        self.library = library
        self.compression = compression
        self.producer = producer
        self._topics: dict[str, _Topic] = {}
        self._stage: contextlib.ExitStack | None = None
        self._stream: BinaryIO | None = None
        self._mcap: Any = None
        self._bag: Any = None
        self._schemas: dict[str, int] = {}

    # -- context manager -----------------------------------------------------------------------

    def __enter__(self) -> LogWriter:
        stage = contextlib.ExitStack()
        target = stage.enter_context(staged_output(self.path, self.kind, force=self.overwrite))
        self._stage = stage
        try:
            if self.fmt == "mcap":
                self._open_mcap(target)
            elif self.fmt == "sqlite3":
                from rosbags.rosbag2 import Writer as Rosbag2Writer

                self._bag = Rosbag2Writer(target, version=Rosbag2Writer.VERSION_LATEST)
                if self.producer is not None:
                    self._bag.set_custom_data(_PRODUCER_KEY, self.producer)
                self._bag.open()
            else:
                from rosbags.rosbag1 import Writer as Rosbag1Writer

                self._bag = Rosbag1Writer(target)
                if self.compression != "none":
                    # ROS 1 bags offer bz2 and lz4 chunks; lz4 is the fast one.
                    self._bag.set_compression(Rosbag1Writer.CompressionFormat.LZ4)
                self._bag.open()
        except BaseException as err:
            self._discard()
            self._stage = None
            if not stage.__exit__(type(err), err, err.__traceback__):
                raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        stage, self._stage = self._stage, None
        if stage is None:
            return
        if exc_type is not None:
            self._discard()
            stage.__exit__(exc_type, exc, tb)
            return
        try:
            self._close()
        except BaseException as err:
            self._discard()
            if not stage.__exit__(type(err), err, err.__traceback__):
                raise
            return
        stage.close()  # moves the finished log into place

    def _open_mcap(self, target: Path) -> None:
        from mcap.writer import CompressionType, Writer

        kinds = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        self._stream = open(target, "wb")  # noqa: SIM115 - closed in _close or _discard
        self._mcap = Writer(
            self._stream, chunk_size=_MCAP_CHUNK_BYTES, compression=kinds[self.compression]
        )
        self._mcap.start(profile="ros2", library=self.library)

    def _close(self) -> None:
        if self._mcap is not None:
            self._mcap.finish()
            self._mcap = None
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        if self._bag is not None:
            bag, self._bag = self._bag, None
            bag.close()

    def _discard(self) -> None:
        """Drop everything written so far (the stage removes it); the output is left as it was."""
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        self._mcap = None
        self._bag = None  # an unclosed rosbags writer holds nothing we need to flush

    # -- typed messages ------------------------------------------------------------------------

    def write(
        self, topic: str, msg: object, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Serialise a rosbags message and write it on `topic` (registered on first use)."""
        msgtype = str(getattr(msg, "__msgtype__", ""))
        entry = self._topics.get(topic)
        if entry is None:
            entry = self._topics[topic] = _Topic(msgtype, self._register(topic, msgtype))
        elif entry.msgtype != msgtype:
            raise UsageError(f"topic {topic} carries {entry.msgtype}, not {msgtype}")
        cdr = typestore().serialize_cdr(msg, msgtype)
        if self.fmt == "mcap":
            self._require_open().add_message(
                entry.handle,
                log_time=log_time_ns,
                data=bytes(cdr),
                publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                sequence=entry.sequence,
            )
        elif self.fmt == "sqlite3":
            self._bag.write(entry.handle, log_time_ns, cdr)
        else:
            self._bag.write(entry.handle, log_time_ns, typestore().cdr_to_ros1(cdr, msgtype))
        entry.sequence += 1

    def _register(self, topic: str, msgtype: str) -> Any:
        store = typestore()
        if msgtype not in store.types:
            raise UsageError(f"unknown message type {msgtype!r} for topic {topic}")
        if self._bag is None and self._mcap is None:
            raise UsageError("the log writer is not open; use it in a `with` block")
        if self.fmt == "mcap":
            schema_id = self._schemas.get(msgtype)
            if schema_id is None:
                text, _ = store.generate_msgdef(msgtype, ros_version=2)
                schema_id = self.register_schema(msgtype, "ros2msg", text.encode())
                self._schemas[msgtype] = schema_id
            return self.register_channel(topic, "cdr", schema_id)
        if self.fmt == "sqlite3":
            return self._bag.add_connection(topic, msgtype, typestore=store)
        ros1 = ros1_typestore()
        if msgtype not in ros1.fielddefs:
            # A type ROS 1's store lacks (tf2_msgs is not in rosbags' Noetic set): declare it
            # from its ROS 2 definition; its fields' types are standard ones ROS 1 has.
            from rosbags.typesys import get_types_from_msg

            text, _ = store.generate_msgdef(msgtype, ros_version=1)
            ros1.register(get_types_from_msg(text.split("\n" + "=" * 80)[0], msgtype))
        callerid = _ros1_callerid(self.producer) if self.producer is not None else None
        return self._bag.add_connection(topic, msgtype, typestore=ros1, callerid=callerid)

    # -- raw MCAP records ----------------------------------------------------------------------

    def _require_open(self) -> Any:
        if self._mcap is None:
            if self.fmt != "mcap":
                raise UsageError(f"raw records, metadata and attachments need mcap, not {self.fmt}")
            raise UsageError("the log writer is not open; use it in a `with` block")
        return self._mcap

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register an MCAP schema as given (e.g. "ros2msg" text) and return its id."""
        return int(self._require_open().register_schema(name=name, encoding=encoding, data=data))

    def register_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str] | None = None,
    ) -> int:
        """Register an MCAP channel and return its id."""
        return int(
            self._require_open().register_channel(
                topic=topic,
                message_encoding=message_encoding,
                schema_id=schema_id,
                metadata=dict(metadata or {}),
            )
        )

    def write_raw(
        self,
        channel_id: int,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Write already-encoded message bytes on an MCAP channel."""
        self._require_open().add_message(
            channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence=sequence,
        )

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add an MCAP metadata record (string key-value pairs)."""
        self._require_open().add_metadata(name, dict(data))

    def add_attachment(
        self, name: str, media_type: str, data: bytes, log_time_ns: int, create_time_ns: int = 0
    ) -> None:
        """Add an MCAP attachment."""
        self._require_open().add_attachment(
            create_time=create_time_ns,
            log_time=log_time_ns,
            name=name,
            media_type=media_type,
            data=data,
        )


# -- message builders ----------------------------------------------------------------------------


def header_msg(stamp_ns: int, frame_id: str) -> Any:
    """Return a std_msgs/msg/Header for a stamp in integer nanoseconds."""
    types = typestore().types
    sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
    return types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
    )


_ENCODINGS: dict[str, tuple[np.dtype[Any], int]] = {
    "rgb8": (np.dtype(np.uint8), 3),
    "bgr8": (np.dtype(np.uint8), 3),
    "mono8": (np.dtype(np.uint8), 1),
    "mono16": (np.dtype("<u2"), 1),
    "16UC1": (np.dtype("<u2"), 1),
    "32FC1": (np.dtype("<f4"), 1),
}


def image_msg(stamp_ns: int, frame_id: str, pixels: npt.NDArray[Any], encoding: str) -> Any:
    """Return a sensor_msgs/msg/Image of `pixels`: (H, W, 3) for rgb8/bgr8, (H, W) otherwise."""
    if encoding not in _ENCODINGS:
        raise UsageError(f"unsupported image encoding {encoding!r}")
    dtype, channels = _ENCODINGS[encoding]
    expected_dims = 3 if channels > 1 else 2
    if pixels.ndim != expected_dims or (channels > 1 and pixels.shape[2] != channels):
        raise UsageError(f"{encoding} needs an image of {expected_dims} dims, got {pixels.shape}")
    data = np.ascontiguousarray(pixels, dtype=dtype)
    height, width = int(data.shape[0]), int(data.shape[1])
    return typestore().types["sensor_msgs/msg/Image"](
        header=header_msg(stamp_ns, frame_id),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=width * channels * dtype.itemsize,
        data=data.reshape(-1).view(np.uint8),
    )


def compressed_image_msg(stamp_ns: int, frame_id: str, data: bytes, fmt: str = "jpeg") -> Any:
    """Return a sensor_msgs/msg/CompressedImage holding already-encoded bytes."""
    return typestore().types["sensor_msgs/msg/CompressedImage"](
        header=header_msg(stamp_ns, frame_id),
        format=fmt,
        data=np.frombuffer(data, dtype=np.uint8),
    )


def camera_info_msg(stamp_ns: int, frame_id: str, intrinsics: Intrinsics) -> Any:
    """Return a sensor_msgs/msg/CameraInfo: plumb_bob with zero distortion, R = I, P = [K | 0]."""
    types = typestore().types
    k = intrinsics.K
    p = np.zeros((3, 4), dtype=np.float64)
    p[:, :3] = k
    return types["sensor_msgs/msg/CameraInfo"](
        header=header_msg(stamp_ns, frame_id),
        height=intrinsics.height,
        width=intrinsics.width,
        distortion_model="plumb_bob",
        d=np.zeros(5, dtype=np.float64),
        k=k.reshape(-1),
        r=np.eye(3, dtype=np.float64).reshape(-1),
        p=p.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )


def pose_stamped_msg(
    stamp_ns: int,
    frame_id: str,
    position_m: npt.ArrayLike,
    quaternion_xyzw: npt.ArrayLike,
) -> Any:
    """Return a geometry_msgs/msg/PoseStamped from a position (3,) and a unit quaternion (4,)."""
    types = typestore().types
    x, y, z = (float(v) for v in np.asarray(position_m, dtype=np.float64).reshape(3))
    qx, qy, qz, qw = (float(v) for v in np.asarray(quaternion_xyzw, dtype=np.float64).reshape(4))
    return types["geometry_msgs/msg/PoseStamped"](
        header=header_msg(stamp_ns, frame_id),
        pose=types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
    )
