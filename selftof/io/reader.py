"""Read robot logs of every kind through one interface: MCAP files, ROS 2 bags, ROS 1 bags.

`open_log(path)` returns a `LogReader` whose `messages()` yields `LogMessage` records in log-time
order with constant memory; each record decodes itself on demand (`msg.decode()`), so topics
nobody asks about are never deserialised.

- MCAP files (any profile) go through the `mcap` package: ROS 2 `cdr` messages decode with
  mcap-ros2-support, `ros1` messages with rosbags, `json` messages (Foxglove's JSON schemas) with
  the standard library, `protobuf` messages with `selftof.io.protobuf`. A truncated or unfinished
  MCAP file (no footer, no summary, a cut chunk) is salvaged: every complete record up to the
  damage is read, and a warning says how much was recovered (the Python mcap reader has no
  recovery mode of its own).
- ROS 1 `.bag` files and ROS 2 sqlite3 storage (`.db3`) go through rosbags' `AnyReader`.
- A ROS 2 bag folder is read through its storage files directly, not through `metadata.yaml`:
  on the rosbag2 talker fixtures the folder yields no messages because its QoS metadata
  disagrees with the storage file (tests/unit/io/test_reader.py), while the files yield all.
  Compressed bag folders, whose files need metadata.yaml to be read, go through `AnyReader`.
  A folder with no metadata.yaml (split MCAP files) is read as the merge of its files.

Which files a log is, when an MCAP summary is used and how a damaged file is scanned live in
`selftof.io.source`, which `selftof.io.passthrough` (the copier) shares; this module decodes.
"""

from __future__ import annotations

import heapq
import json
import logging
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Collection, Generator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace, TracebackType
from typing import Any

from selftof.io.errors import DecodeError, LogError
from selftof.io.source import McapFile, Salvage, log_files, open_bag

__all__ = ["LogMessage", "LogReader", "Salvage", "TopicInfo", "open_log"]

log = logging.getLogger(__name__)

