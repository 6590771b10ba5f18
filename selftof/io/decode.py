"""Turn decoded log messages into selftof's records: camera frames, intrinsics, ToF frames, depth.

Works on the message objects every reader yields (mcap-ros2-support's, rosbags', Foxglove JSON or
protobuf namespaces): fields are read by name, arrays through numpy, so one decoder serves ROS 1,
ROS 2 and Foxglove forms of the same message. Message kinds are compared by `canonical_schema`.
"""

from __future__ import annotations

import base64
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar, cast

import numpy as np
import numpy.typing as npt

from selftof.io.errors import DecodeError
from selftof.io.reader import LogMessage
from selftof.types import CameraFrame, Intrinsics, ToFFrame

__all__ = [
    "CAMERA_ENCODINGS",
    "CAMERA_INFO_SCHEMAS",
    "COMPRESSED_SCHEMAS",
    "DEPTH_ENCODINGS",
    "POSE_SCHEMAS",
    "RAW_IMAGE_SCHEMAS",
    "ZONES_SCHEMAS",
    "DepthFrame",
    "ImageShape",
    "PoseFrame",
    "canonical_schema",
    "decode_camera",
    "decode_depth",
    "decode_intrinsics",
    "decode_pose",
    "decode_tof",
    "has_distortion",
    "image_shape",
    "message_stamp_ns",
    "pose_matrix",
    "tof_fov_from_intrinsics",
]

RAW_IMAGE_SCHEMAS = frozenset({"sensor_msgs/Image", "foxglove.RawImage"})
COMPRESSED_SCHEMAS = frozenset({"sensor_msgs/CompressedImage", "foxglove.CompressedImage"})
CAMERA_INFO_SCHEMAS = frozenset({"sensor_msgs/CameraInfo", "foxglove.CameraCalibration"})
ZONES_SCHEMAS = frozenset({"selftof_msgs/ToFZones"})
POSE_SCHEMAS = frozenset({"geometry_msgs/PoseStamped"})
"""Ground-truth camera poses: the camera optical frame's pose in the header's (world) frame."""

# encoding -> (numpy dtype, channels). ROS names (sensor_msgs/image_encodings.h) and Foxglove's,
# which are the same strings; "yuv422" is UYVY byte order, "yuv422_yuy2" / "yuyv" is YUYV.
_LAYOUTS: dict[str, tuple[str, int]] = {
    "rgb8": ("u1", 3),
    "bgr8": ("u1", 3),
    "rgba8": ("u1", 4),
    "bgra8": ("u1", 4),
    "mono8": ("u1", 1),
    "8uc1": ("u1", 1),
    "8uc3": ("u1", 3),
    "8uc4": ("u1", 4),
    "mono16": ("u2", 1),
    "16uc1": ("u2", 1),
    "32fc1": ("f4", 1),
    "64fc1": ("f8", 1),
    "yuv422": ("u1", 2),
    "uyvy": ("u1", 2),
    "yuv422_yuy2": ("u1", 2),
    "yuyv": ("u1", 2),
    **{f"bayer_{p}8": ("u1", 1) for p in ("rggb", "bggr", "gbrg", "grbg")},
    **{f"bayer_{p}16": ("u2", 1) for p in ("rggb", "bggr", "gbrg", "grbg")},
}
# OpenCV names a Bayer pattern by the second row's first two pixels; checked against mosaics
# built from a known colour in tests/unit/io/test_decode.py.
_BAYER_TO_CV = {"rggb": "BG", "bggr": "RG", "gbrg": "GR", "grbg": "GB"}
CAMERA_ENCODINGS = frozenset(k for k in _LAYOUTS if k not in ("16uc1", "32fc1", "64fc1"))
DEPTH_ENCODINGS = frozenset({"16uc1", "32fc1", "64fc1"})
# REP 118: integer depth images are millimetres.
_MM_PER_M = 1000.0
_JPEG_END = b"\xff\xd9"


@dataclass(frozen=True)
class ImageShape:
    """What an image message holds, read without converting it."""

    encoding: str
    """Lower-case encoding (`rgb8`, `32fc1`, ...), or the compressed format (`jpeg`, `png`)."""
    width: int
    height: int


@dataclass(frozen=True)
class DepthFrame:
    """One dense depth image (ground truth)."""

    stamp_ns: int
    depth_m: npt.NDArray[np.float32]
    """(H, W) float32 metres; 0 where invalid."""
    log_time_ns: int = 0


