"""Read a log's records as they are, to copy them into a new MCAP file with channels added.

`PassthroughReader(path).records()` yields the log as MCAP-shaped records: schemas, channels,
metadata, attachments, and messages in log-time order with their log time, publish time, sequence
number and bytes unchanged. It opens the same inputs as `selftof.io.reader.open_log`, through
the same storage layer (`selftof.io.source`); this module only copies:

- MCAP files (and bag folders or folders of split MCAP files): every record is taken as stored.
  Schemas, channels, metadata and attachments come first (from the summary), then the messages.
  A truncated or unfinished file (no summary) is scanned record by record up to the damage, as
  `open_log` salvages it, and `salvaged` says how much was recovered.
- ROS 2 bags (sqlite3): the messages are CDR already and are kept byte for byte; each topic gets
  a `ros2msg` schema (the bag's own definition, else the one rosbags knows).
- ROS 1 bags: each message is converted to CDR (rosbags' `ros1_to_cdr`, which drops the ROS 1
  header's `seq`) under the ROS 2 definition of its type, so that ROS 2 tools read it; the bytes
  differ from the bag's by necessity. A type whose ROS 2 form has other fields is migrated field
  by field as `rosbags-convert` does.

Each message also carries `source_data`, the bytes as the log stores them, which the decoders of
`open_log`'s messages take (they differ from `data` only for ROS 1 bags).
"""

from __future__ import annotations

import heapq
import logging
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import Any

from selftof.io.errors import LogError
from selftof.io.msgdefs import TOF_ZONES_MSG, TOF_ZONES_TYPE, typestore
from selftof.io.source import McapFile, Salvage, log_files, open_bag

__all__ = [
    "PassthroughReader",
    "RawAttachment",
    "RawChannel",
    "RawMessage",
    "RawMetadata",
    "RawRecord",
    "RawSchema",
]


@dataclass(frozen=True)
class RawSchema:
    """An MCAP schema: a message type's name, its definition's encoding and the definition."""

    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class RawChannel:
    """An MCAP channel; equal channels of split files are one channel of the copy."""

    topic: str
    message_encoding: str
    schema: RawSchema | None
    metadata: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True, slots=True)
class RawMessage:
    """One message as the copy gets it."""

    channel: RawChannel
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    """The bytes to write (CDR; converted from ROS 1 for ROS 1 bags)."""
    source_data: bytes
    """The bytes as the log stores them (what `open_log`'s decoders take)."""


@dataclass(frozen=True)
class RawMetadata:
    """An MCAP metadata record."""

    name: str
    data: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class RawAttachment:
    """An MCAP attachment."""

    name: str
    media_type: str
    data: bytes
    log_time_ns: int
    create_time_ns: int


RawRecord = RawSchema | RawChannel | RawMessage | RawMetadata | RawAttachment

log = logging.getLogger(__name__)

# Non-message records keep their place in a file's stream when split files are merged.
_IN_PLACE = -1


def _merge_key(record: RawRecord) -> int:
    return record.log_time_ns if isinstance(record, RawMessage) else _IN_PLACE


