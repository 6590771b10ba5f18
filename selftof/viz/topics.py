"""The topics a recording is made from: found as `ingest` finds them, the enhanced depth taken
out of the ground-truth and camera-info roles, and the ground-truth pose."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from selftof.errors import UsageError
from selftof.io.decode import canonical_schema
from selftof.io.detect import NONE, Role, TopicChoice, detect_topics, sibling_topic
from selftof.io.reader import LogReader

__all__ = ["ENHANCED_DEPTH_TOPIC", "GT_POSE_TOPIC", "ViewTopics", "find_view_topics"]

ENHANCED_DEPTH_TOPIC = "/selftof/depth"
GT_POSE_TOPIC = "/ground_truth/pose"
POSE_SCHEMA = "geometry_msgs/PoseStamped"


@dataclass(frozen=True)
class ViewTopics:
    """The topics a recording is made from; None where the log has none."""

    camera: str
    camera_info: str | None = None
    tof: str | None = None
    tof_info: str | None = None
    gt: str | None = None
    pose: str | None = None
    depth: str | None = None
    """Enhanced depth."""
    depth_info: str | None = None
    """Intrinsics of the enhanced depth."""

    def names(self) -> list[str]:
        """Return every topic used."""
        return [t for t in vars(self).values() if t is not None]


def find_view_topics(
    reader: LogReader,
    choice: TopicChoice | None = None,
    pose_topic: str | None = None,
    depth_topic: str = ENHANCED_DEPTH_TOPIC,
) -> ViewTopics:
    """Choose the topics to show: the camera (required) and whatever else the log has.

    `depth_topic` is the enhanced depth (`enhance`'s), its CameraInfo `camera_info` beside it;
    "none" leaves them out.
    """
    choice = choice or TopicChoice()
    by_name = {t.name: t for t in reader.topics()}
    depth_info = sibling_topic(depth_topic, "camera_info")
    if depth_topic != NONE and depth_topic not in by_name and depth_topic != ENHANCED_DEPTH_TOPIC:
        raise UsageError(f"--depth-topic {depth_topic}: no such topic")
    enhanced = {depth_topic, depth_info} & set(by_name) if depth_topic != NONE else set()
    detection = detect_topics(reader, choice)
    # Detection sees the enhanced depth as one more ground-truth depth image and its camera info
    # as one more camera info: take them out of those roles.
    fixed: dict[str, str] = {}
    roles: tuple[tuple[Role, str | None], ...] = (
        ("gt", choice.gt),
        ("camera_info", choice.camera_info),
    )
    for role, name in roles:
        chosen = detection.topic(role)
        if name is not None or not enhanced:
            continue
        if role not in detection.ambiguous and chosen not in enhanced:
            continue
        rest = [c for c in detection.candidates[role] if c not in enhanced]
        if len(rest) <= 1:
            fixed[role] = rest[0] if rest else NONE
    if fixed:
        detection = detect_topics(reader, replace(choice, **fixed))
    detection.require(("camera",))
    camera = detection.topic("camera")
    assert camera is not None  # require() raised otherwise
    return ViewTopics(
        camera=camera,
        camera_info=detection.topic("camera_info"),
        tof=detection.topic("tof"),
        tof_info=detection.topic("tof_info"),
        gt=detection.topic("gt"),
        pose=_pose_topic(by_name, pose_topic),
        depth=depth_topic if depth_topic in enhanced else None,
        depth_info=depth_info if depth_info in enhanced else None,
    )


def _pose_topic(by_name: dict[str, Any], named: str | None) -> str | None:
    """Return the ground-truth pose topic: the named one, the agreed one, or the only one."""
    poses = sorted(n for n, t in by_name.items() if canonical_schema(t.schema) == POSE_SCHEMA)
    if named == NONE:
        return None
    if named is not None:
        if named not in poses:
            raise UsageError(
                f"--pose-topic {named}: no PoseStamped topic of that name; "
                f"PoseStamped topics: {', '.join(poses) or 'none'}"
            )
        return named
    if GT_POSE_TOPIC in poses:
        return GT_POSE_TOPIC
    return poses[0] if len(poses) == 1 else None