@dataclass(frozen=True)
class PoseFrame:
    """One ground-truth camera pose."""

    stamp_ns: int
    world_T_cam: npt.NDArray[np.float64]
    """(4, 4) float64: maps points from the camera frame into the world (header) frame."""
    frame_id: str = ""
    """The world frame's name (the header's frame_id)."""
    log_time_ns: int = 0


def canonical_schema(name: str) -> str:
    """Return a schema name without its ROS 2 `/msg/` part; Foxglove's as `foxglove.Name`.

    `sensor_msgs/msg/Image` and ROS 1 `sensor_msgs/Image` both give `sensor_msgs/Image`;
    `foxglove_msgs/msg/RawImage` and `foxglove.RawImage` give `foxglove.RawImage`.
    """
    name = name.replace("/msg/", "/")
    for prefix in ("foxglove_msgs/", "foxglove/"):
        if name.startswith(prefix):
            return "foxglove." + name[len(prefix) :]
    return name


def _time_ns(t: Any) -> int:
    """Return a ROS / Foxglove / protobuf time as integer nanoseconds."""
    for sec, nsec in (("sec", "nanosec"), ("sec", "nsec"), ("seconds", "nanos"), ("secs", "nsecs")):
        if hasattr(t, sec) and hasattr(t, nsec):
            return int(getattr(t, sec)) * 1_000_000_000 + int(getattr(t, nsec) or 0)
    return 0


def message_stamp_ns(msg: Any) -> int:
    """Return a message's header stamp (or Foxglove `timestamp`) in ns, 0 when it has none."""
    header = getattr(msg, "header", None)
    if header is not None and hasattr(header, "stamp"):
        return _time_ns(header.stamp)
    stamp = getattr(msg, "timestamp", None)
    return _time_ns(stamp) if stamp is not None else 0


def _frame_id(msg: Any) -> str:
    header = getattr(msg, "header", None)
    return str(
        getattr(header, "frame_id", "") if header is not None else getattr(msg, "frame_id", "")
    )


def _buffer(data: Any) -> npt.NDArray[np.uint8]:
    """Return the bytes of a message's `data` field as a flat uint8 array (no copy if possible)."""
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8)
    if isinstance(data, str):  # Foxglove JSON carries bytes as base64
        return np.frombuffer(base64.b64decode(data), np.uint8)
    if isinstance(data, bytes | bytearray | memoryview):
        return np.frombuffer(data, np.uint8)
    return np.asarray(data, dtype=np.uint8)


_F = TypeVar("_F", bound=Callable[..., Any])


def _converting(func: _F) -> _F:
    """Turn a malformed message's conversion error (bad field, wrong size) into DecodeError."""

    @functools.wraps(func)
    def wrapper(message: LogMessage, *args: Any, **kwargs: Any) -> Any:
        try:
            return func(message, *args, **kwargs)
        except DecodeError:
            raise
        except (ValueError, TypeError, AttributeError, KeyError, IndexError) as err:
            raise DecodeError(
                f"{_where(message)}: malformed {message.schema} message: {err}"
            ) from err

    return cast(_F, wrapper)


def _kind(message: LogMessage) -> str:
    return canonical_schema(message.schema)


def _raw_array(msg: Any, where: str) -> tuple[str, npt.NDArray[Any]]:
    """Return (lower-case encoding, (H, W, C) array in the encoding's dtype) of a raw image."""
    encoding = str(msg.encoding).lower()
    layout = _LAYOUTS.get(encoding)
    if layout is None:
        raise DecodeError(f"{where}: image encoding {msg.encoding!r} is not supported")
    dtype_code, channels = layout
    height, width = int(msg.height), int(msg.width)
    dtype = np.dtype(dtype_code).newbyteorder(">" if getattr(msg, "is_bigendian", 0) else "<")
    row_bytes = width * channels * dtype.itemsize
    step = int(getattr(msg, "step", 0) or row_bytes)
    buf = _buffer(msg.data)
    if height == 0 or width == 0 or step < row_bytes or buf.size < height * step:
        raise DecodeError(
            f"{where}: {width}x{height} {encoding} image with step {step} needs "
            f"{height * step} bytes, message has {buf.size}"
        )
    rows = buf[: height * step].reshape(height, step)[:, :row_bytes]
    array = np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)
    return encoding, array


