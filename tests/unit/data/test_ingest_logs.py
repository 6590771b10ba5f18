"""From logs in the shapes real drivers publish to a dataset whose zones and intrinsics match."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
from unit.io import logmaker as lm

from selftof.data.config import IngestConfig, LayoutConfig, TripletConfig
from selftof.data.ingest import ingest_logs
from selftof.errors import InputError, UsageError

# Short logs: sources 0.1 s (3 frames) around every second frame.
TRIPLETS = TripletConfig(stride=2, offset_s=0.1, val_fraction=0.2)
CFG = IngestConfig(triplets=TRIPLETS)


def _load(ds: Path, name: str) -> np.ndarray:
    return np.load(ds / f"{name}.npy")


def _check_zones_match_source(ds: Path, grid: tuple[int, int] = (8, 8)) -> int:
    """Assert each paired frame's zones are its ToF frame's; return how many were paired."""
    stamps = _load(ds, "stamp_ns")
    offsets = _load(ds, "tof_offset_ns")
    depth = _load(ds, "tof_depth_m")
    valid = _load(ds, "tof_valid")
    paired = valid.any(axis=(1, 2))
    for row in np.flatnonzero(paired):
        tof_stamp = stamps[row] + offsets[row]
        j = round((tof_stamp - lm.T0_NS + lm.TOF_LAG_NS) / lm.TOF_PERIOD_NS)
        expected = np.where(lm.zone_valid(grid), lm.zone_depth_m(j, grid), 0.0)
        np.testing.assert_array_equal(valid[row], lm.zone_valid(grid))
        np.testing.assert_allclose(depth[row], expected, atol=1e-6)
    return int(paired.sum())


def _expected_fov_K(size: int = 256, fov_deg: float = 45.0) -> np.ndarray:
    # The test camera's principal point is the image centre, so the zone square is centred and
    # maps onto the whole model input: f' = (size / 2) / tan(fov / 2), c' = (size - 1) / 2.
    f = (size / 2) / math.tan(math.radians(fov_deg) / 2)
    return np.array([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1]], np.float32)


def test_jpeg_camera_with_8x8_float_tof_image_and_camera_info(tmp_path: Path) -> None:
    spec = lm.LogSpec(camera="jpeg", tof="image32", tof_info=True, gt=True)
    log = lm.write_log(tmp_path / "drv.mcap", spec)
    summary = ingest_logs([log], tmp_path / "ds", CFG)
    ds = tmp_path / "ds"
    manifest = json.loads((ds / "manifest.json").read_text())
    assert manifest["frames"] == spec.frames == summary.frames
    assert _check_zones_match_source(ds) == summary.logs[0].synced > 0.9 * spec.frames
    np.testing.assert_allclose(_load(ds, "K")[0], _expected_fov_K(), atol=1e-4)
    assert manifest["has_sigma"] is False and manifest["has_gt"] is True
    gt = _load(ds, "gt_depth_m")
    assert gt.shape == (spec.frames, 256, 256)
    # Nearest resizing: only the true depth or 0 (NaN and padding), never a blend.
    assert set(np.unique(gt).tolist()) <= {0.0, lm.GT_DEPTH_M}
    assert (_load(ds, "gt_index") >= 0).all()
    assert summary.triplets == manifest["splits"]["train"] + manifest["splits"]["val"] > 0
    source = manifest["sources"][0]
    assert source["topics"]["tof_info"] == lm.TOPICS["tof_info"]
    assert source["files"][0]["sha256"] and source["files"][0]["bytes"] == log.stat().st_size


def test_ros1_bag_with_bgr8_camera_and_16bit_tof(tmp_path: Path) -> None:
    spec = lm.LogSpec(camera="bgr8", tof="image16")
    log = lm.write_log(tmp_path / "drv.bag", spec, "ros1")
    ingest_logs([log], tmp_path / "ds", CFG)
    assert _check_zones_match_source(tmp_path / "ds") > 0.9 * spec.frames
    np.testing.assert_allclose(_load(tmp_path / "ds", "K")[0], _expected_fov_K(), atol=1e-4)
    # bgr8 was turned into RGB: the model image centre shows the source image centre.
    image = _load(tmp_path / "ds", "images")[0].astype(float)
    source = lm.camera_image(0).astype(float)
    centre = image[120:136, 120:136].mean(axis=(0, 1))
    expected = source[56:64, 76:84].mean(axis=(0, 1))
    np.testing.assert_allclose(centre, expected, atol=12)


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3"])
def test_zones_message_keeps_sigma_and_status(tmp_path: Path, fmt: str) -> None:
    name = "z.mcap" if fmt == "mcap" else "z"
    log = lm.write_log(tmp_path / name, lm.LogSpec(), fmt)
    ingest_logs([log], tmp_path / "ds", CFG)
    ds = tmp_path / "ds"
    assert _check_zones_match_source(ds) > 0
    sigma = _load(ds, "tof_sigma_m")[_load(ds, "tof_valid")]
    np.testing.assert_allclose(sigma, 0.015, atol=1e-6)
    assert json.loads((ds / "manifest.json").read_text())["has_sigma"] is True


def test_transposed_and_mirrored_zones(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "z.mcap", lm.LogSpec())
    cfg = IngestConfig(layout=LayoutConfig(transpose=True, flip_x=True), triplets=TRIPLETS)
    ingest_logs([log], tmp_path / "ds", cfg)
    depth = _load(tmp_path / "ds", "tof_depth_m")
    offsets = _load(tmp_path / "ds", "tof_offset_ns")
    j = round((offsets[0] + lm.TOF_LAG_NS) / lm.TOF_PERIOD_NS)
    expected = np.where(lm.zone_valid(), lm.zone_depth_m(j), 0.0).T[:, ::-1]
    np.testing.assert_allclose(depth[0], expected, atol=1e-6)


def test_full_layout_and_explicit_intrinsics(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "z.mcap", lm.LogSpec(camera_info=False))
    with pytest.raises(UsageError, match="--intrinsics"):
        ingest_logs([log], tmp_path / "ds", CFG)
    cfg = IngestConfig(
        intrinsics=(100.0, 110.0, 80.0, 60.0),
        layout=LayoutConfig(kind="full", width=128, height=96),
        triplets=TRIPLETS,
    )
    ingest_logs([log], tmp_path / "ds", cfg)
    k = _load(tmp_path / "ds", "K")[0]
    # The whole 160x120 image becomes 128x96: scale 0.8 both ways, pixel-corner convention.
    np.testing.assert_allclose(
        k, [[80.0, 0, (80.5) * 0.8 - 0.5], [0, 88.0, 60.5 * 0.8 - 0.5], [0, 0, 1]], atol=1e-4
    )
    assert _load(tmp_path / "ds", "images").shape[1:] == (96, 128, 3)


def test_corrupt_jpeg_is_skipped_and_counted(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "j.mcap", lm.LogSpec(camera="jpeg", corrupt=(3, 11)))
    summary = ingest_logs([log], tmp_path / "ds", CFG)
    assert summary.logs[0].corrupt_frames == 2
    assert summary.frames == 28
    assert "2 corrupt camera frames skipped" in summary.to_text()


def test_log_cut_at_60_percent_ingests_what_it_holds(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    full = lm.write_chunked_mcap(tmp_path / "x.mcap", lm.LogSpec(frames=40), chunk_bytes=32_000)
    cut = lm.cut(full, 0.6)
    with caplog.at_level(logging.WARNING, logger="selftof"):
        summary = ingest_logs([cut], tmp_path / "ds", CFG)
    assert 0.45 * 40 <= summary.frames < 0.65 * 40
    assert summary.logs[0].salvage and "recovered" in summary.logs[0].salvage
    assert "truncated or unfinished" in caplog.text
    assert _check_zones_match_source(tmp_path / "ds") > 0


def test_several_logs_make_one_dataset_without_crossing_triplets(tmp_path: Path) -> None:
    a = lm.write_log(tmp_path / "a.mcap", lm.LogSpec(frames=20))
    b = lm.write_log(tmp_path / "b.bag", lm.LogSpec(frames=24, camera="bgr8"), "ros1")
    summary = ingest_logs([a, b], tmp_path / "ds", CFG)
    ds = tmp_path / "ds"
    sequence = _load(ds, "sequence")
    assert summary.frames == 44 and (sequence == 0).sum() == 20 and (sequence == 1).sum() == 24
    triplets = _load(ds, "triplets")
    assert all(len(set(sequence[t].tolist())) == 1 for t in triplets)
    assert {int(sequence[t[1]]) for t in triplets} == {0, 1}
    manifest = json.loads((ds / "manifest.json").read_text())
    assert [Path(s["path"]).name for s in manifest["sources"]] == ["a.mcap", "b.bag"]


def test_still_camera_triplets_are_dropped(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "z.mcap", lm.LogSpec())
    cfg = IngestConfig(triplets=TripletConfig(stride=2, offset_s=0.1, min_motion=0.9))
    summary = ingest_logs([log], tmp_path / "ds", cfg)
    assert summary.triplets == 0 and summary.logs[0].still > 0
    assert "still triplets" in summary.to_text()


def test_foreign_bags_fail_naming_what_is_missing(shared_dir: Path, tmp_path: Path) -> None:
    for bag in sorted((shared_dir / "fixtures" / "rosbag2").iterdir()):
        with pytest.raises(InputError) as info:
            ingest_logs([bag], tmp_path / "ds", CFG)
        message = str(info.value)
        assert "\n" not in message
        assert "no camera topic" in message and "topics: /" in message
    assert not (tmp_path / "ds").exists()
    assert list(tmp_path.iterdir()) == []


def test_missing_tof_is_named(tmp_path: Path) -> None:
    from selftof.io.writer import LogWriter

    log = tmp_path / "cam.mcap"
    with LogWriter(log) as writer:
        for t, topic, msg in lm.messages(lm.LogSpec(frames=4)):
            if topic != lm.TOPICS["zones"]:
                writer.write(topic, msg, t)
    with pytest.raises(InputError, match=r"no ToF topic found .*topics: /camera"):
        ingest_logs([log], tmp_path / "ds", CFG)


def test_existing_output_needs_force_and_must_be_a_dataset(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "z.mcap", lm.LogSpec(frames=12))
    ds = tmp_path / "ds"
    ingest_logs([log], ds, CFG)
    first = (ds / "manifest.json").read_text()
    with pytest.raises(UsageError, match="--force"):
        ingest_logs([log], ds, CFG)
    ingest_logs([log], ds, IngestConfig(triplets=TripletConfig(stride=3, offset_s=0.1)), force=True)
    assert (ds / "manifest.json").read_text() != first
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(UsageError, match="other content"):
        ingest_logs([log], other, CFG, force=True)
    assert (other / "notes.txt").read_text() == "keep me"
    with pytest.raises(UsageError, match="lies inside the input"):
        ingest_logs([tmp_path], tmp_path / "inside", CFG)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "mine", "z.mcap"]


def test_failure_midway_leaves_no_dataset(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "z.mcap", lm.LogSpec(frames=12))

    def interrupt(done: int, total: int | None) -> None:
        if done == 10:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        ingest_logs([log], tmp_path / "ds", CFG, progress=interrupt)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["z.mcap"]


def test_progress_reaches_the_total(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "z.mcap", lm.LogSpec(frames=12))
    seen: list[tuple[int, int | None]] = []
    ingest_logs([log], tmp_path / "ds", CFG, progress=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (12 + 6, 12 + 6)
