"""Plan a log for reading: its topics chosen, its intrinsics, ToF grid and field of view read,
its zone layout built (`plan_log`), as ingest, enhance and evaluate read a log alike."""

from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass
from pathlib import Path

from selftof.data.config import IngestConfig
from selftof.data.layout import ZoneLayout, make_layout
from selftof.errors import InputError, UsageError
from selftof.io.decode import (
    decode_camera,
    decode_intrinsics,
    decode_tof,
    has_distortion,
    tof_fov_from_intrinsics,
)
from selftof.io.detect import Detection, detect_topics
from selftof.io.errors import DecodeError
from selftof.io.reader import LogMessage, LogReader
from selftof.types import Intrinsics, ToFFrame

__all__ = ["LogPlan", "plan_log", "try_decode_tof"]

log = logging.getLogger(__name__)

_ASPECT_TOLERANCE = 0.01
"""Camera info and images may disagree in size when a driver publishes binned or resized
images; the same aspect ratio within this tolerance lets the intrinsics be scaled to fit."""


@dataclass
class LogPlan:
    """One log, opened, with its topics chosen and its geometry settled."""

    path: Path
    reader: LogReader
    detection: Detection
    layout: ZoneLayout
    k_source: Intrinsics
    k_model: Intrinsics
    tof_fov_deg: tuple[float, float] | None
    total: int | None


def _camera_size(
    path: Path, reader: LogReader, detection: Detection, camera: str
) -> tuple[int, int]:
    """Return the camera's (width, height), from detection or the first readable frame."""
    look = detection.look(camera)
    if look is not None and look.width:
        return look.width, look.height
    for message in reader.messages([camera]):
        with contextlib.suppress(DecodeError):
            height, width = decode_camera(message).image_rgb.shape[:2]
            return int(width), int(height)
    raise InputError(f"{path}: no readable camera frame on {camera}")


def _fit_intrinsics(k: Intrinsics, width: int, height: int, where: str) -> Intrinsics:
    """Return `k` for images of `width` x `height` (scaled when only the size differs)."""
    if (k.width, k.height) == (width, height):
        return k
    if abs(k.width / k.height - width / height) > _ASPECT_TOLERANCE * width / height:
        raise InputError(
            f"{where}: camera info is for {k.width}x{k.height} images, the camera sends "
            f"{width}x{height}"
        )
    log.warning(
        "%s: camera info is for %dx%d, images are %dx%d; scaling the intrinsics",
        where,
        k.width,
        k.height,
        width,
        height,
    )
    return k.resize(width, height)


def plan_log(path: Path, reader: LogReader, cfg: IngestConfig) -> LogPlan:
    """Choose a log's topics; read its intrinsics, ToF grid and field of view; build the layout."""
    detection = detect_topics(reader, cfg.topics)
    detection.require(("camera", "tof"))
    camera, tof = detection.topic("camera"), detection.topic("tof")
    assert camera is not None and tof is not None
    width, height = _camera_size(path, reader, detection, camera)
    if cfg.intrinsics is not None:
        fx, fy, cx, cy = cfg.intrinsics
        k = Intrinsics(fx, fy, cx, cy, width, height)
        problem = k.problem()
        if problem is not None:
            raise UsageError(f"--intrinsics {fx:g},{fy:g},{cx:g},{cy:g}: {problem}")
    else:
        info_topic = detection.topic("camera_info")
        info_look = detection.look(info_topic)
        first_info = info_look.first if info_look is not None else None
        if first_info is None:
            raise UsageError(
                f"{path}: no camera info topic for {camera}; pass --intrinsics fx,fy,cx,cy "
                f"or --camera-info-topic; topics: {detection.listing()}"
            )
        k = _fit_intrinsics(decode_intrinsics(first_info), width, height, str(path))
        problem = k.problem()
        if problem is not None:
            raise InputError(
                f"{path}: the camera info on {info_topic} describes no camera ({problem}); "
                "pass --intrinsics fx,fy,cx,cy"
            )
        if has_distortion(first_info):
            log.warning(
                "%s: %s has non-zero distortion; images are used as they are (pinhole)",
                path,
                info_topic,
            )
    tof_look = detection.look(tof)
    first_tof = try_decode_tof(tof_look.first, cfg) if tof_look and tof_look.first else None
    if first_tof is None:  # the first message is unreadable: take the first good one
        first_tof = next(
            (z for m in reader.messages([tof]) if (z := try_decode_tof(m, cfg)) is not None),
            None,
        )
    if first_tof is None:
        raise InputError(f"{path}: ToF topic {tof} has no readable messages")
    fov = first_tof.fov_deg
    tof_info = detection.topic("tof_info")
    tof_info_look = detection.look(tof_info)
    if fov is None and tof_info_look is not None and tof_info_look.first is not None:
        fov = tof_fov_from_intrinsics(decode_intrinsics(tof_info_look.first))
    layout = make_layout(cfg.layout, k, first_tof.grid, fov)
    counts = {t.name: t.count for t in reader.topics()}
    optional = (detection.topic("gt"), detection.topic("pose"))
    known = [counts.get(t) for t in (camera, tof, *optional) if t]
    total = None if any(c is None for c in known) else sum(c or 0 for c in known)
    return LogPlan(path, reader, detection, layout, k, layout.intrinsics(k), fov, total)


def try_decode_tof(message: LogMessage, cfg: IngestConfig) -> ToFFrame | None:
    """Return the decoded ToF frame (zone validity by `cfg.tof`), or None for an unreadable
    message."""
    try:
        return decode_tof(message, frozenset(cfg.tof.valid_status), cfg.tof.max_range_m)
    except DecodeError as err:
        log.debug("skipping a ToF message: %s", err)
        return None
