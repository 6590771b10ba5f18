"""Find which topics of a log are the camera, its intrinsics, the ToF sensor and ground truth.

Topics are classified by schema and, for image messages, by what their first message holds: an
8x8 or 4x4 depth image (32FC1 / 16UC1) is a ToF sensor, a larger depth image is ground truth, a
colour / mono / Bayer / YUV image or a JPEG / PNG is a camera; a CameraInfo is the ToF's when its
size is a zone grid, else the camera's; a PoseStamped is a ground-truth camera pose. When two
topics fit a role the choice is left to the user (`TopicChoice`), except for camera infos, where
the one matching the camera's resolution and sharing its namespace wins, and for poses, which are
optional: of several pose topics the one sharing the camera's namespace or named as ground truth
is taken, else none (with a note saying so), since robot logs often carry poses of other things.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from selftof.errors import InputError, UsageError
from selftof.io.decode import (
    CAMERA_ENCODINGS,
    CAMERA_INFO_SCHEMAS,
    COMPRESSED_SCHEMAS,
    DEPTH_ENCODINGS,
    POSE_SCHEMAS,
    RAW_IMAGE_SCHEMAS,
    ZONES_SCHEMAS,
    canonical_schema,
    decode_intrinsics,
    image_shape,
)
from selftof.io.errors import DecodeError
from selftof.io.reader import LogMessage, LogReader, TopicInfo

__all__ = [
    "ROLES",
    "ZONE_GRIDS",
    "Detection",
    "Role",
    "TopicChoice",
    "TopicLook",
    "detect_topics",
    "sibling_topic",
]

Role = Literal["camera", "camera_info", "tof", "tof_info", "gt", "pose"]
ROLES: tuple[Role, ...] = ("camera", "camera_info", "tof", "tof_info", "gt", "pose")
# The largest zone grid of the multi-zone sensors (VL53L5CX / L7CX / L8CX: 8x8); a depth image
# this small is a ToF sensor, a larger one a depth camera or ground truth.
MAX_ZONE_GRID = 8
ZONE_GRIDS: tuple[tuple[int, int], ...] = ((8, 8), (4, 4))
"""The zone grids (width, height) of the sensors selftof reads as ToF images (8x8 and 4x4)."""
_OPTION = {
    "camera": "--camera-topic",
    "camera_info": "--camera-info-topic",
    "tof": "--tof-topic",
    "tof_info": "--tof-info-topic",
    "gt": "--gt-topic",
    "pose": "--pose-topic",
}
_ROLE_SCHEMAS = {
    "camera": RAW_IMAGE_SCHEMAS | COMPRESSED_SCHEMAS,
    "camera_info": CAMERA_INFO_SCHEMAS,
    "tof": ZONES_SCHEMAS | RAW_IMAGE_SCHEMAS,
    "tof_info": CAMERA_INFO_SCHEMAS,
    "gt": RAW_IMAGE_SCHEMAS,
    "pose": POSE_SCHEMAS,
}
NONE = "none"
"""The topic name that turns an optional role off (`--gt-topic none`)."""


@dataclass(frozen=True)
class TopicChoice:
    """Topics the user names for each role; None lets detection choose, "none" turns it off."""

    camera: str | None = None
    """Camera images (sensor_msgs Image / CompressedImage, Foxglove RawImage / CompressedImage)."""
    camera_info: str | None = None
    """Camera intrinsics (CameraInfo or Foxglove CameraCalibration)."""
    tof: str | None = None
    """ToF zones (selftof_msgs/ToFZones, or an 8x8 / 4x4 32FC1 / 16UC1 image)."""
    tof_info: str | None = None
    """CameraInfo of a ToF image topic, giving its field of view."""
    gt: str | None = None
    """Ground-truth depth images (32FC1 m / 16UC1 mm), kept for evaluation."""
    pose: str | None = None
    """Ground-truth camera poses (geometry_msgs/PoseStamped of the camera optical frame in a
    world frame), kept for pose evaluation."""


@dataclass(frozen=True)
class TopicLook:
    """What one topic looks like: the role it could play and a short description."""

    topic: TopicInfo
    role: Role | None
    detail: str
    width: int = 0
    height: int = 0
    first: LogMessage | None = field(default=None, repr=False, compare=False)
    """The topic's first message (None for topics of no known kind)."""