def _to_rgb(encoding: str, array: npt.NDArray[Any]) -> npt.NDArray[np.uint8]:
    """Convert a raw image array of a camera encoding to (H, W, 3) RGB uint8."""
    import cv2

    if array.dtype.itemsize == 2:
        # 16-bit camera data: keep the high byte, the same mapping for every frame (a per-frame
        # stretch would change brightness between the frames the photometric loss compares).
        array = (array.astype(np.uint16) >> 8).astype(np.uint8)
    if encoding in ("rgb8",):
        return array
    if encoding in ("bgr8", "8uc3"):  # cv_bridge reads 8UC3 as BGR
        return np.ascontiguousarray(array[..., ::-1])
    if encoding == "rgba8":
        return np.ascontiguousarray(array[..., :3])
    if encoding in ("bgra8", "8uc4"):
        return np.ascontiguousarray(array[..., 2::-1])
    if encoding in ("mono8", "8uc1", "mono16"):
        return np.repeat(array, 3, axis=2)
    if encoding.startswith("bayer_"):
        code = getattr(cv2, f"COLOR_Bayer{_BAYER_TO_CV[encoding[6:10]]}2RGB")
        return np.asarray(cv2.cvtColor(array[..., 0], code), np.uint8)
    if encoding in ("yuv422", "uyvy"):
        return np.asarray(cv2.cvtColor(array, cv2.COLOR_YUV2RGB_UYVY), np.uint8)
    if encoding in ("yuv422_yuy2", "yuyv"):
        return np.asarray(cv2.cvtColor(array, cv2.COLOR_YUV2RGB_YUY2), np.uint8)
    raise DecodeError(f"image encoding {encoding!r} is not a camera encoding")


def _decompress(msg: Any, where: str, rgb: bool = False) -> npt.NDArray[np.uint8]:
    """Decode a CompressedImage's JPEG or PNG bytes into (H, W, 3) BGR, or RGB if `rgb`."""
    import cv2

    fmt = str(getattr(msg, "format", "")).lower()
    if "compresseddepth" in fmt:
        raise DecodeError(f"{where}: compressedDepth images are not supported")
    buf = _buffer(msg.data)
    if buf.size == 0:
        raise DecodeError(f"{where}: empty {fmt or 'compressed'} image (0 bytes)")
    is_jpeg = buf.size >= 2 and buf[0] == 0xFF and buf[1] == 0xD8
    # libjpeg decodes a cut JPEG into a grey-padded image without failing: demand the end marker.
    if is_jpeg and not bytes(buf[-16:]).rstrip(b"\x00").endswith(_JPEG_END):
        raise DecodeError(f"{where}: truncated JPEG ({buf.size} bytes, no end marker)")
    # OpenCV >= 4.10 decodes straight to RGB, saving a conversion per frame.
    direct = getattr(cv2, "IMREAD_COLOR_RGB", None) if rgb else None
    try:
        image = cv2.imdecode(buf, cv2.IMREAD_COLOR if direct is None else direct)
    except cv2.error:  # OpenCV refuses some buffers outright instead of returning None
        image = None
    if image is None:
        raise DecodeError(f"{where}: corrupt {fmt or 'compressed'} image ({buf.size} bytes)")
    if rgb and direct is None:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return np.asarray(image, np.uint8)


def _where(message: LogMessage) -> str:
    return f"{message.topic} at {message.log_time_ns} ns"


@_converting
def image_shape(message: LogMessage) -> ImageShape:
    """Return the encoding and size of an image message (compressed ones are decoded)."""
    msg = message.decode()
    kind = _kind(message)
    if kind in RAW_IMAGE_SCHEMAS:
        return ImageShape(str(msg.encoding).lower(), int(msg.width), int(msg.height))
    if kind in COMPRESSED_SCHEMAS:
        image = _decompress(msg, _where(message))
        fmt = str(getattr(msg, "format", "")).lower()
        name = "png" if "png" in fmt else "jpeg" if ("jp" in fmt or not fmt) else fmt
        return ImageShape(name, int(image.shape[1]), int(image.shape[0]))
    raise DecodeError(f"{message.topic}: {message.schema} is not an image message")


@_converting
def decode_camera(message: LogMessage) -> CameraFrame:
    """Decode a raw or compressed camera image into an RGB `CameraFrame`."""
    msg = message.decode()
    kind = _kind(message)
    where = _where(message)
    if kind in RAW_IMAGE_SCHEMAS:
        encoding, array = _raw_array(msg, where)
        if encoding not in CAMERA_ENCODINGS:
            raise DecodeError(f"{where}: {encoding} is a depth encoding, not a camera image")
        rgb = _to_rgb(encoding, array)
    elif kind in COMPRESSED_SCHEMAS:
        rgb = _decompress(msg, where, rgb=True)
    else:
        raise DecodeError(f"{message.topic}: {message.schema} is not a camera image message")
    return CameraFrame(message_stamp_ns(msg), rgb, _frame_id(msg), message.log_time_ns)


