"""One reader over MCAP files, ROS 2 bags and ROS 1 bags."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from unit.io import logmaker as lm

from selftof.io.errors import DecodeError, LogError
from selftof.io.reader import open_log

SPEC = lm.LogSpec(frames=8)


@pytest.mark.parametrize(("fmt", "name"), [("mcap", "x.mcap"), ("sqlite3", "x"), ("ros1", "x.bag")])
def test_every_format_reads_back_in_time_order(tmp_path: Path, fmt: str, name: str) -> None:
    path = lm.write_log(tmp_path / name, SPEC, fmt)
    with open_log(path) as reader:
        topics = {t.name: t for t in reader.topics()}
        assert topics[lm.TOPICS["camera"]].count == 8
        assert topics[lm.TOPICS["zones"]].count == 4
        assert topics[lm.TOPICS["zones"]].schema.replace("/msg/", "/") == "selftof_msgs/ToFZones"
        times = [m.log_time_ns for m in reader.messages()]
        assert times == sorted(times) and len(times) == 8 + 8 + 4
        zones = reader.first(lm.TOPICS["zones"])
        assert zones is not None
        msg = zones.decode()
        np.testing.assert_array_equal(
            np.asarray(msg.distance_mm).reshape(8, 8), np.round(lm.zone_depth_m(0) * 1000)
        )


def test_messages_filters_topics(tmp_path: Path) -> None:
    path = lm.write_log(tmp_path / "x.mcap", SPEC)
    with open_log(path) as reader:
        assert {m.topic for m in reader.messages([lm.TOPICS["zones"]])} == {lm.TOPICS["zones"]}
        assert list(reader.messages([])) == []
        assert reader.first("/nothing") is None


def test_ros1_profile_mcap_decodes_through_rosbags(tmp_path: Path) -> None:
    path = lm.write_ros1_mcap(tmp_path / "r1.mcap", SPEC)
    with open_log(path) as reader:
        info = reader.first(lm.TOPICS["camera_info"])
        assert info is not None
        np.testing.assert_allclose(np.asarray(info.decode().K).reshape(3, 3), lm.intrinsics().K)


def test_truncated_mcap_salvages_complete_chunks(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    full = lm.write_chunked_mcap(tmp_path / "x.mcap", lm.LogSpec(frames=30), chunk_bytes=32_000)
    cut = lm.cut(full, 0.6)
    with open_log(full) as reader:
        total = sum(1 for _ in reader.messages())
    with caplog.at_level(logging.WARNING, logger="selftof"), open_log(cut) as reader:
        recovered = [m for m in reader.messages()]
        (salvage,) = reader.salvaged
    assert 0.4 * total < len(recovered) < 0.65 * total
    assert salvage.messages == len(recovered)
    # A chunk of 32 kB or less was lost at the cut.
    assert salvage.file_size - salvage.bytes_read <= 32_000 * 1.1
    assert "truncated or unfinished" in caplog.text and "recovered" in caplog.text
    # Every salvaged message is whole: it decodes.
    for m in recovered:
        m.decode()


def test_mcap_without_summary_is_read_by_scanning(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "nosummary.mcap"
    with path.open("wb") as f:
        writer = Writer(f, use_summary_offsets=False, use_statistics=False, repeat_channels=False)
        writer.start(profile="", library="t")
        schema = writer.register_schema("foxglove.Log", "jsonschema", b"{}")
        channel = writer.register_channel("/log", "json", schema)
        for i in range(3):
            writer.add_message(channel, log_time=i, data=b'{"message": "hi"}', publish_time=i)
        writer.finish()
    with open_log(path) as reader:
        (info,) = reader.topics()
        assert (info.name, info.count, info.encoding) == ("/log", 3, "json")
        assert [m.decode().message for m in reader.messages()] == ["hi"] * 3
        assert reader.salvaged == []


def test_unsupported_encoding_fails_on_decode_only(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "flat.mcap"
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="t")
        schema = writer.register_schema("x.Y", "flatbuffer", b"")
        channel = writer.register_channel("/y", "flatbuffer", schema)
        writer.add_message(channel, log_time=1, data=b"\x00", publish_time=1)
        writer.finish()
    with open_log(path) as reader:
        (message,) = list(reader.messages())
        with pytest.raises(DecodeError, match="unsupported"):
            message.decode()


def test_bag_folder_is_read_through_its_storage_files(shared_dir: Path) -> None:
    # The folder's metadata.yaml QoS disagrees with the file: rosbags' folder reader yields
    # nothing there (what this test checks); the storage file holds all 20 messages.
    for name in ("mcap_talker", "sqlite3_talker"):
        with open_log(shared_dir / "fixtures" / "rosbag2" / name) as reader:
            assert sum(1 for _ in reader.messages()) == 20
            assert {t.name for t in reader.topics()} >= {"/topic", "/rosout"}


def test_split_files_without_metadata_merge_in_time_order(shared_dir: Path) -> None:
    with open_log(shared_dir / "fixtures" / "rosbag2" / "mcap_multiple_files_no_metadata") as r:
        times = [m.log_time_ns for m in r.messages()]
        (chatter,) = r.topics()
    assert len(times) == chatter.count == 1324 + 1324 + 529
    assert times == sorted(times)


def test_not_a_log_and_missing_path_are_log_errors(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a log at all")
    with pytest.raises(LogError, match="not an MCAP file"):
        open_log(junk)
    with pytest.raises(LogError, match="does not exist"):
        open_log(tmp_path / "missing.mcap")
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogError, match="holds no"):
        open_log(tmp_path / "empty")
