"""Message decoders: every camera encoding, compressed images, intrinsics, ToF, depth."""

from __future__ import annotations

import base64
import json
import math
from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest
from unit.io import logmaker as lm

from selftof.io.decode import (
    canonical_schema,
    decode_camera,
    decode_depth,
    decode_intrinsics,
    decode_tof,
    image_shape,
    message_stamp_ns,
    pose_matrix,
    tof_fov_from_intrinsics,
)
from selftof.io.errors import DecodeError
from selftof.io.reader import LogMessage
from selftof.io.writer import camera_info_msg, compressed_image_msg, image_msg
from selftof.types import Intrinsics

VALID = frozenset({5, 9})
RGB = lm.camera_image(0, 16, 12)


def _message(msg: Any, schema: str = "sensor_msgs/msg/Image") -> LogMessage:
    """Wrap an already-decoded message object as a log record."""
    return LogMessage("/t", schema, 123, b"", lambda raw: msg)


def _raw(encoding: str, pixels: np.ndarray, step: int | None = None, big: bool = False) -> Any:
    height, width = pixels.shape[:2]
    data = pixels.astype(pixels.dtype.newbyteorder(">" if big else "<")).tobytes()
    row = len(data) // height
    if step is not None and step > row:
        padded = np.zeros((height, step), np.uint8)
        padded[:, :row] = np.frombuffer(data, np.uint8).reshape(height, row)
        data = padded.tobytes()
    header = SimpleNamespace(stamp=SimpleNamespace(sec=2, nanosec=5), frame_id="cam")
    return SimpleNamespace(
        header=header,
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(big),
        step=step or row,
        data=data,
    )


@pytest.mark.parametrize(
    ("encoding", "pixels"),
    [
        ("rgb8", RGB),
        ("bgr8", RGB[..., ::-1]),
        ("rgba8", np.dstack([RGB, np.full(RGB.shape[:2], 255, np.uint8)])),
        ("bgra8", np.dstack([RGB[..., ::-1], np.zeros(RGB.shape[:2], np.uint8)])),
    ],
)
def test_colour_encodings_give_rgb(encoding: str, pixels: np.ndarray) -> None:
    frame = decode_camera(_message(_raw(encoding, np.ascontiguousarray(pixels))))
    np.testing.assert_array_equal(frame.image_rgb, RGB)
    assert frame.stamp_ns == 2_000_000_005 and frame.frame_id == "cam"


def test_row_padding_and_big_endian_mono16() -> None:
    grey = RGB[..., 0]
    frame = decode_camera(_message(_raw("mono8", grey, step=20)))
    np.testing.assert_array_equal(frame.image_rgb, np.dstack([grey] * 3))
    wide = grey.astype(np.uint16) * 256 + 7
    frame16 = decode_camera(_message(_raw("mono16", wide, big=True)))
    np.testing.assert_array_equal(frame16.image_rgb[..., 1], grey)


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_patterns_recover_a_flat_colour(pattern: str) -> None:
    colour = {"r": 200, "g": 100, "b": 30}
    mosaic = np.zeros((8, 8), np.uint8)
    for dy in range(2):
        for dx in range(2):
            mosaic[dy::2, dx::2] = colour[pattern[2 * dy + dx]]
    frame = decode_camera(_message(_raw(f"bayer_{pattern}8", mosaic)))
    np.testing.assert_allclose(
        frame.image_rgb[2:6, 2:6].reshape(-1, 3), [[200, 100, 30]] * 16, atol=2
    )


def test_yuv_byte_orders_agree() -> None:
    y, u, v = 120, 90, 160
    uyvy = np.tile(np.array([u, y, v, y], np.uint8), (4, 2)).reshape(4, 4, 2)
    yuyv = np.tile(np.array([y, u, y, v], np.uint8), (4, 2)).reshape(4, 4, 2)
    a = decode_camera(_message(_raw("yuv422", uyvy))).image_rgb
    b = decode_camera(_message(_raw("yuv422_yuy2", yuyv))).image_rgb
    np.testing.assert_array_equal(a, b)
    r, g, b = (int(c) for c in a[0, 0])
    assert r > g > b  # V > 128 adds red, U < 128 takes blue away (a wrong order would not)


