"""The storage under both log readers: which files a log is, MCAP files, bags, and salvage.

`selftof.io.reader` (decoded messages) and `selftof.io.passthrough` (records copied as they are)
both stand on this module, so they open the same inputs the same way:

- `log_files(path)`: a file or a folder (a ROS 2 bag folder, or split MCAP files) becomes its
  storage files and their one kind, sniffed from the first bytes (`sniff`: mcap, bag, sqlite3;
  `compressed` for a compressed bag folder, which only rosbags can read).
- `McapFile`: one MCAP file, with one rule for when its summary can be used (it has chunk
  indexes and a statistics record: time-ordered reads and message counts); without such a
  summary, `scan()` reads the file record by record up to any damage, and `salvage` says how
  much a truncated or unfinished file gave (the Python mcap reader has no recovery mode).
- `open_bag(paths)`: ROS 1 bags, ROS 2 sqlite3 storage or a compressed bag folder through
  rosbags' `AnyReader`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from selftof.errors import UsageError
from selftof.io.errors import LogError

__all__ = [
    "LogFiles",
    "McapFile",
    "Salvage",
    "check_distinct",
    "folder_files",
    "log_files",
    "open_bag",
    "sniff",
]

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_BAG_MAGIC = b"#ROSBAG V2.0"
_SQLITE_MAGIC = b"SQLite format 3\x00"


@dataclass(frozen=True)
class Salvage:
    """What was recovered from a damaged or unfinished MCAP file."""

    path: Path
    messages: int
    bytes_read: int
    file_size: int
    reason: str

    @property
    def fraction(self) -> float:
        """Return the part of the damaged file that held complete records, in [0, 1]."""
        return self.bytes_read / self.file_size if self.file_size else 0.0

    def describe(self) -> str:
        """Return a one-line account of the salvage."""
        return (
            f"{self.path.name} is truncated or unfinished ({self.reason}); recovered "
            f"{self.messages} messages, every complete record in the first {self.bytes_read} "
            f"of its {self.file_size} bytes ({100 * self.fraction:.0f}%)"
        )


def check_distinct(paths: Sequence[str | os.PathLike[str]]) -> None:
    """Refuse (UsageError) a list of inputs that names one file or folder twice (paths compared
    resolved, symbolic links followed): it would be read twice."""
    seen: dict[Path, str | os.PathLike[str]] = {}
    for path in paths:
        real = Path(os.path.realpath(path))
        if real in seen:
            raise UsageError(f"{path} is given twice (also as {seen[real]}); name each log once")
        seen[real] = path


def sniff(path: Path) -> str:
    """Return the kind of a log file from its first bytes: mcap, bag or sqlite3."""
    if not path.is_file():
        raise LogError(f"{path} is not a regular file (a device, a pipe or a socket)")
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as err:
        raise LogError(f"cannot read {path}: {err.strerror or err}") from err
    if head.startswith(_MCAP_MAGIC):
        return "mcap"
    if head.startswith(_BAG_MAGIC):
        return "bag"
    if head.startswith(_SQLITE_MAGIC):
        return "sqlite3"
    raise LogError(f"{path} is not an MCAP file, a ROS 1 bag or a ROS 2 sqlite3 file")


def folder_files(path: Path) -> tuple[list[Path], bool]:
    """Return the storage files of a bag folder and whether they are compressed."""
    meta = path / "metadata.yaml"
    if meta.is_file():
        from ruamel.yaml import YAML

        try:
            info = YAML(typ="safe").load(meta.read_text())["rosbag2_bagfile_information"]
        except Exception as err:  # yaml errors, missing keys, a non-mapping document
            raise LogError(f"{meta} is not a rosbag2 metadata file: {err}") from err
        compressed = bool(info.get("compression_format") or info.get("compression_mode"))
        names = info.get("relative_file_paths") or []
        files = [path / n for n in names if (path / n).is_file()]
        if files:
            return files, compressed
    files = sorted(
        p for p in path.iterdir() if p.is_file() and p.suffix in (".mcap", ".db3", ".bag")
    )
    return files, False


@dataclass(frozen=True)
class LogFiles:
    """A log as storage: its files, all of one kind."""

    path: Path
    kind: str
    """mcap, bag (ROS 1), sqlite3 or compressed (a compressed ROS 2 bag folder)."""
    files: list[Path]
    """The storage files (for `compressed`, the folder itself: rosbags reads it whole)."""


def log_files(path: Path) -> LogFiles:
    """Return the storage files of a log file or folder, refusing a missing, empty or mixed one."""
    if not path.exists():
        raise LogError(f"{path} does not exist")
    if path.is_dir():
        files, compressed = folder_files(path)
        if not files:
            raise LogError(f"{path} holds no .mcap, .db3 or .bag files")
        if compressed:
            return LogFiles(path, "compressed", [path])
        kinds = {sniff(f) for f in files}
    else:
        files = [path]
        kinds = {sniff(path)}
    if len(kinds) > 1:
        raise LogError(f"{path} mixes storage kinds ({', '.join(sorted(kinds))})")
    return LogFiles(path, kinds.pop(), files)


def open_bag(paths: list[Path]) -> Any:
    """Return an open rosbags `AnyReader` over bag files or a bag folder (selftof's types known)."""
    from rosbags.highlevel import AnyReader

    from selftof.io.msgdefs import typestore

    try:
        reader = AnyReader(paths, default_typestore=typestore())
        reader.open()
    except Exception as err:  # rosbags raises its own errors, sqlite's and yaml's
        names = ", ".join(str(p) for p in paths)
        raise LogError(f"cannot open {names}: {err}") from err
    return reader


class McapFile:
    """One MCAP file: through its summary when it can be used, else scanned up to the damage."""

    def __init__(self, path: Path) -> None:
        from mcap.exceptions import McapError
        from mcap.reader import SeekingReader

        self.path = path
        self.file: BinaryIO = path.open("rb")
        self.size = os.fstat(self.file.fileno()).st_size
        self.salvage: Salvage | None = None
        """What a scan recovered from a damaged or unfinished file (None: nothing missing)."""
        self.damage: str | None = None
        """Why the summary could not be read (a file without a valid footer)."""
        try:
            self.reader = SeekingReader(self.file, record_size_limit=self.size)
        except McapError as err:
            self.file.close()
            raise LogError(f"{path} is not a readable MCAP file: {err}") from err
        self.summary: Any = None
        """The summary, when it has chunk indexes and statistics; else None (scan the file)."""
        try:
            summary = self.reader.get_summary()
        except Exception as err:  # a cut file fails in many ways: bad lengths, no footer, EOF
            self.damage = f"no valid footer: {type(err).__name__}"
        else:
            # The one rule: time-ordered reads need chunk indexes, message counts statistics;
            # a summary short of either (unchunked, empty, no statistics) is read by a scan.
            if summary is not None and summary.chunk_indexes and summary.statistics is not None:
                self.summary = summary

    def close(self) -> None:
        """Close the file."""
        self.file.close()

    def scan(self) -> Iterator[Any]:
        """Yield every complete record up to the damage, in file order (the mcap package's
        Schema, Channel, Message, Metadata and Attachment records); the messages of a chunk in
        log-time order, and only those of a channel already seen.

        At the end `salvage` says what a damaged or unfinished file gave.
        """
        from mcap.records import Channel, Chunk, Footer, Message
        from mcap.stream_reader import StreamReader, breakup_chunk

        channels: set[int] = set()
        self.salvage = None
        self.file.seek(0)
        records = StreamReader(self.file, emit_chunks=True, record_size_limit=self.size).records
        recovered = 0
        reason = self.damage or "no footer"
        good_offset = 0
        finished = False
        while not finished:
            try:
                record = next(records)
                if isinstance(record, Chunk):
                    inner = sorted(
                        breakup_chunk(record),
                        key=lambda r: (1, r.log_time) if isinstance(r, Message) else (0, 0),
                    )
                else:
                    inner = [record]
            except StopIteration:
                finished = True
                break
            except Exception as err:  # cut record, bad length, failed decompression
                reason = f"{type(err).__name__} after byte {good_offset}"
                break
            good_offset = self.file.tell()
            for item in inner:
                if isinstance(item, Channel):
                    channels.add(item.id)
                elif isinstance(item, Message):
                    if item.channel_id not in channels:
                        continue
                    recovered += 1
                elif isinstance(item, Footer):
                    finished = True
                    continue
                yield item
        if finished and self.damage is None:
            return
        self.salvage = Salvage(self.path, recovered, good_offset, self.size, reason)