def _floats(values: Any) -> npt.NDArray[np.float64]:
    return np.asarray(list(values) if not isinstance(values, np.ndarray) else values, np.float64)


@_converting
def decode_intrinsics(message: LogMessage) -> Intrinsics:
    """Decode a CameraInfo (ROS 1 `K` or ROS 2 `k`) or Foxglove CameraCalibration."""
    msg = message.decode()
    where = _where(message)
    k = getattr(msg, "k", None)
    if k is None:
        k = getattr(msg, "K", None)
    p = getattr(msg, "p", None)
    if p is None:
        p = getattr(msg, "P", None)
    k_arr = _floats(k if k is not None else [])
    if k_arr.size != 9 or k_arr[0] <= 0 or k_arr[4] <= 0:
        p_arr = _floats(p if p is not None else [])
        if p_arr.size != 12 or p_arr[0] <= 0 or p_arr[5] <= 0:
            raise DecodeError(f"{where}: camera info has no camera matrix")
        k_arr = np.array([p_arr[0], 0, p_arr[2], 0, p_arr[5], p_arr[6], 0, 0, 1], np.float64)
    width, height = int(msg.width), int(msg.height)
    if width <= 0 or height <= 0:
        raise DecodeError(f"{where}: camera info has no image size")
    return Intrinsics(
        float(k_arr[0]), float(k_arr[4]), float(k_arr[2]), float(k_arr[5]), width, height
    )


@_converting
def has_distortion(message: LogMessage) -> bool:
    """Return whether a camera info message has non-zero distortion coefficients."""
    msg = message.decode()
    d = getattr(msg, "d", None)
    if d is None:
        d = getattr(msg, "D", None)
    return bool(d is not None and np.any(_floats(d) != 0))


def tof_fov_from_intrinsics(k: Intrinsics) -> tuple[float, float]:
    """Return the (horizontal, vertical) field of view in degrees of a ToF's CameraInfo.

    Inverts the convention of the github.com/skhbk/vl53l5cx_ros2 driver, which publishes
    c = (w - 1) / 2 and f = c / tan(fov / 2).
    """
    fov_x = 2.0 * math.degrees(math.atan(((k.width - 1) / 2.0) / k.fx))
    fov_y = 2.0 * math.degrees(math.atan(((k.height - 1) / 2.0) / k.fy))
    return fov_x, fov_y


@functools.cache
def _status_table(valid_status: frozenset[int]) -> npt.NDArray[np.bool_]:
    """Return a 256-entry table: which uint8 target statuses are valid."""
    table = np.zeros(256, bool)
    table[[v for v in valid_status if 0 <= v < 256]] = True
    return table