def test_unknown_encoding_and_short_data_are_decode_errors() -> None:
    with pytest.raises(DecodeError, match="not supported"):
        decode_camera(_message(_raw("weird8", RGB)))
    msg = _raw("rgb8", RGB)
    msg.data = msg.data[:-10]
    with pytest.raises(DecodeError, match="needs"):
        decode_camera(_message(msg))
    with pytest.raises(DecodeError, match="depth encoding"):
        decode_camera(_message(_raw("32FC1", np.zeros((4, 4), np.float32))))


@pytest.mark.parametrize("fmt", ["jpeg", "png", "bgr8; jpeg compressed bgr8"])
def test_compressed_images(fmt: str) -> None:
    ext = ".png" if fmt == "png" else ".jpg"
    ok, buf = cv2.imencode(ext, RGB[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 100])
    assert ok
    msg = compressed_image_msg(7, "cam", buf.tobytes(), fmt)
    frame = decode_camera(_message(msg, "sensor_msgs/msg/CompressedImage"))
    np.testing.assert_allclose(
        frame.image_rgb.astype(int), RGB.astype(int), atol=0 if ext == ".png" else 12
    )
    assert image_shape(_message(msg, "sensor_msgs/msg/CompressedImage")).width == 16


def test_cut_and_garbage_jpeg_are_decode_errors() -> None:
    _, buf = cv2.imencode(".jpg", RGB)
    data = buf.tobytes()
    for broken in (data[: len(data) // 2], b"\xff\xd8" + b"\x00" * 100 + b"\xff\xd9", b"junk"):
        msg = compressed_image_msg(7, "cam", broken, "jpeg")
        with pytest.raises(DecodeError):
            decode_camera(_message(msg, "sensor_msgs/msg/CompressedImage"))


def test_foxglove_json_compressed_image() -> None:
    _, buf = cv2.imencode(".png", RGB[..., ::-1])
    body = {
        "timestamp": {"sec": 3, "nsec": 9},
        "frame_id": "cam",
        "format": "png",
        "data": base64.b64encode(buf.tobytes()).decode(),
    }
    from selftof.io.reader import _decode_json

    msg = _decode_json(json.dumps(body).encode())
    frame = decode_camera(_message(msg, "foxglove.CompressedImage"))
    np.testing.assert_array_equal(frame.image_rgb, RGB)
    assert frame.stamp_ns == 3_000_000_009


def test_camera_info_ros2_ros1_and_projection_only() -> None:
    k = Intrinsics(500.0, 510.0, 320.5, 240.5, 640, 480)
    ros2 = camera_info_msg(1, "cam", k)
    assert decode_intrinsics(_message(ros2, "sensor_msgs/msg/CameraInfo")) == k
    ros1 = SimpleNamespace(width=640, height=480, K=list(k.K.reshape(-1)), D=[0.1, 0, 0, 0, 0])
    assert decode_intrinsics(_message(ros1, "sensor_msgs/CameraInfo")) == k
    p = np.hstack([k.K, np.zeros((3, 1))]).reshape(-1)
    only_p = SimpleNamespace(width=640, height=480, k=[0.0] * 9, p=list(p))
    assert decode_intrinsics(_message(only_p, "sensor_msgs/msg/CameraInfo")) == k
    with pytest.raises(DecodeError, match="no camera matrix"):
        empty = SimpleNamespace(width=640, height=480, k=[0.0] * 9, p=[0.0] * 12)
        decode_intrinsics(_message(empty, "sensor_msgs/msg/CameraInfo"))


def test_tof_fov_inverts_the_driver_convention() -> None:
    fov = tof_fov_from_intrinsics(lm.tof_info((8, 8), 45.0))
    assert fov == pytest.approx((45.0, 45.0))
    fov4 = tof_fov_from_intrinsics(lm.tof_info((4, 4), 60.0))
    assert fov4 == pytest.approx((60.0, 60.0))


def test_zones_message_validity_from_status_and_range() -> None:
    _, msg = lm.tof_msg(lm.LogSpec(), 3, 5)
    frame = decode_tof(_message(msg, "selftof_msgs/msg/ToFZones"), VALID, 4.0)
    np.testing.assert_array_equal(frame.valid, lm.zone_valid())
    np.testing.assert_allclose(frame.depth_m, np.where(lm.zone_valid(), lm.zone_depth_m(3), 0))
    assert frame.fov_deg == (45.0, 45.0) and frame.grid == (8, 8)
    assert frame.status[1, 1] == 9
    # 9 (merged pulse) counts only when asked for.
    strict = decode_tof(_message(msg, "selftof_msgs/msg/ToFZones"), frozenset({5}), 4.0)
    assert not strict.valid[1, 1]
    assert frame.sigma_m[frame.valid] == pytest.approx(0.015)


@pytest.mark.parametrize("form", ["image32", "image16"])
def test_tof_images_mark_nan_zero_and_far_zones_invalid(form: str) -> None:
    _, msg = lm.tof_msg(lm.LogSpec(tof=form), 2, 5)
    frame = decode_tof(_message(msg), VALID, 4.0)
    np.testing.assert_array_equal(frame.valid, lm.zone_valid())
    np.testing.assert_allclose(frame.depth_m, np.where(lm.zone_valid(), lm.zone_depth_m(2), 0))
    assert frame.sigma_m.size == 0 and frame.fov_deg is None


def test_tof_zone_count_mismatch_is_a_decode_error() -> None:
    _, msg = lm.tof_msg(lm.LogSpec(), 0, 5)
    msg.rows = 4
    with pytest.raises(DecodeError, match="zones but"):
        decode_tof(_message(msg, "selftof_msgs/msg/ToFZones"), VALID, 4.0)


def test_depth_images_in_metres() -> None:
    mm = np.array([[0, 1500], [2000, 65535]], np.uint16)
    d16 = decode_depth(_message(image_msg(1, "c", mm, "16UC1")))
    np.testing.assert_allclose(d16.depth_m, [[0, 1.5], [2.0, 65.535]])
    m = np.array([[np.nan, 1.5], [-1.0, np.inf]], np.float32)
    d32 = decode_depth(_message(image_msg(1, "c", m, "32FC1")))
    np.testing.assert_array_equal(d32.depth_m, [[0, 1.5], [0, 0]])


def test_stamps_and_schema_names() -> None:
    assert message_stamp_ns(SimpleNamespace(timestamp=SimpleNamespace(seconds=1, nanos=2))) == (
        1_000_000_002
    )
    assert message_stamp_ns(SimpleNamespace(data=1)) == 0
    assert canonical_schema("sensor_msgs/msg/Image") == canonical_schema("sensor_msgs/Image")
    assert canonical_schema("foxglove_msgs/msg/RawImage") == "foxglove.RawImage"
    assert math.isclose(tof_fov_from_intrinsics(lm.tof_info((8, 8), 30.0))[0], 30.0)


def test_pose_matrix_golden_and_its_refusals() -> None:
    s = math.sqrt(0.5)
    T = pose_matrix([1.0, 2.0, 3.0], [0.0, 0.0, s, s])  # 90 degrees about z
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])
    # Within 1e-3 of unit length: renormalised, the same rotation.
    np.testing.assert_allclose(
        pose_matrix([0, 0, 0], [0, 0, s * 1.0005, s * 1.0005])[:3, :3], T[:3, :3], atol=1e-12
    )
    for quaternion in ([0, 0, 0, 0], [0, 0, 2 * s, 2 * s], [0, 0, 0, math.nan]):
        with pytest.raises(DecodeError):
            pose_matrix([0, 0, 0], quaternion)
