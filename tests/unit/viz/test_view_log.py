"""`view_log`: a log streamed into an `.rrd` recording, with the entities and times expected."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
from unit.viz.viewlogs import (
    CAMERA_PERIOD_NS,
    ENHANCED_M,
    STEP_M,
    T0_NS,
    WALL_M,
    jpeg_bytes,
    read_rrd,
    write_session,
)

from selftof.errors import InputError, UsageError
from selftof.io.detect import TopicChoice
from selftof.io.reader import open_log
from selftof.viz import view as view_module
from selftof.viz.config import ViewConfig
from selftof.viz.errors import NoDisplayError
from selftof.viz.view import ViewOutput, find_view_topics, view_log

EXPECTED = {
    "world",
    "world/camera",
    "world/camera/image",
    "world/camera/image/zones",
    "world/camera/depth",
    "world/camera/points",
    "world/camera/tof",
    "tof/depth",
    "gt/depth",
    "gt/abs_rel",
    "metrics/abs_rel",
}


def _save(tmp_path: Path, name: str = "out.rrd") -> ViewOutput:
    return ViewOutput("save", tmp_path / name)


def _values(rows: dict[str, object], entity: str, column: str) -> list[object]:
    """Return the non-empty values of one column of one entity, in logging order."""
    data = rows[f"/{entity}"].columns  # type: ignore[attr-defined]
    return [data[column][i] for i, v in enumerate(data[column]) if v is not None]


def _rgb(packed: object) -> tuple[int, int, int]:
    """Return the RGB of a packed RGBA colour."""
    value = int(packed)  # type: ignore[call-overload]
    return (value >> 24) & 0xFF, (value >> 16) & 0xFF, (value >> 8) & 0xFF


def _png(blob: object) -> np.ndarray:
    """Return the pixels of a PNG blob column value (one blob)."""
    return cv2.imdecode(np.frombuffer(bytes(blob[0]), np.uint8), cv2.IMREAD_UNCHANGED)  # type: ignore[index]


def _frames(
    rows: dict[str, object], entity: str, column: str, timeline: str = "frame"
) -> list[int]:
    """Return the time on `timeline` of every row of `entity` that holds `column`."""
    data = rows[f"/{entity}"].columns  # type: ignore[attr-defined]
    return [data[timeline][i] for i, v in enumerate(data[column]) if v is not None]


def test_enhanced_session_has_every_entity(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=6)
    result = view_log(log, _save(tmp_path))
    assert result.output == tmp_path / "out.rrd"
    assert (result.camera_frames, result.tof_frames, result.poses) == (6, 3, 6)
    assert (result.depth_frames, result.gt_frames) == (6, 6)
    assert result.mean_abs_rel == pytest.approx(ENHANCED_M / WALL_M - 1, abs=1e-5)
    rows = read_rrd(result.output)
    assert {e.lstrip("/") for e in rows} - {"__properties"} == EXPECTED
    assert _frames(rows, "world/camera/image", "EncodedImage:blob") == [0, 1, 2, 3, 4, 5]
    times = _frames(rows, "world/camera/image", "EncodedImage:blob", "log_time")
    assert times[1] - times[0] == CAMERA_PERIOD_NS and times[0] == T0_NS + 1_000_000
    translations = _values(rows, "world/camera", "Transform3D:translation")
    assert [t[0][0] for t in translations] == pytest.approx([STEP_M * i for i in range(6)])
    # Points are coloured by the RGB (the ramp's blue is 77), not by the depth colour map; the
    # zone region passes the image's top and bottom, and points seeing no image there are grey.
    colors = [_rgb(c) for c in _values(rows, "world/camera/points", "Points3D:colors")[0]]
    assert {c[2] for c in colors} == {77, 128}
    assert all(c == (128, 128, 128) for c in colors if c[2] == 128)
    assert sum(c[2] == 77 for c in colors) > len(colors) // 2
    # No temporary file is left beside the recording.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.rrd", "s.mcap"]


def test_raw_formats_keep_every_pixel_and_the_default_compresses(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=3)
    raw = ViewConfig(image_format="raw", depth_format="raw", max_points=10**6)
    view_log(log, _save(tmp_path, "raw.rrd"), cfg=raw)
    view_log(log, _save(tmp_path, "small.rrd"))
    rows = read_rrd(tmp_path / "raw.rrd")
    assert _frames(rows, "world/camera/image", "Image:buffer") == [0, 1, 2]
    assert _frames(rows, "gt/depth", "DepthImage:buffer") == [0, 1, 2]
    assert _frames(rows, "gt/abs_rel", "Image:buffer") == [0, 1, 2]
    small = read_rrd(tmp_path / "small.rrd")
    assert _values(small, "gt/abs_rel", "EncodedImage:media_type") == [["image/jpeg"]] * 3
    # The session's ground truth is a flat wall: its PNG holds it to the millimetre.
    gt_mm = _png(_values(small, "gt/depth", "EncodedDepthImage:blob")[0])
    assert gt_mm.dtype == np.uint16 and set(np.unique(gt_mm)) == {round(WALL_M * 1000)}
    assert _values(small, "gt/depth", "EncodedDepthImage:meter") == [[1000.0]] * 3


def test_recording_holds_a_blueprint(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    result = view_log(write_session(tmp_path / "s.mcap", frames=2), _save(tmp_path))
    assert result.output is not None
    assert len(RrdReader(result.output).blueprints()) == 1


def test_stride_keeps_every_nth_frame_and_its_depth(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=7)
    result = view_log(log, _save(tmp_path), stride=3)
    assert result.camera_frames == 3 and result.gt_frames == 3 and result.depth_frames == 3
    rows = read_rrd(tmp_path / "out.rrd")
    assert _frames(rows, "world/camera/image", "EncodedImage:blob") == [0, 3, 6]
    assert _frames(rows, "gt/depth", "EncodedDepthImage:blob") == [0, 3, 6]
    assert len(result.abs_rel_means) == 3


def test_time_range_selects_frames_by_seconds_from_the_start(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=6)
    # Camera frame i is logged i * 33.3 ms after the first message.
    result = view_log(log, _save(tmp_path), start_s=0.05, end_s=0.12)
    rows = read_rrd(tmp_path / "out.rrd")
    assert _frames(rows, "world/camera/image", "EncodedImage:blob") == [2, 3]
    assert result.camera_frames == 2 and result.gt_frames == 2
    # The Pinhole comes from camera infos logged before the range.
    assert _values(rows, "world/camera/image", "Pinhole:resolution")


def test_depth_logged_before_its_camera_frame_is_still_paired(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=5, depth_first=True)
    result = view_log(log, _save(tmp_path), cfg=ViewConfig(match_window=2))
    assert len(result.abs_rel_means) == 5
    rows = read_rrd(tmp_path / "out.rrd")
    colors = [_rgb(c) for c in _values(rows, "world/camera/points", "Points3D:colors")[-1]]
    assert sum(c[2] == 77 for c in colors) > len(colors) // 2


def test_depth_without_a_camera_frame_of_its_stamp_is_shown_alone(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    log = write_session(tmp_path / "s.mcap", frames=4, stamp_offset_ns=1_000)
    with caplog.at_level(logging.WARNING):
        result = view_log(log, _save(tmp_path))
    assert result.gt_frames == 4 and result.depth_frames == 4
    assert result.mean_abs_rel is None
    assert "no camera frame of the same stamp" in caplog.text


def test_enhanced_depth_without_its_camera_info_is_assumed_resized(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    log = write_session(tmp_path / "s.mcap", frames=2, enhanced="no-info")
    with caplog.at_level(logging.WARNING):
        result = view_log(log, _save(tmp_path))
    assert result.depth_frames == 2
    assert "assuming the depth is the camera image resized" in caplog.text
    rows = read_rrd(tmp_path / "out.rrd")
    blob = _values(rows, "world/camera/depth", "EncodedDepthImage:blob")[0]
    assert _png(blob).shape == (32, 32)
    # The camera's intrinsics scaled to the depth's size stand in for the missing ones.
    assert _values(rows, "world/camera/depth", "Pinhole:resolution")[0] == [[32.0, 32.0]]


def test_log_without_pose_or_enhanced_depth(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=3, pose=False, enhanced="none", gt=False)
    result = view_log(log, _save(tmp_path))
    assert result.topics.pose is None and result.topics.depth is None and result.topics.gt is None
    rows = read_rrd(tmp_path / "out.rrd")
    entities = {e.lstrip("/") for e in rows} - {"__properties"}
    assert entities == {
        "world",
        "world/camera/image",
        "world/camera/image/zones",
        "world/camera/tof",
        "tof/depth",
    }
    # Without a pose the world is the camera's optical frame: RDF.
    assert _values(rows, "world", "ViewCoordinates:xyz") == [[[3, 2, 5]]]  # right, down, fwd


def test_enhanced_topics_are_not_taken_for_ground_truth(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=2, enhanced="camera")
    with open_log(log) as reader:
        topics = find_view_topics(reader)
        assert topics.gt == "/ground_truth/depth"
        assert topics.camera_info == "/camera/color/camera_info"
        assert topics.depth == "/selftof/depth"
        assert topics.depth_info == "/selftof/camera_info"
        assert topics.pose == "/ground_truth/pose"
        assert find_view_topics(reader, TopicChoice(gt="none"), "none").gt is None
        with pytest.raises(UsageError, match="--pose-topic"):
            find_view_topics(reader, pose_topic="/nope")


def test_existing_recording_is_refused_then_replaced_with_overwrite(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=2)
    out = tmp_path / "out.rrd"
    view_log(log, _save(tmp_path), stride=2)
    first = out.read_bytes()
    with pytest.raises(UsageError, match="--force"):
        view_log(log, _save(tmp_path))
    assert out.read_bytes() == first
    view_log(log, ViewOutput("save", out, overwrite=True))
    assert out.read_bytes() != first


def test_a_file_that_is_no_recording_is_never_replaced(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=2)
    out = tmp_path / "out.rrd"
    out.write_bytes(b"keep me")
    for overwrite in (False, True):
        with pytest.raises(UsageError, match="is not a Rerun recording"):
            view_log(log, ViewOutput("save", out, overwrite=overwrite))
    with pytest.raises(UsageError, match="is the input"):
        view_log(log, ViewOutput("save", log, overwrite=True))
    assert out.read_bytes() == b"keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.rrd", "s.mcap"]


def test_failure_midway_leaves_the_old_file_and_no_partial(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = write_session(tmp_path / "s.mcap", frames=3)
    out = tmp_path / "out.rrd"
    view_log(log, ViewOutput("save", out), stride=3)
    first = out.read_bytes()

    def broken(*args: object) -> None:
        raise InputError("broken ToF")

    monkeypatch.setattr(view_module, "log_tof", broken)
    with pytest.raises(InputError, match="broken ToF"):
        view_log(log, ViewOutput("save", out, overwrite=True))
    assert out.read_bytes() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.rrd", "s.mcap"]


def test_spawn_without_a_display_says_what_to_do(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(view_module.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    log = write_session(tmp_path / "s.mcap", frames=1)
    with pytest.raises(NoDisplayError, match="--save"):
        view_log(log, ViewOutput("spawn"))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"stride": 0}, "--stride"),
        ({"start_s": -1.0}, "--start"),
        ({"start_s": 2.0, "end_s": 1.0}, "--end"),
    ],
)
def test_bad_options_are_usage_errors(
    tmp_path: Path, kwargs: dict[str, float], message: str
) -> None:
    log = write_session(tmp_path / "s.mcap", frames=1)
    with pytest.raises(UsageError, match=message):
        view_log(log, _save(tmp_path), **kwargs)  # type: ignore[arg-type]
    assert not (tmp_path / "out.rrd").exists()


def test_missing_log_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        view_log(tmp_path / "none.mcap", _save(tmp_path))


def test_pose_of_a_non_unit_quaternion_is_skipped_as_ingest_drops_it(tmp_path: Path) -> None:
    # One pose rule (selftof.io.decode.pose_matrix): view used to normalise any non-zero
    # quaternion and show poses that ingest refuses.
    log = write_session(tmp_path / "s.mcap", frames=3, quaternion_xyzw=(0.0, 0.0, 0.0, 2.0))
    result = view_log(log, _save(tmp_path))
    assert result.poses == 0 and result.undecodable == 3
    assert result.camera_frames == 3


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_serve_announces_the_web_viewer_and_stops_on_close(tmp_path: Path) -> None:
    import urllib.request

    log = write_session(tmp_path / "s.mcap", frames=2)
    web_port, grpc_port = _free_port(), _free_port()
    announced: list[str] = []
    output = ViewOutput("serve", grpc_port=grpc_port, web_port=web_port)
    result = view_log(log, output, on_url=announced.append)
    try:
        assert announced == [result.url]
        assert result.url is not None and result.url.startswith(f"http://localhost:{web_port}/")
        assert f"127.0.0.1%3A{grpc_port}" in result.url
        with urllib.request.urlopen(f"http://localhost:{web_port}/", timeout=10) as page:
            assert b"Rerun" in page.read()
        assert result.recording is not None and result.camera_frames == 2
    finally:
        result.close()
    assert result.recording is None


def test_tof_frames_carry_the_latest_camera_frame_index(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=6)
    view_log(log, _save(tmp_path))
    rows = read_rrd(tmp_path / "out.rrd")
    # ToF frames come 9 ms after every second camera frame.
    assert _frames(rows, "tof/depth", "DepthImage:buffer") == [0, 2, 4]


def test_jpeg_camera_images_are_logged_as_they_are(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=2, jpeg=True)
    result = view_log(log, _save(tmp_path))
    assert result.topics.camera == "/camera/color/image_raw/compressed"
    rows = read_rrd(tmp_path / "out.rrd")
    blobs = _values(rows, "world/camera/image", "EncodedImage:blob")
    assert [bytes(b[0]) for b in blobs] == [jpeg_bytes(), jpeg_bytes()]  # type: ignore[index]
    assert _values(rows, "world/camera/image", "EncodedImage:media_type") == [["image/jpeg"]] * 2
    # The points are still coloured from the decoded image.
    assert len(result.abs_rel_means) == 2


def test_an_undecodable_frame_is_skipped_not_fatal(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    log = write_session(tmp_path / "s.mcap", frames=4, jpeg=True, cut_jpeg_frame=1)
    with caplog.at_level(logging.WARNING):
        result = view_log(log, _save(tmp_path))
    assert result.undecodable == 1
    assert result.camera_frames == 3
    assert "truncated JPEG" in caplog.text
    rows = read_rrd(tmp_path / "out.rrd")
    assert _frames(rows, "world/camera/image", "EncodedImage:blob") == [0, 2, 3]


def test_enhanced_depth_on_another_topic(tmp_path: Path) -> None:
    log = write_session(tmp_path / "s.mcap", frames=2, depth_topic="/enhancer/depth")
    # Unnamed, the other depth topic is one more ground-truth candidate: detection asks.
    with pytest.raises(UsageError, match="--gt-topic"):
        view_log(log, _save(tmp_path, "plain.rrd"))
    named = view_log(log, _save(tmp_path), depth_topic="/enhancer/depth")
    assert named.topics.depth == "/enhancer/depth"
    assert named.topics.depth_info == "/enhancer/camera_info"
    assert named.depth_frames == 2 and len(named.abs_rel_means) == 2
    with pytest.raises(UsageError, match="--depth-topic"):
        view_log(log, _save(tmp_path, "x.rrd"), depth_topic="/nope/depth")
    off = view_log(
        log, _save(tmp_path, "off.rrd"), depth_topic="none", choice=TopicChoice(gt="none")
    )
    assert off.topics.depth is None and off.depth_frames == 0


def test_enhanced_depth_on_a_topic_without_namespace(tmp_path: Path) -> None:
    # `enhance --depth-topic depth` writes its camera info on `camera_info`: view looks there.
    log = write_session(tmp_path / "s.mcap", frames=2, depth_topic="depth")
    result = view_log(log, _save(tmp_path), depth_topic="depth")
    assert (result.topics.depth, result.topics.depth_info) == ("depth", "camera_info")
    assert result.depth_frames == 2