def _valid_range(depth_m: npt.NDArray[np.float32], max_range_m: float) -> npt.NDArray[np.bool_]:
    """Return where a depth is a real return: finite, positive, within the sensor's range."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth_m) & (depth_m > 0) & (depth_m <= max_range_m)


@_converting
def decode_tof(
    message: LogMessage, valid_status: frozenset[int] | set[int], max_range_m: float
) -> ToFFrame:
    """Decode a ToF frame: selftof's zones message, or a small 32FC1 / 16UC1 depth image.

    A zone is valid when its status is in `valid_status` (when the message has statuses) and its
    distance is finite, positive and at most `max_range_m`. Invalid zones carry depth 0.
    """
    msg = message.decode()
    where = _where(message)
    kind = _kind(message)
    sigma = np.zeros((0, 0), np.float32)
    status = np.zeros((0, 0), np.uint8)
    fov: tuple[float, float] | None = None
    if kind in ZONES_SCHEMAS:
        rows, cols = int(msg.rows), int(msg.cols)
        distance = np.asarray(msg.distance_mm, np.float32)
        if rows * cols == 0 or distance.size != rows * cols:
            raise DecodeError(f"{where}: {rows}x{cols} zones but {distance.size} distances")
        depth = (distance / _MM_PER_M).reshape(rows, cols)
        raw_sigma = np.asarray(msg.range_sigma_mm, np.float32)
        if raw_sigma.size == rows * cols:
            sigma = (raw_sigma / _MM_PER_M).reshape(rows, cols)
        raw_status = _buffer(msg.target_status)
        valid = _valid_range(depth, max_range_m)
        if raw_status.size == rows * cols:
            status = raw_status.reshape(rows, cols)
            valid &= _status_table(frozenset(valid_status))[status]
        if float(msg.fov_x_deg) > 0 and float(msg.fov_y_deg) > 0:
            fov = (float(msg.fov_x_deg), float(msg.fov_y_deg))
    elif kind in RAW_IMAGE_SCHEMAS:
        encoding, array = _raw_array(msg, where)
        if encoding not in DEPTH_ENCODINGS:
            raise DecodeError(f"{where}: ToF image must be 32FC1 or 16UC1, not {encoding}")
        depth = array[..., 0].astype(np.float32)
        if encoding == "16uc1":
            depth = depth / _MM_PER_M
        valid = _valid_range(depth, max_range_m)
    else:
        raise DecodeError(f"{message.topic}: {message.schema} is not a ToF message")
    depth = np.where(valid, depth, 0.0).astype(np.float32)
    if sigma.size:
        sigma = np.where(valid, sigma, 0.0).astype(np.float32)
    return ToFFrame(
        message_stamp_ns(msg),
        depth,
        valid,
        sigma_m=sigma,
        status=status,
        fov_deg=fov,
        frame_id=_frame_id(msg),
        log_time_ns=message.log_time_ns,
    )


@_converting
def decode_depth(message: LogMessage) -> DepthFrame:
    """Decode a dense depth image (32FC1 metres with NaN, or 16UC1 millimetres with 0)."""
    msg = message.decode()
    where = _where(message)
    if _kind(message) not in RAW_IMAGE_SCHEMAS:
        raise DecodeError(f"{message.topic}: {message.schema} is not a raw depth image message")
    encoding, array = _raw_array(msg, where)
    if encoding not in DEPTH_ENCODINGS:
        raise DecodeError(f"{where}: depth must be 32FC1 or 16UC1, not {encoding}")
    depth = array[..., 0].astype(np.float32)
    if encoding == "16uc1":
        depth = depth / _MM_PER_M
    with np.errstate(invalid="ignore"):
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    return DepthFrame(message_stamp_ns(msg), depth, message.log_time_ns)


def _rotation_from_quaternion(x: float, y: float, z: float, w: float) -> npt.NDArray[np.float64]:
    """Return the (3, 3) rotation of a unit quaternion (x, y, z, w) (Hamilton convention, ROS)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ],
        np.float64,
    )


# A quaternion this far from unit length is not a rotation that lost precision but a bad message.
_QUATERNION_NORM_TOLERANCE = 1e-3


def pose_matrix(
    position_m: npt.ArrayLike, quaternion_xyzw: npt.ArrayLike, where: str = "pose"
) -> npt.NDArray[np.float64]:
    """Return the (4, 4) transform of a position (3,) and a quaternion (4,) x, y, z, w.

    The one pose rule of ingest and view: every value finite, and the quaternion of unit length
    within 1e-3 (renormalised); otherwise DecodeError, naming `where`.
    """
    position = np.asarray(position_m, np.float64).reshape(3)
    quat = np.asarray(quaternion_xyzw, np.float64).reshape(4)
    if not (np.isfinite(position).all() and np.isfinite(quat).all()):
        raise DecodeError(f"{where}: pose holds a non-finite value")
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > _QUATERNION_NORM_TOLERANCE:
        raise DecodeError(f"{where}: orientation quaternion has norm {norm:.4f}, not 1")
    transform = np.eye(4, dtype=np.float64)
    transform[:3, :3] = _rotation_from_quaternion(*(quat / norm))
    transform[:3, 3] = position
    return transform


@_converting
def decode_pose(message: LogMessage) -> PoseFrame:
    """Decode a geometry_msgs/PoseStamped into a 4x4 world_T_cam (ROS: the pose of the camera
    frame in the header's frame)."""
    if _kind(message) not in POSE_SCHEMAS:
        raise DecodeError(f"{message.topic}: {message.schema} is not a PoseStamped message")
    msg = message.decode()
    p, q = msg.pose.position, msg.pose.orientation
    world_T_cam = pose_matrix(
        [float(p.x), float(p.y), float(p.z)],
        [float(q.x), float(q.y), float(q.z), float(q.w)],
        _where(message),
    )
    return PoseFrame(message_stamp_ns(msg), world_T_cam, _frame_id(msg), message.log_time_ns)
