"""inspect_log: the report on our own logs and on foreign ones."""

from __future__ import annotations

from pathlib import Path

import pytest
from unit.io import logmaker as lm

from selftof.data.inspect import inspect_log


def test_report_on_a_driver_shaped_log(tmp_path: Path) -> None:
    spec = lm.LogSpec(frames=12, camera="jpeg", tof="image32", tof_info=True)
    report = inspect_log(lm.write_log(tmp_path / "a.mcap", spec))
    assert report.detection.topic("camera") == lm.TOPICS["compressed"]
    assert report.intrinsics == lm.intrinsics()
    assert report.tof_grid == (8, 8) and report.tof_frames == 6
    assert report.valid_ratio == pytest.approx(62 / 64)
    assert report.tof_fov_deg == pytest.approx((45.0, 45.0))
    offsets = report.offsets
    assert offsets is not None
    # Camera at 30 Hz, ToF at 15 Hz and 4 ms early: even frames are 4 ms after their ToF
    # frame, odd ones 29 ms before the next; the last has no next and is 37 ms after.
    assert offsets.median_ns == pytest.approx(-lm.TOF_LAG_NS, abs=10)  # ns rounding of periods
    assert offsets.worst_ns == 5 * lm.TOF_PERIOD_NS - lm.TOF_LAG_NS - 11 * lm.CAMERA_PERIOD_NS
    assert offsets.within == 11
    rates = {t.info.name: t.rate_hz for t in report.topics}
    assert rates[lm.TOPICS["compressed"]] == pytest.approx(30.0, rel=1e-3)
    assert rates[lm.TOPICS["tof_image"]] == pytest.approx(15.0, rel=1e-3)
    text = report.to_text()
    for piece in ("camera info", "fx 160.0", "96.9% zones valid", "median", "worst"):
        assert piece in text


def test_ambiguity_is_reported_not_raised(tmp_path: Path) -> None:
    from selftof.io.writer import LogWriter

    path = tmp_path / "two.mcap"
    with LogWriter(path) as writer:
        for t, topic, msg in lm.messages(lm.LogSpec(frames=4)):
            writer.write(topic, msg, t)
            if topic == lm.TOPICS["zones"]:
                writer.write("/tof2/zones", msg, t)
    report = inspect_log(path)
    assert "tof" in report.detection.ambiguous
    assert "ambiguous" in report.to_text() and "--tof-topic" in report.to_text()


def test_foreign_bags_are_described(shared_dir: Path) -> None:
    for bag in sorted((shared_dir / "fixtures" / "rosbag2").iterdir()):
        report = inspect_log(bag)
        assert report.topics and all(t.count >= 0 for t in report.topics)
        assert report.detection.topic("camera") is None and report.offsets is None
        text = report.to_text()
        assert "camera        none" in text
    talker = inspect_log(shared_dir / "fixtures" / "rosbag2" / "sqlite3_talker")
    assert {t.info.name: t.count for t in talker.topics}["/topic"] == 10


def test_salvaged_log_is_reported(tmp_path: Path) -> None:
    full = lm.write_chunked_mcap(tmp_path / "x.mcap", lm.LogSpec(frames=30), chunk_bytes=32_000)
    report = inspect_log(lm.cut(full, 0.6))
    assert report.salvaged and "salvaged:" in report.to_text()
    assert report.detection.topic("camera") == lm.TOPICS["camera"]


def test_inspect_reads_the_sync_on_the_clock_ingest_pairs_by(tmp_path: Path) -> None:
    """A ToF driver that leaves header stamps at 0 beside a camera stamped on another clock:
    ingest pairs by log time (`selftof.data.sync.time_base`), and inspect's offsets are on that
    clock too, not camera stamps against ToF log times."""
    from selftof.data.ingest import ingest_logs
    from selftof.io.writer import LogWriter

    spec = lm.LogSpec(frames=12)
    seen = {lm.TOPICS["zones"]: 0, lm.TOPICS["camera"]: 0}
    path = tmp_path / "mixed.mcap"
    with LogWriter(path) as writer:
        for t, topic, msg in lm.messages(spec):
            if topic == lm.TOPICS["zones"]:
                msg = lm.tof_msg(spec, seen[topic], 0)[1]
            elif topic == lm.TOPICS["camera"]:
                msg = lm.camera_msg(spec, seen[topic], t + 10**10)[1]  # a clock 10 s ahead
            seen[topic] = seen.get(topic, 0) + 1
            writer.write(topic, msg, t)
    offsets = inspect_log(path).offsets
    summary = ingest_logs([path], tmp_path / "ds")
    assert offsets is not None and summary.logs[0].synced == offsets.within == 11
    assert abs(offsets.median_ns) < lm.TOF_PERIOD_NS