class _McapFile:
    """One MCAP file's records: through its summary, or scanned up to the damage."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._mcap = McapFile(path)

    @property
    def salvage(self) -> Salvage | None:
        """Return what a scan recovered from a damaged or unfinished file."""
        return self._mcap.salvage

    def close(self) -> None:
        self._mcap.close()

    def prologue(self) -> Iterator[RawRecord]:
        """Yield the schemas, channels, metadata and attachments the summary lists."""
        summary = self._mcap.summary
        if summary is None:
            return
        schemas = {i: _schema(s) for i, s in sorted(summary.schemas.items())}
        yield from schemas.values()
        for _, channel in sorted(summary.channels.items()):
            yield _channel(channel, schemas.get(channel.schema_id))
        for record in self._mcap.reader.iter_metadata():
            yield RawMetadata(record.name, tuple(record.metadata.items()))
        for att in self._mcap.reader.iter_attachments():
            yield RawAttachment(att.name, att.media_type, att.data, att.log_time, att.create_time)

    def body(self) -> Iterator[RawRecord]:
        """Yield the messages in log-time order (or, scanning, every record in file order)."""
        if self._mcap.summary is None:
            yield from self._scan()
            return
        channels: dict[int, RawChannel] = {}
        stream = self._mcap.reader.iter_messages(log_time_order=True)
        try:
            for schema, channel, message in stream:
                raw = channels.get(channel.id)
                if raw is None:
                    raw = channels[channel.id] = _channel(
                        channel, _schema(schema) if schema is not None else None
                    )
                yield RawMessage(
                    raw,
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                    message.data,
                    message.data,
                )
        except Exception as err:  # a damaged chunk inside an indexed file
            raise LogError(f"{self.path} is damaged: {type(err).__name__}: {err}") from err

    def _scan(self) -> Iterator[RawRecord]:
        """Yield every complete record up to the damage; messages of a chunk in log-time order."""
        from mcap.records import Attachment, Channel, Message, Metadata, Schema

        schemas: dict[int, RawSchema] = {}
        channels: dict[int, RawChannel] = {}
        for item in self._mcap.scan():
            if isinstance(item, Schema):
                schemas[item.id] = _schema(item)
                yield schemas[item.id]
            elif isinstance(item, Channel):
                channels[item.id] = _channel(item, schemas.get(item.schema_id))
                yield channels[item.id]
            elif isinstance(item, Message):
                yield RawMessage(
                    channels[item.channel_id],
                    item.log_time,
                    item.publish_time,
                    item.sequence,
                    item.data,
                    item.data,
                )
            elif isinstance(item, Metadata):
                yield RawMetadata(item.name, tuple(item.metadata.items()))
            elif isinstance(item, Attachment):
                yield RawAttachment(
                    item.name, item.media_type, item.data, item.log_time, item.create_time
                )


def _schema(schema: Any) -> RawSchema:
    return RawSchema(schema.name, schema.encoding, bytes(schema.data))


def _channel(channel: Any, schema: RawSchema | None) -> RawChannel:
    return RawChannel(
        channel.topic, channel.message_encoding, schema, tuple(sorted(channel.metadata.items()))
    )


class _BagFiles:
    """ROS 1 bags or ROS 2 sqlite3 storage (or a compressed bag folder), through rosbags."""

    def __init__(self, paths: list[Path]) -> None:
        self.paths = paths
        self.salvage: Salvage | None = None
        self._reader = open_bag(paths)
        self._store = typestore() if self._reader.is2 else _ros2_store_for(self._reader)
        self._channels: dict[int, RawChannel] = {}
        self._convert: dict[int, Callable[[bytes], bytes]] = {}
        for con in self._reader.connections:
            self._channels[con.id] = RawChannel(
                con.topic, "cdr", self._schema_of(con.msgtype, con.msgdef)
            )
            if not self._reader.is2:
                self._convert[con.id] = self._ros1_converter(con.msgtype)

    def close(self) -> None:
        self._reader.close()

    def _schema_of(self, msgtype: str, msgdef: Any) -> RawSchema:
        """Return the ROS 2 schema of a connection: the bag's own text, else the generated one."""
        text = getattr(msgdef, "data", "") if self._reader.is2 else ""
        fmt = getattr(getattr(msgdef, "format", None), "name", "MSG")
        if text:
            encoding = "ros2idl" if fmt == "IDL" else "ros2msg"
            return RawSchema(msgtype, encoding, text.encode())
        store = self._store if msgtype in self._store.fielddefs else self._reader.typestore
        try:
            text, _ = store.generate_msgdef(msgtype, ros_version=2)
        except Exception:  # a type neither the bag nor rosbags defines
            # The bytes are still copied; only tools that decode this topic will miss it.
            log.warning("%s: no definition of %s; its schema is left empty", self.paths[0], msgtype)
            text = ""
        return RawSchema(msgtype, "ros2msg", text.encode())

    def _ros1_converter(self, msgtype: str) -> Callable[[bytes], bytes]:
        from rosbags.convert.converter import is_same_wireformat, migrate_bytes

        src = self._reader.typestore
        if is_same_wireformat(src, self._store, msgtype, msgtype):
            convert: Callable[..., Any] = partial(self._store.ros1_to_cdr, typename=msgtype)
        else:
            convert = partial(
                migrate_bytes, src, self._store, msgtype, msgtype, {}, src_is2=False, dst_is2=True
            )
        return lambda raw: bytes(convert(raw))

    def prologue(self) -> Iterator[RawRecord]:
        """Yield every connection as a channel."""
        yield from self._channels.values()

    def body(self) -> Iterator[RawRecord]:
        """Yield the messages in time order (CDR; converted for ROS 1)."""
        try:
            for con, time_ns, raw in self._reader.messages():
                convert = self._convert.get(con.id)
                data = convert(raw) if convert is not None else bytes(raw)
                yield RawMessage(self._channels[con.id], time_ns, time_ns, 0, data, raw)
        except LogError:
            raise
        except Exception as err:  # a corrupt bag fails inside rosbags' readers
            raise LogError(f"cannot read {self.paths[0]}: {err}") from err


def _ros2_store_for(reader: Any) -> Any:
    """Return a ROS 2 typestore that also holds a ROS 1 bag's own types (with ROS 2's Header)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(TOF_ZONES_MSG, TOF_ZONES_TYPE))
    for con in reader.connections:
        if con.msgtype in store.fielddefs:
            continue
        text, _ = reader.typestore.generate_msgdef(con.msgtype, ros_version=2)
        types = get_types_from_msg(text, con.msgtype)
        store.register({k: v for k, v in types.items() if k not in store.fielddefs})
    return store


_Source = _McapFile | _BagFiles


class PassthroughReader:
    """A log read record by record for copying; use as a context manager."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        storage = log_files(self.path)
        self.kind = storage.kind
        """mcap, bag (ROS 1), sqlite3 or compressed (a compressed ROS 2 bag folder)."""
        self._sources: list[_Source] = []
        try:
            if self.kind == "mcap":
                self._sources.extend(_McapFile(f) for f in storage.files)
            else:
                self._sources.append(_BagFiles(storage.files))
        except BaseException:
            self.close()
            raise

    @property
    def byte_exact(self) -> bool:
        """Return whether every message keeps the log's bytes (all but ROS 1 bags)."""
        return self.kind != "bag"

    def __enter__(self) -> PassthroughReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close every file."""
        for source in self._sources:
            source.close()

    def records(self) -> Iterator[RawRecord]:
        """Yield schemas, channels, metadata and attachments, then the messages in log-time
        order (split files merged); a channel always comes before its messages."""
        for source in self._sources:
            yield from source.prologue()
        bodies = [source.body() for source in self._sources]
        if len(bodies) == 1:
            yield from bodies[0]
        else:
            yield from heapq.merge(*bodies, key=_merge_key)

    @property
    def salvaged(self) -> list[Salvage]:
        """Return what was salvaged from damaged files read so far."""
        return [s.salvage for s in self._sources if s.salvage is not None]
