"""The log writer: round trips per format, atomic output, raw MCAP records."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from selftof.errors import UsageError
from selftof.io.msgdefs import typestore
from selftof.io.writer import (
    LogWriter,
    camera_info_msg,
    compressed_image_msg,
    header_msg,
    image_msg,
    pose_stamped_msg,
)
from selftof.types import Intrinsics

K = Intrinsics(fx=50.0, fy=51.0, cx=15.5, cy=11.5, width=32, height=24)
START_NS = 1_700_000_000_123_456_789


def _zones(stamp_ns: int) -> Any:
    types = typestore().types
    return types["selftof_msgs/msg/ToFZones"](
        header=header_msg(stamp_ns, "tof_optical_frame"),
        rows=8,
        cols=8,
        fov_x_deg=45.0,
        fov_y_deg=45.0,
        distance_mm=np.arange(64, dtype=np.int16) * 7,
        range_sigma_mm=np.full(64, 11, np.uint16),
        target_status=np.full(64, 5, np.uint8),
    )


def _rgb(i: int) -> np.ndarray:
    return ((np.arange(24 * 32 * 3).reshape(24, 32, 3) + i) % 256).astype(np.uint8)


def _write_session(path: Path, fmt: str, frames: int = 3, **kwargs: Any) -> None:
    with LogWriter(path, fmt, **kwargs) as log:
        for i in range(frames):
            t = START_NS + i * 33_333_333
            log.write("/camera/color/image_raw", image_msg(t, "cam", _rgb(i), "rgb8"), t)
            log.write("/camera/color/camera_info", camera_info_msg(t, "cam", K), t)
            depth = np.full((24, 32), 1.5 + i, np.float32)
            depth[0, 0] = np.nan
            log.write("/ground_truth/depth", image_msg(t, "cam", depth, "32FC1"), t)
            log.write(
                "/ground_truth/pose", pose_stamped_msg(t, "world", [1, 2, i], [0, 0, 0, 1]), t
            )
            log.write("/tof/zones", _zones(t + 5), t + 5)


def _read_all(path: Path) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    with AnyReader([path], default_typestore=typestore()) as reader:
        for conn, stamp_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp_ns, reader.deserialize(raw, conn.msgtype)))
    return out


@pytest.mark.parametrize(("fmt", "name"), [("mcap", "s.mcap"), ("sqlite3", "s"), ("ros1", "s.bag")])
def test_round_trip_through_rosbags(tmp_path: Path, fmt: str, name: str) -> None:
    path = tmp_path / name
    _write_session(path, fmt)
    assert [p.name for p in tmp_path.iterdir()] == [name]  # no temporary left behind
    topics = _read_all(path)
    assert {k: len(v) for k, v in topics.items()} == {
        "/camera/color/image_raw": 3,
        "/camera/color/camera_info": 3,
        "/ground_truth/depth": 3,
        "/ground_truth/pose": 3,
        "/tof/zones": 3,
    }
    stamp, img = topics["/camera/color/image_raw"][1]
    assert stamp == START_NS + 33_333_333
    assert (img.header.stamp.sec, img.header.stamp.nanosec) == divmod(stamp, 1_000_000_000)
    assert img.encoding == "rgb8" and img.step == 96
    np.testing.assert_array_equal(np.asarray(img.data).reshape(24, 32, 3), _rgb(1))
    _, depth = topics["/ground_truth/depth"][2]
    pixels = np.frombuffer(np.asarray(depth.data).tobytes(), "<f4").reshape(24, 32)
    assert np.isnan(pixels[0, 0]) and pixels[5, 5] == np.float32(3.5)
    _, info = topics["/camera/color/camera_info"][0]
    k = info.K if fmt == "ros1" else info.k  # ROS 1 spells it uppercase
    np.testing.assert_array_equal(np.asarray(k).reshape(3, 3), K.K)
    assert info.distortion_model == "plumb_bob"
    _, pose = topics["/ground_truth/pose"][2]
    assert (pose.pose.position.z, pose.pose.orientation.w, pose.header.frame_id) == (2, 1, "world")
    stamp, zones = topics["/tof/zones"][0]
    assert stamp == START_NS + 5
    np.testing.assert_array_equal(zones.distance_mm, np.arange(64, dtype=np.int16) * 7)
    assert zones.distance_mm.dtype == np.int16 and zones.rows == 8


def test_mcap_decodes_with_the_plain_mcap_reader(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    _write_session(path, "mcap")
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        decoded = list(
            reader.iter_decoded_messages(topics=["/tof/zones", "/camera/color/camera_info"])
        )
    assert len(decoded) == 6
    info = next(m for _, c, _, m in decoded if c.topic == "/camera/color/camera_info")
    assert list(info.k) == list(K.K.reshape(-1))
    zones = next(m for _, c, _, m in decoded if c.topic == "/tof/zones")
    assert list(zones.target_status) == [5] * 64


def test_equal_content_gives_equal_bytes(tmp_path: Path) -> None:
    _write_session(tmp_path / "a.mcap", "mcap")
    _write_session(tmp_path / "b.mcap", "mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


@pytest.mark.parametrize(("fmt", "name"), [("mcap", "s.mcap"), ("sqlite3", "s")])
def test_error_inside_the_block_leaves_nothing_and_keeps_old_output(
    tmp_path: Path, fmt: str, name: str
) -> None:
    path = tmp_path / name
    with pytest.raises(RuntimeError), LogWriter(path, fmt) as log:
        log.write("/p", pose_stamped_msg(1, "world", [0, 0, 0], [0, 0, 0, 1]), 1)
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []
    _write_session(path, fmt, frames=1)
    with pytest.raises(KeyboardInterrupt), LogWriter(path, fmt, overwrite=True):
        raise KeyboardInterrupt
    assert len(_read_all(path)["/tof/zones"]) == 1  # the old log is untouched
    assert [p.name for p in tmp_path.iterdir()] == [name]


@pytest.mark.parametrize(("fmt", "name"), [("mcap", "s.mcap"), ("sqlite3", "s"), ("ros1", "s.bag")])
def test_existing_output_needs_overwrite(tmp_path: Path, fmt: str, name: str) -> None:
    path = tmp_path / name
    _write_session(path, fmt, frames=1)
    with pytest.raises(UsageError, match="already exists"):
        _write_session(path, fmt, frames=2)
    _write_session(path, fmt, frames=2, overwrite=True)
    assert len(_read_all(path)["/tof/zones"]) == 2
    assert [p.name for p in tmp_path.iterdir()] == [name]


def test_raw_channels_metadata_and_attachments(tmp_path: Path) -> None:
    path = tmp_path / "raw.mcap"
    text, _ = typestore().generate_msgdef("geometry_msgs/msg/PoseStamped", ros_version=2)
    msg = pose_stamped_msg(7, "world", [1, 2, 3], [0, 0, 0, 1])
    raw = bytes(typestore().serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
    with LogWriter(path, "mcap") as log:
        schema = log.register_schema("geometry_msgs/msg/PoseStamped", "ros2msg", text.encode())
        channel = log.register_channel("/copied", "cdr", schema, {"origin": "test"})
        log.write_raw(channel, raw, log_time_ns=7, publish_time_ns=6, sequence=42)
        log.write("/typed", compressed_image_msg(8, "cam", b"\xff\xd8jpeg"), 8)
        log.add_metadata("session", {"seed": "3"})
        log.add_attachment("notes.txt", "text/plain", b"hello", log_time_ns=9)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        messages = list(reader.iter_decoded_messages())
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = [(a.name, a.data) for a in reader.iter_attachments()]
    (_, channel_rec, message, decoded) = messages[0]
    assert channel_rec.metadata == {"origin": "test"}
    assert (message.log_time, message.publish_time, message.sequence) == (7, 6, 42)
    assert decoded.pose.position.y == 2
    assert bytes(messages[1][3].data) == b"\xff\xd8jpeg"
    assert metadata == {"session": {"seed": "3"}}
    assert attachments == [("notes.txt", b"hello")]


def test_misuse_is_a_usage_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="unknown log format"):
        LogWriter(tmp_path / "x", "hdf5")
    with LogWriter(tmp_path / "x", "sqlite3") as log:
        with pytest.raises(UsageError, match="need mcap"):
            log.add_metadata("a", {})
        log.write("/p", pose_stamped_msg(1, "world", [0, 0, 0], [0, 0, 0, 1]), 1)
        with pytest.raises(UsageError, match="carries"):
            log.write("/p", header_msg(1, "x"), 2)
    with pytest.raises(UsageError, match="not open"):
        LogWriter(tmp_path / "y.mcap").write("/p", header_msg(1, "x"), 1)
    with pytest.raises(UsageError, match="rgb8"):
        image_msg(0, "cam", np.zeros((4, 4), np.uint8), "rgb8")