Decoder = Callable[[bytes], Any]


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log."""

    name: str
    schema: str
    """Message type as the log names it: `sensor_msgs/msg/Image`, `foxglove.RawImage`, ..."""
    encoding: str
    """Message encoding: `cdr`, `ros1`, `json`, `protobuf`, ..."""
    count: int | None
    """Number of messages, None when the log has no index that says."""


@dataclass(frozen=True, slots=True)
class LogMessage:
    """One message of a log, raw, with the means to decode it."""

    topic: str
    schema: str
    log_time_ns: int
    raw: bytes
    decoder: Decoder = field(repr=False, compare=False)

    def decode(self) -> Any:
        """Return the decoded message (attribute access, as the message definition names fields).

        Raises DecodeError for a message that cannot be decoded.
        """
        try:
            return self.decoder(self.raw)
        except DecodeError:
            raise
        except Exception as err:
            raise DecodeError(
                f"cannot decode the {self.schema} message on {self.topic} "
                f"at log time {self.log_time_ns} ns: {err}"
            ) from err


def _failing(message: str) -> Decoder:
    """Return a decoder that raises DecodeError with `message` (for unsupported encodings)."""

    def decode(raw: bytes) -> Any:
        raise DecodeError(message)

    return decode


def _namespace(value: Any) -> Any:
    """Return JSON data with objects turned into attribute namespaces, recursively."""
    if isinstance(value, dict):
        return SimpleNamespace(**{k: _namespace(v) for k, v in value.items()})
    if isinstance(value, list):
        return [_namespace(v) for v in value]
    return value


def _decode_json(raw: bytes) -> Any:
    """Decode one JSON-encoded message (Foxglove's JSON schemas; bytes fields stay base64)."""
    return _namespace(json.loads(raw))


class _Source(ABC):
    """One storage file (or one rosbags reader) of a log."""

    salvage: Salvage | None = None

    @abstractmethod
    def topics(self) -> list[TopicInfo]:
        """Return the topics of this source."""

    @abstractmethod
    def messages(self, topics: Collection[str] | None) -> Iterator[LogMessage]:
        """Yield the messages of `topics` (all when None) in log-time order."""

    @abstractmethod
    def close(self) -> None:
        """Release the source's files."""


class _McapSource(_Source):
    """One MCAP file, indexed through its summary or, without one, scanned record by record."""

    def __init__(self, path: Path) -> None:
        from mcap_ros2.decoder import DecoderFactory

        self.path = path
        self._mcap = McapFile(path)
        self._ros2 = DecoderFactory()
        self._decoders: dict[int, Decoder] = {}
        self._scan_topics: list[TopicInfo] | None = None
        self._scan_channels: dict[int, tuple[Any, Any]] = {}

    def close(self) -> None:
        self._mcap.close()

    def _decoder(self, channel: Any, schema: Any) -> Decoder:
        """Return (and cache) the decoder of one channel."""
        cached = self._decoders.get(channel.id)
        if cached is not None:
            return cached
        decoder = self._make_decoder(channel, schema)
        self._decoders[channel.id] = decoder
        return decoder

    def _make_decoder(self, channel: Any, schema: Any) -> Decoder:
        encoding = channel.message_encoding
        schema_name = schema.name if schema is not None else ""
        schema_encoding = schema.encoding if schema is not None else ""
        what = f"channel {channel.topic} ({schema_name or 'no schema'}, {encoding})"
        try:
            if encoding == "cdr":
                decoder = self._ros2.decoder_for(encoding, schema)
                if decoder is None:
                    return _failing(f"{what}: schema encoding {schema_encoding!r} unsupported")
                return decoder
            if encoding == "json":
                return _decode_json
            if encoding == "ros1" and schema_encoding == "ros1msg":
                return _ros1_decoder(schema_name, schema.data.decode())
            if encoding == "protobuf" and schema_encoding == "protobuf":
                from selftof.io.protobuf import message_decoder

                return message_decoder(schema.data, schema_name)
        except Exception as err:  # a schema the decoder cannot parse
            return _failing(f"{what}: cannot use its schema: {err}")
        return _failing(f"{what}: unsupported message encoding")

    def topics(self) -> list[TopicInfo]:
        if self._mcap.summary is None:
            if self._scan_topics is None:
                counts: dict[str, int] = {}
                infos: dict[str, tuple[str, str]] = {}
                for channel, schema, _ in self._scan(count_only=True):
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
                    infos.setdefault(channel.topic, _channel_names(channel, schema))
                for channel, schema in self._scan_channels.values():
                    infos.setdefault(channel.topic, _channel_names(channel, schema))
                self._scan_topics = [
                    TopicInfo(name, schema, encoding, counts.get(name, 0))
                    for name, (schema, encoding) in infos.items()
                ]
            return list(self._scan_topics)
        summary = self._mcap.summary
        per_channel: dict[int, int] = (
            summary.statistics.channel_message_counts if summary.statistics else {}
        )
        out: dict[str, TopicInfo] = {}
        for channel in summary.channels.values():
            name, encoding = _channel_names(channel, summary.schemas.get(channel.schema_id))
            count = per_channel.get(channel.id, 0)
            old = out.get(channel.topic)
            if old is not None:  # several channels of one topic
                count += old.count or 0
            out[channel.topic] = TopicInfo(channel.topic, name, encoding, count)
        return list(out.values())

    def messages(self, topics: Collection[str] | None) -> Iterator[LogMessage]:
        wanted = None if topics is None else set(topics)
        if self._mcap.summary is None:
            for channel, schema, message in self._scan(count_only=False):
                if wanted is None or channel.topic in wanted:
                    yield self._record(channel, schema, message)
            return
        if wanted is not None and not wanted:
            return
        stream = self._mcap.reader.iter_messages(
            topics=None if wanted is None else sorted(wanted), log_time_order=True
        )
        try:
            for schema, channel, message in stream:
                yield self._record(channel, schema, message)
        except Exception as err:  # a damaged chunk inside an indexed file
            raise LogError(f"{self.path} is damaged: {type(err).__name__}: {err}") from err

    def _record(self, channel: Any, schema: Any, message: Any) -> LogMessage:
        name = schema.name if schema is not None else ""
        return LogMessage(
            channel.topic, name, message.log_time, message.data, self._decoder(channel, schema)
        )

    def _scan(self, count_only: bool) -> Iterator[tuple[Any, Any, Any]]:
        """Yield (channel, schema, message) of every complete record, stopping at damage.

        Messages within a chunk come out in log-time order; chunks in file order (the order a
        writer produces them, which is time order for recordings).
        """
        from mcap.records import Channel, Message, Schema

        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        self._scan_channels.clear()
        for item in self._mcap.scan():
            if isinstance(item, Schema):
                schemas[item.id] = item
            elif isinstance(item, Channel):
                channels[item.id] = item
                self._scan_channels[item.id] = (item, schemas.get(item.schema_id))
            elif isinstance(item, Message):
                channel = channels[item.channel_id]
                yield channel, schemas.get(channel.schema_id), item
        self.salvage = self._mcap.salvage
        if self.salvage is not None and not count_only:
            log.warning("%s; reading on", self.salvage.describe())


def _channel_names(channel: Any, schema: Any) -> tuple[str, str]:
    """Return (schema name, message encoding) of an MCAP channel."""
    return (schema.name if schema is not None else "", channel.message_encoding)


def _ros1_decoder(schema_name: str, text: str) -> Decoder:
    """Return a decoder for ROS 1 messages whose full definition is `text` (ros1msg)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    from rosbags.typesys.msg import normalize_msgtype

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, schema_name))
    typename = normalize_msgtype(schema_name)

    def decode(raw: bytes) -> Any:
        return store.deserialize_ros1(raw, typename)

    return decode


class _RosbagsSource(_Source):
    """ROS 1 bags or ROS 2 storage files (or a compressed bag folder) through rosbags."""

    def __init__(self, paths: list[Path]) -> None:
        self.paths = paths
        self._reader = open_bag(paths)
        self._encoding = "cdr" if self._reader.is2 else "ros1"

    def close(self) -> None:
        self._reader.close()

    def _decoder(self, msgtype: str) -> Decoder:
        deserialize = self._reader.deserialize

        def decode(raw: bytes) -> Any:
            return deserialize(raw, msgtype)

        return decode

    def topics(self) -> list[TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for con in self._reader.connections:
            old = out.get(con.topic)
            count = con.msgcount + (old.count or 0 if old else 0)
            out[con.topic] = TopicInfo(con.topic, con.msgtype, self._encoding, count)
        return list(out.values())

    def messages(self, topics: Collection[str] | None) -> Iterator[LogMessage]:
        wanted = None if topics is None else set(topics)
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        decoders: dict[str, Decoder] = {}
        try:
            for con, time_ns, raw in self._reader.messages(connections=conns):
                decoder = decoders.get(con.msgtype)
                if decoder is None:
                    decoder = decoders[con.msgtype] = self._decoder(con.msgtype)
                yield LogMessage(con.topic, con.msgtype, time_ns, raw, decoder)
        except LogError:
            raise
        except Exception as err:  # a corrupt bag fails inside rosbags' readers
            raise LogError(f"cannot read {self.paths[0]}: {err}") from err


class LogReader:
    """A log (one file or a bag folder) read as one time-ordered stream of messages."""

    def __init__(self, path: Path, sources: list[_Source]) -> None:
        self.path = path
        self._sources = sources

    def __enter__(self) -> LogReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close every file of the log."""
        for source in self._sources:
            source.close()

    def topics(self) -> list[TopicInfo]:
        """Return the log's topics, sorted by name (counts summed over split files)."""
        merged: dict[str, TopicInfo] = {}
        for source in self._sources:
            for info in source.topics():
                old = merged.get(info.name)
                if old is None:
                    merged[info.name] = info
                    continue
                known = old.count is not None and info.count is not None
                count = (old.count or 0) + (info.count or 0) if known else None
                merged[info.name] = TopicInfo(info.name, old.schema, old.encoding, count)
        return sorted(merged.values(), key=lambda t: t.name)

    def messages(self, topics: Collection[str] | None = None) -> Generator[LogMessage, None, None]:
        """Yield the messages of `topics` (every topic when None) in log-time order."""
        streams = [source.messages(topics) for source in self._sources]
        if len(streams) == 1:
            yield from streams[0]
        else:
            yield from heapq.merge(*streams, key=lambda m: m.log_time_ns)

    def first(self, topic: str) -> LogMessage | None:
        """Return the first message of `topic`, or None when it has none."""
        return self.firsts([topic]).get(topic)

    def firsts(self, topics: Collection[str]) -> dict[str, LogMessage]:
        """Return the first message of each of `topics` that has one, in one read."""
        wanted = set(topics)
        found: dict[str, LogMessage] = {}
        if not wanted:
            return found
        counts = {t.name: t.count for t in self.topics()}
        # Topics known to be empty would make the read run to the end of the log.
        wanted = {t for t in wanted if counts.get(t, 0) != 0}
        stream = self.messages(wanted)
        try:
            for message in stream:
                found.setdefault(message.topic, message)
                if len(found) == len(wanted):
                    break
        finally:
            stream.close()
        return found

    @property
    def salvaged(self) -> list[Salvage]:
        """Return what was salvaged from damaged files read so far."""
        return [s.salvage for s in self._sources if s.salvage is not None]


def open_log(path: str | os.PathLike[str]) -> LogReader:
    """Open an MCAP file, a ROS 1 bag, a ROS 2 bag folder or a folder of split MCAP files."""
    path = Path(path)
    storage = log_files(path)
    sources: list[_Source] = []
    try:
        if storage.kind == "mcap":
            for f in storage.files:
                sources.append(_McapSource(f))
        else:
            sources.append(_RosbagsSource(storage.files))
    except BaseException as err:
        for source in sources:
            source.close()
        if isinstance(err, OSError):
            raise LogError(f"cannot read {path}: {err.strerror or err}") from err
        raise
    return LogReader(path, sources)