@dataclass(frozen=True)
class Detection:
    """The topics chosen for each role, the candidates, and what is ambiguous."""

    looks: tuple[TopicLook, ...]
    chosen: dict[str, str | None]
    candidates: dict[str, tuple[str, ...]]
    ambiguous: dict[str, str] = field(default_factory=dict)
    """Role -> one-line message for roles with several fitting topics."""
    notes: dict[str, str] = field(default_factory=dict)
    """Role -> one-line message for optional roles left out although topics fit (no error)."""

    def topic(self, role: Role) -> str | None:
        """Return the topic chosen for `role`, or None."""
        return self.chosen.get(role)

    def look(self, topic: str | None) -> TopicLook | None:
        """Return what `topic` looks like."""
        return _find(self.looks, topic)

    def listing(self) -> str:
        """Return the log's topics as `name (schema)`, comma separated."""
        return ", ".join(f"{x.topic.name} ({x.topic.schema})" for x in self.looks) or "none"

    def require(self, roles: tuple[Role, ...] = ("camera", "tof")) -> None:
        """Raise UsageError for an ambiguous role, InputError for a missing required one."""
        for role in ROLES:
            if role in self.ambiguous:
                raise UsageError(self.ambiguous[role])
        for role in roles:
            if self.chosen.get(role) is None:
                what = {"camera": "camera", "tof": "ToF", "camera_info": "camera info"}.get(
                    role, role
                )
                unusable = [
                    f"{x.topic.name} holds {x.detail}"
                    for x in self.looks
                    if x.role is None and x.detail.endswith(")") and x.first is not None
                ]
                why = f"; {'; '.join(unusable)}" if unusable else ""
                raise InputError(
                    f"no {what} topic found (name one with {_OPTION[role]}){why}; "
                    f"topics: {self.listing()}"
                )


_KNOWN = RAW_IMAGE_SCHEMAS | COMPRESSED_SCHEMAS | CAMERA_INFO_SCHEMAS | ZONES_SCHEMAS | POSE_SCHEMAS
# Names that mark a pose topic as ground truth when a log has several.
_GROUND_TRUTH_WORDS = ("ground_truth", "groundtruth", "gt")


def _look(info: TopicInfo, first: LogMessage | None) -> TopicLook:
    """Classify one topic from its schema and first message."""
    kind = canonical_schema(info.schema)
    if kind not in _KNOWN:
        return TopicLook(info, None, "")
    if first is None:
        return TopicLook(info, None, "no messages")
    try:
        if kind in ZONES_SCHEMAS:
            msg = first.decode()
            rows, cols = int(msg.rows), int(msg.cols)
            return TopicLook(info, "tof", f"{rows}x{cols} zones", cols, rows, first)
        if kind in POSE_SCHEMAS:
            frame = getattr(getattr(first.decode(), "header", None), "frame_id", "")
            return TopicLook(info, "pose", f"pose in {frame or 'an unnamed frame'}", first=first)
        if kind in CAMERA_INFO_SCHEMAS:
            k = decode_intrinsics(first)
            role: Role = "tof_info" if max(k.width, k.height) <= MAX_ZONE_GRID else "camera_info"
            return TopicLook(info, role, f"{k.width}x{k.height}", k.width, k.height, first)
        shape = image_shape(first)
    except DecodeError as err:
        guess: Role | None = "camera" if kind in COMPRESSED_SCHEMAS else None
        return TopicLook(info, guess, f"first message unreadable: {err}", first=first)
    size = f"{shape.encoding} {shape.width}x{shape.height}"
    if kind in COMPRESSED_SCHEMAS or shape.encoding in CAMERA_ENCODINGS:
        return TopicLook(info, "camera", size, shape.width, shape.height, first)
    if shape.encoding in DEPTH_ENCODINGS:
        if (shape.width, shape.height) in ZONE_GRIDS:
            return TopicLook(info, "tof", size, shape.width, shape.height, first)
        if max(shape.width, shape.height) <= MAX_ZONE_GRID:
            detail = f"{size} (a zone grid other than 8x8 or 4x4)"
            return TopicLook(info, None, detail, shape.width, shape.height, first)
        return TopicLook(info, "gt", size, shape.width, shape.height, first)
    return TopicLook(info, None, f"{size} (unsupported encoding)", first=first)


_IMAGE_ROLES: dict[str, str] = {
    "camera": "are not camera images (colour, mono, Bayer, YUV, JPEG or PNG)",
    "tof": "are not ToF zones (an 8x8 or 4x4 32FC1 / 16UC1 image, or a zones message)",
    "gt": "are not depth images (32FC1 metres or 16UC1 millimetres)",
}
"""Roles whose named topic must hold images of their kind, and what to say when it does not."""


def _fits(look: TopicLook, role: str) -> bool:
    """Return whether a topic's first message fits `role` (or tells nothing: none, unreadable)."""
    if look.first is None or look.detail.startswith("first message unreadable"):
        return True
    if role == "gt":
        return look.role in ("gt", "tof")
    return look.role == role


def sibling_topic(topic: str, name: str) -> str:
    """Return the topic `name` in the namespace of `topic`.

    `/selftof/depth` -> `/selftof/name`, `/depth` -> `/name`, `depth` -> `name`: where enhance
    writes the depth's camera info and points, and where view looks for them.
    """
    head, _, _ = topic.rpartition("/")
    return f"{head}/{name}" if head or topic.startswith("/") else name


