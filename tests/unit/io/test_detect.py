"""Topic detection: roles by schema and content, ambiguity, user choices."""

from __future__ import annotations

from pathlib import Path

import pytest
from unit.io import logmaker as lm

from selftof.errors import InputError, UsageError
from selftof.io.detect import TopicChoice, detect_topics
from selftof.io.reader import open_log
from selftof.io.writer import LogWriter, camera_info_msg
from selftof.types import Intrinsics


def _write(path: Path, spec: lm.LogSpec, extra: list[tuple[str, object]] = ()) -> Path:
    """Write a log with extra (topic, message) pairs at the start."""
    with LogWriter(path) as writer:
        for topic, msg in extra:
            writer.write(topic, msg, lm.T0_NS)
        for t, topic, msg in lm.messages(spec):
            writer.write(topic, msg, t)
    return path


def test_roles_of_a_full_log(tmp_path: Path) -> None:
    spec = lm.LogSpec(frames=4, camera="jpeg", tof="image32", tof_info=True, gt=True)
    with open_log(lm.write_log(tmp_path / "a.mcap", spec)) as reader:
        found = detect_topics(reader)
    assert found.topic("camera") == lm.TOPICS["compressed"]
    assert found.topic("camera_info") == lm.TOPICS["camera_info"]
    assert found.topic("tof") == lm.TOPICS["tof_image"]
    assert found.topic("tof_info") == lm.TOPICS["tof_info"]
    assert found.topic("gt") == lm.TOPICS["gt"]
    found.require()
    look = found.look(lm.TOPICS["compressed"])
    assert look is not None and (look.width, look.height) == (160, 120)


def test_two_cameras_are_ambiguous_until_one_is_named(tmp_path: Path) -> None:
    spec = lm.LogSpec(frames=4)
    _, jpeg = lm.camera_msg(lm.LogSpec(camera="jpeg"), 0, lm.T0_NS)
    path = _write(tmp_path / "two.mcap", spec, [(lm.TOPICS["compressed"], jpeg)])
    with open_log(path) as reader:
        found = detect_topics(reader)
        with pytest.raises(UsageError) as info:
            found.require()
        message = str(info.value)
        assert lm.TOPICS["camera"] in message and lm.TOPICS["compressed"] in message
        assert "--camera-topic" in message
        chosen = detect_topics(reader, TopicChoice(camera=lm.TOPICS["compressed"]))
    chosen.require()
    assert chosen.topic("camera") == lm.TOPICS["compressed"]


def test_camera_info_is_matched_by_resolution_then_namespace(tmp_path: Path) -> None:
    other = camera_info_msg(lm.T0_NS, "x", Intrinsics(50.0, 50.0, 31.5, 23.5, 64, 48))
    same = camera_info_msg(lm.T0_NS, "x", lm.intrinsics())
    path = _write(
        tmp_path / "infos.mcap",
        lm.LogSpec(frames=4),
        [("/depth/camera_info", other), ("/camera/other/camera_info", same)],
    )
    with open_log(path) as reader:
        found = detect_topics(reader)
    # Two infos are 160x120 like the camera; the one in the camera's namespace wins.
    assert found.topic("camera_info") == lm.TOPICS["camera_info"]
    assert "camera_info" not in found.ambiguous


def test_named_topics_are_checked(tmp_path: Path) -> None:
    path = lm.write_log(tmp_path / "a.mcap", lm.LogSpec(frames=4, gt=True))
    with open_log(path) as reader:
        with pytest.raises(UsageError, match="no such topic"):
            detect_topics(reader, TopicChoice(tof="/nope"))
        with pytest.raises(UsageError, match="cannot be the tof"):
            detect_topics(reader, TopicChoice(tof=lm.TOPICS["camera_info"]))
        off = detect_topics(reader, TopicChoice(gt="none"))
    assert off.topic("gt") is None


def test_missing_roles_name_the_topics(shared_dir: Path) -> None:
    with open_log(shared_dir / "fixtures" / "rosbag2" / "mcap_talker") as reader:
        found = detect_topics(reader)
    with pytest.raises(InputError, match=r"no camera topic found .*/topic \(std_msgs/msg/String\)"):
        found.require()
    with pytest.raises(InputError, match="no ToF topic found"):
        found.require(("tof",))
