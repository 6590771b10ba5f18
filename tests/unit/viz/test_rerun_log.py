"""Logging selftof's records to Rerun: read the `.rrd` back and check what each entity holds."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun as rr
from unit.viz.viewlogs import K, ramp_image, read_rrd

from selftof.data.config import LayoutConfig
from selftof.data.layout import make_layout
from selftof.types import ToFFrame
from selftof.viz import rerun_log as rl
from selftof.viz.config import ViewConfig
from selftof.viz.depth import point_stride, region_boxes

CFG = ViewConfig()


@pytest.fixture
def recording(tmp_path: Path) -> Iterator[tuple[rr.RecordingStream, Path]]:
    """Yield a recording that saves to a file; the test disconnects it before reading."""
    rec = rr.RecordingStream("selftof-test", recording_id="test")
    rec.set_log_time_enabled(False)
    path = tmp_path / "test.rrd"
    rec.save(path)
    rl.set_time(rec, 1_000, 0)
    yield rec, path
    rec.disconnect()


def _read(rec: rr.RecordingStream, path: Path) -> dict[str, list[dict[str, object]]]:
    rec.flush()
    rec.disconnect()
    return {entity.lstrip("/"): rows for entity, rows in _rows(path).items()}


def _rows(path: Path) -> dict[str, list[dict[str, object]]]:
    out: dict[str, list[dict[str, object]]] = {}
    for entity, rows in read_rrd(path).items():
        names = list(rows.columns)
        out[entity] = [
            {n: rows.columns[n][i] for n in names if rows.columns[n][i] is not None}
            for i in range(rows.count)
        ]
    return out


def _tof() -> ToFFrame:
    depth = np.full((8, 8), 2.0, np.float32)
    valid = np.ones((8, 8), bool)
    status = np.full((8, 8), 5, np.uint8)
    depth[0, 0], valid[0, 0], status[0, 0] = 0.0, False, 255  # no target
    depth[0, 1], valid[0, 1], status[0, 1] = 0.0, False, 3  # flagged: sigma threshold
    depth[7, 0] = 3.0  # bottom-left zone farther away
    return ToFFrame(1_000, depth, valid, status=status)


def _png(blob: object) -> np.ndarray:
    """Return the pixels of an encoded image column value (one PNG or JPEG blob)."""
    data = np.frombuffer(bytes(blob[0]), np.uint8)  # type: ignore[index]
    return cv2.imdecode(data, cv2.IMREAD_UNCHANGED)


def _rgba(color: object) -> tuple[int, int, int]:
    value = int(color)  # type: ignore[call-overload]
    return (value >> 24) & 0xFF, (value >> 16) & 0xFF, (value >> 8) & 0xFF


def test_set_time_uses_the_logs_clock(recording: tuple[rr.RecordingStream, Path]) -> None:
    rec, path = recording
    rl.set_time(rec, 1_700_000_000_123_456_789, 42)
    rl.log_image(rec, ramp_image())
    row = _read(rec, path)["world/camera/image"][0]
    assert row["log_time"] == 1_700_000_000_123_456_789
    assert row["frame"] == 42


def test_pinhole_moves_the_principal_point_to_rerun_pixel_centres(
    recording: tuple[rr.RecordingStream, Path],
) -> None:
    rec, path = recording
    rl.log_pinhole(rec, K)
    row = _read(rec, path)["world/camera/image"][0]
    # Column-major 3x3: fx, 0, 0, 0, fy, 0, cx + 0.5, cy + 0.5, 1.
    assert row["Pinhole:image_from_camera"] == [[K.fx, 0, 0, 0, K.fy, 0, K.cx + 0.5, K.cy + 0.5, 1]]
    assert row["Pinhole:resolution"] == [[K.width, K.height]]


def test_camera_pose_is_the_world_T_cam_transform(
    recording: tuple[rr.RecordingStream, Path],
) -> None:
    rec, path = recording
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [1.0, 2.0, 3.0]
    rl.log_camera_pose(rec, T)
    row = _read(rec, path)["world/camera"][0]
    assert row["Transform3D:translation"] == [[1.0, 2.0, 3.0]]
    # Rerun stores the 3x3 column-major.
    assert row["Transform3D:mat3x3"] == [T[:3, :3].T.reshape(-1).tolist()]


def test_tof_zones_are_outlined_coloured_and_lifted(
    recording: tuple[rr.RecordingStream, Path],
) -> None:
    rec, path = recording
    layout = make_layout(LayoutConfig(), K, (8, 8))
    rl.log_tof(rec, _tof(), layout, K, CFG)
    rows = _read(rec, path)
    boxes = region_boxes(layout.region, (8, 8))
    zones = rows["world/camera/image/zones"][0]
    centers = np.array(zones["Boxes2D:centers"])
    np.testing.assert_allclose(centers, (boxes[:, :2] + boxes[:, 2:]) / 2, rtol=1e-5)
    colors = [_rgba(c) for c in zones["Boxes2D:colors"]]  # type: ignore[attr-defined]
    assert colors[0] == rl._NO_TARGET_RGB
    assert colors[1] == rl._FLAGGED_RGB
    assert colors[2] == rl._VALID_RGB
    labels = zones["Boxes2D:labels"]
    assert labels[0] == "invalid (status 255: no target)"  # type: ignore[index]
    assert labels[1] == "invalid (status 3: sigma threshold)"  # type: ignore[index]
    assert labels[56] == "3.00 m (status 5: valid)"  # type: ignore[index]
    coarse = rows["tof/depth"][0]
    assert coarse["DepthImage:meter"] == [1.0]
    assert coarse["DepthImage:depth_range"] == [list(CFG.depth_range_m)]
    assert coarse["DepthImage:format"][0]["width"] == 8  # type: ignore[index]
    points = np.array(rows["world/camera/tof"][0]["Points3D:positions"])
    assert points.shape == (62, 3)
    assert sorted(set(points[:, 2].round(3).tolist())) == [2.0, 3.0]


def test_transposed_layout_shows_the_zones_in_image_order(
    recording: tuple[rr.RecordingStream, Path],
) -> None:
    rec, path = recording
    layout = make_layout(LayoutConfig(transpose=True), K, (8, 8))
    rl.log_tof(rec, _tof(), layout, K, CFG)
    rows = _read(rec, path)
    buffer = bytes(rows["tof/depth"][0]["DepthImage:buffer"][0])  # type: ignore[index]
    coarse = np.frombuffer(buffer, np.float32).reshape(8, 8)
    # The message's bottom-left zone (7, 0) is the top-right one once transposed.
    assert coarse[0, 7] == 3.0 and coarse[7, 0] == 2.0
    labels = rows["world/camera/image/zones"][0]["Boxes2D:labels"]
    assert labels[7] == "3.00 m (status 5: valid)"  # type: ignore[index]
    assert labels[8] == "invalid (status 3: sigma threshold)"  # type: ignore[index]


def test_tof_without_intrinsics_logs_only_the_coarse_depth(
    recording: tuple[rr.RecordingStream, Path],
) -> None:
    rec, path = recording
    rl.log_tof(rec, _tof(), None, None, CFG)
    assert set(_read(rec, path)) == {"tof/depth", "__properties"}


def test_enhanced_depth_keeps_its_grid_and_is_coloured_by_rgb(
    recording: tuple[rr.RecordingStream, Path],
) -> None:
    rec, path = recording
    crop = K.crop(16, 8, 32, 32)  # enhanced depth of a centre crop at full resolution
    depth = np.full((32, 32), 2.5, np.float32)
    rl.log_enhanced_depth(rec, depth, crop, K, ramp_image(), CFG)
    rows = _read(rec, path)
    pinhole, image = rows["world/camera/depth"]
    assert pinhole["Pinhole:image_from_camera"] == [
        [crop.fx, 0, 0, 0, crop.fy, 0, crop.cx + 0.5, crop.cy + 0.5, 1]
    ]
    # Stored as a 16-bit PNG in millimetres: Rerun's meter is units per metre, and the colour
    # range is in those units.
    np.testing.assert_array_equal(_png(image["EncodedDepthImage:blob"]), np.full((32, 32), 2500))
    assert image["EncodedDepthImage:meter"] == [1000.0]
    assert image["EncodedDepthImage:depth_range"] == [[0.0, 4000.0]]
    assert image["EncodedDepthImage:media_type"] == ["image/png"]
    points = rows["world/camera/points"][0]
    positions = np.array(points["Points3D:positions"])
    assert positions.shape == (32 * 32, 3)
    colors = np.array([_rgba(c) for c in points["Points3D:colors"]])  # type: ignore[attr-defined]
    # The first point is the crop's top-left pixel: image pixel (row 8, column 16).
    np.testing.assert_array_equal(colors[0], ramp_image()[8, 16])
    expected = [(0 - crop.cx) / crop.fx * 2.5, (0 - crop.cy) / crop.fy * 2.5, 2.5]
    np.testing.assert_allclose(positions[0], expected, rtol=1e-5)


def test_enhanced_depth_without_intrinsics_is_only_an_image(
    recording: tuple[rr.RecordingStream, Path],
) -> None:
    rec, path = recording
    rl.log_enhanced_depth(rec, np.ones((4, 4), np.float32), None, None, None, CFG)
    rows = _read(rec, path)
    assert "world/camera/points" not in rows
    assert [set(r) & {"Pinhole:resolution"} for r in rows["world/camera/depth"]] == [set()]


def test_enhanced_depth_points_stay_under_the_budget(
    recording: tuple[rr.RecordingStream, Path],
) -> None:
    rec, path = recording
    cfg = ViewConfig(max_points=100)
    rl.log_enhanced_depth(rec, np.ones((K.height, K.width), np.float32), K, K, None, cfg)
    points = _read(rec, path)["world/camera/points"][0]
    assert 0 < len(points["Points3D:positions"]) <= 100  # type: ignore[arg-type]
    # One radius: a disc covering its grid cell (stride pixels at 1 m) as a surface.
    stride = point_stride(K.height, K.width, 100)
    radius = stride / (0.5 * (K.fx + K.fy)) / 2**0.5
    assert points["Points3D:radii"] == [pytest.approx(radius, rel=1e-6)]


def test_abs_rel_is_an_image_and_a_series(recording: tuple[rr.RecordingStream, Path]) -> None:
    rec, path = recording
    pred = np.full((K.height, K.width), 2.2, np.float32)
    gt = np.full((K.height, K.width), 2.0, np.float32)
    gt[0, 0] = 0.0
    rl.log_ground_truth(rec, gt, CFG)
    mean = rl.log_abs_rel(rec, pred, gt, CFG)
    assert mean == pytest.approx(0.1, abs=1e-6)
    rows = _read(rec, path)
    assert rows["metrics/abs_rel"][0]["Scalars:scalars"] == [pytest.approx(0.1, abs=1e-6)]
    error = rows["gt/abs_rel"][0]
    assert error["EncodedImage:media_type"] == ["image/jpeg"]
    assert _png(error["EncodedImage:blob"]).shape == (K.height, K.width, 3)
    assert rows["gt/depth"][0]["EncodedDepthImage:meter"] == [1000.0]


def test_raw_depth_format_logs_float_metres(recording: tuple[rr.RecordingStream, Path]) -> None:
    rec, path = recording
    cfg = ViewConfig(depth_format="raw")
    gt = np.full((4, 6), 1.2345, np.float32)
    gt[0, 0] = np.nan
    rl.log_ground_truth(rec, gt, cfg)
    row = _read(rec, path)["gt/depth"][0]
    assert row["DepthImage:meter"] == [1.0]
    assert row["DepthImage:depth_range"] == [list(cfg.depth_range_m)]
    stored = np.frombuffer(bytes(row["DepthImage:buffer"][0]), np.float32)  # type: ignore[index]
    assert stored[0] == 0.0 and (stored[1:] == np.float32(1.2345)).all()


def test_abs_rel_without_common_pixels_logs_no_mean(
    recording: tuple[rr.RecordingStream, Path],
) -> None:
    rec, path = recording
    zeros = np.zeros((K.height, K.width), np.float32)
    assert rl.log_abs_rel(rec, zeros, zeros + 1.0, CFG) is None
    assert "metrics/abs_rel" not in _read(rec, path)


@pytest.mark.parametrize("has_tof", [False, True])
@pytest.mark.parametrize("has_enhanced", [False, True])
@pytest.mark.parametrize("has_gt", [False, True])
def test_blueprint_has_a_view_per_channel(has_tof: bool, has_enhanced: bool, has_gt: bool) -> None:
    bp = rl.blueprint(has_tof, has_enhanced, has_gt)
    views = _views(bp.root_container)
    names = {v.name for v in views}
    assert "3D scene" in names and "RGB + ToF zones" in names
    assert ("ToF zones (m)" in names) == has_tof
    assert ("enhanced depth (m)" in names) == has_enhanced
    assert ("ground truth (m)" in names) == has_gt
    assert ("abs-rel error" in names) == (has_gt and has_enhanced)


def _views(part: object) -> list[object]:
    """Return the views of a blueprint container tree."""
    import rerun.blueprint as rrb

    if isinstance(part, rrb.View):
        return [part]
    return [v for child in getattr(part, "contents", []) for v in _views(child)]