def _segments(topic: str) -> list[str]:
    return [s for s in topic.split("/") if s]


def _shared(a: str, b: str) -> int:
    """Return how many leading name segments two topics share."""
    n = 0
    for x, y in zip(_segments(a), _segments(b), strict=False):
        if x != y:
            break
        n += 1
    return n


def _closest(names: list[str], anchor: str | None) -> list[str]:
    """Return the names sharing the most leading segments with `anchor` (all when None)."""
    if anchor is None or len(names) < 2:
        return names
    best = max(_shared(n, anchor) for n in names)
    return [n for n in names if _shared(n, anchor) == best]


def detect_topics(reader: LogReader, choice: TopicChoice | None = None) -> Detection:
    """Classify a log's topics and choose one for each role (named topics win)."""
    choice = choice or TopicChoice()
    topics = reader.topics()
    by_name = {t.name: t for t in topics}
    firsts = reader.firsts([t.name for t in topics if canonical_schema(t.schema) in _KNOWN])
    looks = tuple(_look(t, firsts.get(t.name)) for t in topics)
    candidates: dict[str, list[str]] = {r: [] for r in ROLES}
    for look in looks:
        if look.role is not None:
            candidates[look.role].append(look.topic.name)

    chosen: dict[str, str | None] = {}
    ambiguous: dict[str, str] = {}
    listing = ", ".join(f"{t.name} ({t.schema})" for t in topics) or "none"

    def named(role: Role) -> bool:
        """Apply the user's choice for `role`; return whether there was one."""
        name = getattr(choice, role)
        if name is None:
            return False
        if name == NONE:
            chosen[role] = None
            return True
        info = by_name.get(name)
        if info is None:
            raise UsageError(f"{_OPTION[role]} {name}: no such topic; topics: {listing}")
        if canonical_schema(info.schema) not in _ROLE_SCHEMAS[role]:
            raise UsageError(f"{_OPTION[role]} {name}: a {info.schema} topic cannot be the {role}")
        look = _find(looks, name)
        if look is not None and role in _IMAGE_ROLES and not _fits(look, role):
            raise UsageError(f"{_OPTION[role]} {name}: {look.detail} images {_IMAGE_ROLES[role]}")
        chosen[role] = name
        return True

    def pick(role: Role, names: list[str]) -> None:
        if len(names) == 1:
            chosen[role] = names[0]
            return
        chosen[role] = None
        if len(names) > 1:
            described = ", ".join(
                f"{n} ({look.detail})" for n in names if (look := _find(looks, n)) is not None
            )
            ambiguous[role] = (
                f"{len(names)} topics could be the {role.replace('_', ' ')}: {described}; "
                f"choose one with {_OPTION[role]}"
            )

    for role in ("camera", "tof", "gt"):
        if not named(role):
            pick(role, candidates[role])
    if not named("camera_info"):
        infos = candidates["camera_info"]
        camera = _find(looks, chosen.get("camera"))
        if camera is not None and camera.width:
            same_size = [
                n
                for n in infos
                if (x := _find(looks, n)) and (x.width, x.height) == (camera.width, camera.height)
            ]
            infos = same_size or infos
        pick("camera_info", _closest(infos, chosen.get("camera")))
    if not named("tof_info"):
        tof = _find(looks, chosen.get("tof"))
        if tof is not None and canonical_schema(tof.topic.schema) in RAW_IMAGE_SCHEMAS:
            pick("tof_info", _closest(candidates["tof_info"], tof.topic.name))
        else:
            chosen["tof_info"] = None
    notes: dict[str, str] = {}
    if not named("pose"):
        poses = _ground_truth_first(candidates["pose"])
        poses = _closest(poses, chosen.get("camera")) if len(poses) > 1 else poses
        chosen["pose"] = poses[0] if len(poses) == 1 else None
        if len(poses) > 1:
            notes["pose"] = (
                f"{len(poses)} pose topics ({', '.join(poses)}) and none is clearly the "
                f"camera's: poses left out; name one with {_OPTION['pose']}"
            )
    return Detection(looks, chosen, {r: tuple(v) for r, v in candidates.items()}, ambiguous, notes)


def _ground_truth_first(names: list[str]) -> list[str]:
    """Return the names with a ground-truth segment (`/ground_truth/pose`, `/gt/pose`,
    `/gt_pose`), if any; else all of them."""

    def marked(segment: str) -> bool:
        words = segment.lower().split("_")
        return "ground_truth" in segment.lower() or any(w in _GROUND_TRUTH_WORDS for w in words)

    hits = [n for n in names if any(marked(s) for s in _segments(n))]
    return hits or names


def _find(looks: tuple[TopicLook, ...], name: str | None) -> TopicLook | None:
    return next((x for x in looks if x.topic.name == name), None) if name else None
