"""Describe a log: its topics, what plays each role, the camera, the ToF sensor and their sync."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from selftof.data.config import ToFConfig
from selftof.data.sync import OffsetStats, offset_stats, time_base
from selftof.io.decode import (
    decode_intrinsics,
    decode_tof,
    has_distortion,
    message_stamp_ns,
    tof_fov_from_intrinsics,
)
from selftof.io.detect import ROLES, Detection, TopicChoice, detect_topics
from selftof.io.errors import DecodeError
from selftof.io.reader import Salvage, TopicInfo, open_log
from selftof.types import Intrinsics, ProgressCallback

__all__ = ["LogReport", "TopicStats", "inspect_log"]

_NS_PER_S = 1e9
_ROLE_NAMES = {
    "camera": "camera",
    "camera_info": "camera info",
    "tof": "ToF",
    "tof_info": "ToF info",
    "gt": "ground truth",
    "pose": "pose",
}


@dataclass(frozen=True)
class TopicStats:
    """Counts and timing of one topic, from a full pass over the log."""

    info: TopicInfo
    count: int
    first_ns: int
    last_ns: int

    @property
    def rate_hz(self) -> float:
        """Return the mean message rate by log time (0 with fewer than two messages)."""
        span = self.last_ns - self.first_ns
        return (self.count - 1) * _NS_PER_S / span if self.count > 1 and span > 0 else 0.0


@dataclass(frozen=True)
class LogReport:
    """What `inspect_log` found."""

    path: Path
    topics: tuple[TopicStats, ...]
    detection: Detection
    intrinsics: Intrinsics | None
    distortion: bool
    tof_frames: int
    tof_grid: tuple[int, int] | None
    valid_ratio: float | None
    tof_fov_deg: tuple[float, float] | None
    offsets: OffsetStats | None
    unreadable: dict[str, int]
    salvaged: tuple[Salvage, ...]
    valid_status: tuple[int, ...]

    def to_text(self) -> str:
        """Return the report as a readable table and a few lines per role."""
        lines = [f"log: {self.path}"]
        if self.topics:
            first = min(t.first_ns for t in self.topics if t.count)
            last = max(t.last_ns for t in self.topics if t.count)
            lines[0] += f"  ({len(self.topics)} topics, {(last - first) / _NS_PER_S:.1f} s)"
        width = max([len("topic"), *(len(t.info.name) for t in self.topics)])
        swidth = max([len("schema"), *(len(t.info.schema) for t in self.topics)])
        lines.append(
            f"  {'topic':<{width}}  {'schema':<{swidth}}  {'count':>7}  {'rate Hz':>8}  role"
        )
        for t in self.topics:
            look = self.detection.look(t.info.name)
            role = ""
            if look is not None and look.role is not None:
                role = f"{_ROLE_NAMES[look.role]} ({look.detail})"
            elif look is not None and look.detail:
                role = f"- ({look.detail})"
            lines.append(
                f"  {t.info.name:<{width}}  {t.info.schema:<{swidth}}  {t.count:>7}  "
                f"{t.rate_hz:>8.2f}  {role}".rstrip()
            )
        lines.append("detected:")
        for role in ROLES:
            topic = self.detection.topic(role)
            name = _ROLE_NAMES[role]
            if role in self.detection.ambiguous:
                lines.append(f"  {name:<13} ambiguous: {self.detection.ambiguous[role]}")
                continue
            if topic is None:
                note = self.detection.notes.get(role)
                lines.append(f"  {name:<13} {'none: ' + note if note else 'none'}")
                continue
            lines.append(f"  {name:<13} {topic}  {self._role_detail(role, topic)}".rstrip())
        if self.offsets is not None:
            o = self.offsets
            lines.append(
                f"sync: ToF minus camera stamp: median {o.median_ns / 1e6:+.1f} ms, worst "
                f"{o.worst_ns / 1e6:+.1f} ms; {o.within}/{o.frames} camera frames have a ToF "
                f"frame within {o.tolerance_ns / 1e6:.1f} ms (half the ToF period)"
            )
        for topic, count in self.unreadable.items():
            lines.append(f"unreadable: {count} messages on {topic}")
        lines.extend(f"salvaged: {s.describe()}" for s in self.salvaged)
        return "\n".join(lines)

    def _role_detail(self, role: str, topic: str) -> str:
        look = self.detection.look(topic)
        detail = look.detail if look is not None else ""
        if role == "camera_info" and self.intrinsics is not None:
            k = self.intrinsics
            detail = (
                f"fx {k.fx:.1f} fy {k.fy:.1f} cx {k.cx:.1f} cy {k.cy:.1f} ({k.width}x{k.height})"
            )
            if self.distortion:
                detail += ", non-zero distortion (ignored)"
        if role == "tof":
            parts = [detail, f"{self.tof_frames} frames"]
            if self.valid_ratio is not None:
                status = ", ".join(map(str, self.valid_status))
                parts.append(f"{100 * self.valid_ratio:.1f}% zones valid (status in {{{status}}})")
            if self.tof_fov_deg is not None:
                parts.append(f"fov {self.tof_fov_deg[0]:.1f}x{self.tof_fov_deg[1]:.1f} deg")
            detail = ", ".join(parts)
        return detail


def inspect_log(
    path: str | os.PathLike[str],
    choice: TopicChoice | None = None,
    tof: ToFConfig | None = None,
    progress: ProgressCallback | None = None,
) -> LogReport:
    """Read a whole log once and describe it; works on any log, with or without a camera."""
    tof = tof or ToFConfig()
    valid_status = frozenset(tof.valid_status)
    path = Path(path)
    with open_log(path) as reader:
        detection = detect_topics(reader, choice)
        camera = None if "camera" in detection.ambiguous else detection.topic("camera")
        tof_topic = None if "tof" in detection.ambiguous else detection.topic("tof")
        intrinsics, distortion = None, False
        info_topic = detection.topic("camera_info")
        if info_topic and (first := reader.first(info_topic)) is not None:
            try:
                intrinsics, distortion = decode_intrinsics(first), has_distortion(first)
            except DecodeError:
                intrinsics = None
        infos = {t.name: t for t in reader.topics()}
        total = sum(t.count or 0 for t in infos.values()) or None
        counts: dict[str, list[int]] = {}
        camera_ns: list[int] = []
        camera_log_ns: list[int] = []
        tof_ns: list[int] = []
        tof_log_ns: list[int] = []
        valid_zones = 0
        zones = 0
        grid: tuple[int, int] | None = None
        fov: tuple[float, float] | None = None
        unreadable: dict[str, int] = {}
        for done, message in enumerate(reader.messages(), start=1):
            entry = counts.setdefault(message.topic, [0, message.log_time_ns, 0])
            entry[0] += 1
            entry[2] = message.log_time_ns
            if progress is not None:
                progress(done, total)
            if message.topic not in (camera, tof_topic):
                continue
            try:
                if message.topic == camera:
                    camera_ns.append(message_stamp_ns(message.decode()))
                    camera_log_ns.append(message.log_time_ns)
                    continue
                frame = decode_tof(message, valid_status, tof.max_range_m)
            except DecodeError:
                unreadable[message.topic] = unreadable.get(message.topic, 0) + 1
                continue
            tof_ns.append(frame.stamp_ns)
            tof_log_ns.append(message.log_time_ns)
            valid_zones += int(frame.valid.sum())
            zones += frame.valid.size
            grid = frame.grid
            fov = fov or frame.fov_deg
        tof_info = detection.topic("tof_info")
        if fov is None and tof_info and (first := reader.first(tof_info)) is not None:
            try:
                fov = tof_fov_from_intrinsics(decode_intrinsics(first))
            except DecodeError:
                fov = None
        salvaged = tuple(reader.salvaged)
    stats = tuple(
        TopicStats(info, *counts.get(name, [0, 0, 0])) for name, info in sorted(infos.items())
    )
    # Offsets on the clock ingest would pair by, with its tolerance (no --sync-tolerance-s here).
    base = time_base(camera_ns, tof_ns, tof_log_ns, None)
    offsets = offset_stats(
        base.time_ns(np.asarray(camera_ns, np.int64), np.asarray(camera_log_ns, np.int64)),
        base.time_ns(np.asarray(tof_ns, np.int64), np.asarray(tof_log_ns, np.int64)),
        base.tolerance_ns,
    )
    return LogReport(
        path,
        stats,
        detection,
        intrinsics,
        distortion,
        len(tof_ns),
        grid,
        valid_zones / zones if zones else None,
        fov,
        offsets,
        unreadable,
        salvaged,
        tuple(sorted(valid_status)),
    )
