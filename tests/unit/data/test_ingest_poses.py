"""Ground-truth camera poses: found, decoded, paired with their frames, stored optionally."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from unit.io import logmaker as lm

from selftof.data.config import IngestConfig, TripletConfig
from selftof.data.dataset import TripletDataset
from selftof.data.ingest import ingest_logs
from selftof.errors import DatasetError
from selftof.io.decode import decode_pose
from selftof.io.detect import TopicChoice, detect_topics
from selftof.io.reader import open_log
from selftof.io.writer import LogWriter, pose_stamped_msg

POSE_TOPIC = "/ground_truth/pose"
CFG = IngestConfig(triplets=TripletConfig(stride=2, min_motion=0.0, val_fraction=0.2))


def _world_T_cam(i: int) -> np.ndarray:
    """Frame i's pose: turned 0.02 rad per frame about y, moved 5 cm per frame along x."""
    a = 0.02 * i
    out = np.eye(4)
    out[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    out[:3, 3] = [0.05 * i, 0.1, -0.2]
    return out


def _quaternion_y(angle: float) -> tuple[float, float, float, float]:
    return (0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2))


def _write(path: Path, pose_topics: tuple[str, ...] = (POSE_TOPIC,), skip: int = -1) -> Path:
    spec = lm.LogSpec(frames=24)
    records = lm.messages(spec)
    for i in range(spec.frames):
        stamp = lm.T0_NS + i * lm.CAMERA_PERIOD_NS
        if i == skip:
            continue
        pose = _world_T_cam(i)
        msg = pose_stamped_msg(stamp, "world", pose[:3, 3], _quaternion_y(0.02 * i))
        records.extend((stamp + 4000, topic, msg) for topic in pose_topics)
    records.sort(key=lambda r: r[0])
    with LogWriter(path, "mcap") as writer:
        for log_time, topic, msg in records:
            writer.write(topic, msg, log_time)
    return path


def test_a_pose_stamped_decodes_to_world_T_cam(tmp_path: Path) -> None:
    log = _write(tmp_path / "poses.mcap")
    with open_log(log) as reader:
        messages = list(reader.messages([POSE_TOPIC]))
    assert len(messages) == 24
    frame = decode_pose(messages[5])
    np.testing.assert_allclose(frame.world_T_cam, _world_T_cam(5), atol=1e-12)
    assert frame.stamp_ns == lm.T0_NS + 5 * lm.CAMERA_PERIOD_NS and frame.frame_id == "world"


def test_ingest_stores_each_frames_pose(tmp_path: Path) -> None:
    log = _write(tmp_path / "poses.mcap", skip=7)
    summary = ingest_logs([log], tmp_path / "ds", CFG)
    assert summary.logs[0].topics["pose"] == POSE_TOPIC
    assert summary.logs[0].pose_frames == 23
    assert "ground-truth poses: 23" in summary.to_text()
    ds = tmp_path / "ds"
    manifest = json.loads((ds / "manifest.json").read_text())
    assert manifest["has_pose"] and manifest["pose_frames"] == 23
    poses = np.load(ds / "world_T_cam.npy")
    stamps = np.load(ds / "stamp_ns.npy")
    frame = np.round((stamps - lm.T0_NS) / lm.CAMERA_PERIOD_NS).astype(int)
    assert poses.shape == (24, 4, 4) and poses.dtype == np.float64
    for row, i in enumerate(frame):
        if i == 7:
            assert np.isnan(poses[row]).all()
        else:
            np.testing.assert_allclose(poses[row], _world_T_cam(i), atol=1e-12)
    items = TripletDataset(ds, "all", poses=True)
    item = items[0]
    rows = items.frame_rows[0]
    np.testing.assert_array_equal(item["world_T_cam"].numpy(), poses[rows])
    assert "world_T_cam" not in TripletDataset(ds, "all")[0]  # training items are unchanged
    np.testing.assert_array_equal(items.frame_poses(rows), poses[rows])
    with pytest.raises(DatasetError, match="poses=True"):
        TripletDataset(ds, "all").frame_poses(rows)


def test_a_log_without_poses_makes_a_dataset_without_them(tmp_path: Path) -> None:
    log = _write(tmp_path / "plain.mcap", pose_topics=())
    ingest_logs([log], tmp_path / "ds", CFG)
    ds = tmp_path / "ds"
    assert not (ds / "world_T_cam.npy").exists()
    assert json.loads((ds / "manifest.json").read_text())["has_pose"] is False
    assert not TripletDataset(ds).has_pose
    with pytest.raises(DatasetError, match="no ground-truth poses"):
        TripletDataset(ds, poses=True)


def test_several_pose_topics_are_chosen_by_name_or_left_out(tmp_path: Path) -> None:
    marked = _write(tmp_path / "marked.mcap", pose_topics=("/goal_pose", POSE_TOPIC))
    with open_log(marked) as reader:
        assert detect_topics(reader).topic("pose") == POSE_TOPIC
    unclear = _write(tmp_path / "unclear.mcap", pose_topics=("/goal_pose", "/robot/pose"))
    with open_log(unclear) as reader:
        found = detect_topics(reader)
        assert found.topic("pose") is None
        assert "--pose-topic" in found.notes["pose"]
        found.require()  # poses are optional: no error
        named = detect_topics(reader, TopicChoice(pose="/robot/pose"))
        assert named.topic("pose") == "/robot/pose"
        assert detect_topics(reader, TopicChoice(pose="none")).topic("pose") is None
    summary = ingest_logs([unclear], tmp_path / "ds", CFG)
    assert summary.logs[0].topics["pose"] is None and summary.logs[0].pose_frames == 0


def test_a_pose_that_is_not_a_rotation_is_refused(tmp_path: Path) -> None:
    from selftof.io.errors import DecodeError

    path = tmp_path / "bad.mcap"
    with LogWriter(path, "mcap") as writer:
        writer.write(POSE_TOPIC, pose_stamped_msg(1, "world", (0, 0, 0), (0, 0, 0, 2.0)), 1)
    with open_log(path) as reader:
        (message,) = list(reader.messages([POSE_TOPIC]))
    with pytest.raises(DecodeError, match=r"norm 2\.0000"):
        decode_pose(message)
