"""Test helper: write small logs in the shapes real drivers publish, with known content.

A log holds a camera (30 Hz) whose textured image slides sideways by `SHIFT_PX` per frame, a ToF
sensor on its own clock (15 Hz, `TOF_LAG_NS` behind the camera) whose zone depths follow
`zone_depth_m`, optionally camera infos and ground truth. Typed logs (mcap, sqlite3, ros1) go
through `selftof.io.writer.LogWriter`; Foxglove JSON / protobuf and ROS 1-profile MCAP files are
written record by record with the plain mcap writer, as other tools write them.
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from mcap.writer import CompressionType, Writer

from selftof.io.msgdefs import TOF_ZONES_TYPE, typestore
from selftof.io.writer import (
    LogWriter,
    camera_info_msg,
    compressed_image_msg,
    header_msg,
    image_msg,
    ros1_typestore,
)
from selftof.types import Intrinsics

T0_NS = 1_700_000_000 * 1_000_000_000
CAMERA_PERIOD_NS = 33_333_333
TOF_PERIOD_NS = 66_666_667
TOF_LAG_NS = 4_000_000
SHIFT_PX = 3
INVALID_ZONE = (0, 0)
"""This zone reports status 255 (no target) in zones messages and NaN / 0 in images."""
FAR_ZONE = (7, 7)
"""This zone reports 6 m, beyond the sensor's range."""
TOPICS = {
    "camera": "/camera/color/image_raw",
    "compressed": "/camera/color/image_raw/compressed",
    "camera_info": "/camera/color/camera_info",
    "zones": "/tof/zones",
    "tof_image": "/tof/depth/image_raw",
    "tof_info": "/tof/depth/camera_info",
    "gt": "/ground_truth/depth",
}
GT_DEPTH_M = 2.0


def intrinsics(width: int = 160, height: int = 120) -> Intrinsics:
    """Return the test camera's intrinsics (focal length = width, centred principal point)."""
    return Intrinsics(float(width), float(width), (width - 1) / 2, (height - 1) / 2, width, height)


def zone_depth_m(j: int, grid: tuple[int, int] = (8, 8)) -> npt.NDArray[np.float32]:
    """Return ToF frame j's true zone depths (rows, cols), metres, multiples of 1 mm."""
    rows, cols = grid
    r, c = np.mgrid[0:rows, 0:cols]
    depth = 1.0 + 0.1 * r + 0.01 * c + 0.002 * j
    depth[FAR_ZONE] = 6.0
    return np.round(depth, 3).astype(np.float32)


def zone_valid(grid: tuple[int, int] = (8, 8)) -> npt.NDArray[np.bool_]:
    """Return which zones a reader should call valid."""
    valid = np.ones(grid, bool)
    valid[INVALID_ZONE] = False
    valid[FAR_ZONE] = False
    return valid


def camera_image(i: int, width: int = 160, height: int = 120) -> npt.NDArray[np.uint8]:
    """Return camera frame i, (H, W, 3) RGB: a fixed texture slid right by SHIFT_PX per frame."""
    rng = np.random.default_rng(7)
    base = rng.integers(0, 256, (height, width + 400, 3), dtype=np.uint8)
    base = cv2.GaussianBlur(base, (0, 0), 1.5)
    start = 400 - SHIFT_PX * i % 400
    return np.ascontiguousarray(base[:, start : start + width])


@dataclass(frozen=True)
class LogSpec:
    """What a test log holds."""

    frames: int = 30
    width: int = 160
    height: int = 120
    camera: str = "rgb8"
    """rgb8, bgr8, rgba8, bgra8, mono8, jpeg or png."""
    tof: str = "zones"
    """zones (selftof_msgs/ToFZones), image32 (32FC1 m, NaN) or image16 (16UC1 mm, 0)."""
    grid: tuple[int, int] = (8, 8)
    camera_info: bool = True
    tof_info: bool = False
    gt: bool = False
    corrupt: tuple[int, ...] = ()
    """Camera frames to corrupt (JPEG: cut in half)."""
    header_stamps: bool = True


def camera_msg(spec: LogSpec, i: int, stamp_ns: int) -> tuple[str, Any]:
    """Return camera frame i as (topic, message) in the spec's encoding."""
    rgb = camera_image(i, spec.width, spec.height)
    frame_id = "camera_color_optical_frame"
    if spec.camera in ("jpeg", "png"):
        ok, buf = cv2.imencode(
            f".{spec.camera[:3]}", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95]
        )
        assert ok
        data = buf.tobytes()
        if i in spec.corrupt:
            data = data[: len(data) // 2]
        return TOPICS["compressed"], compressed_image_msg(stamp_ns, frame_id, data, spec.camera)
    if spec.camera in ("rgb8", "bgr8"):
        pixels = rgb if spec.camera == "rgb8" else rgb[..., ::-1]
        return TOPICS["camera"], image_msg(
            stamp_ns, frame_id, np.ascontiguousarray(pixels), spec.camera
        )
    channels = {"rgba8": [0, 1, 2], "bgra8": [2, 1, 0], "mono8": [0]}[spec.camera]
    pixels = rgb[..., channels]
    if spec.camera != "mono8":
        pixels = np.concatenate([pixels, np.full_like(rgb[..., :1], 255)], axis=2)
    msg = typestore().types["sensor_msgs/msg/Image"](
        header=header_msg(stamp_ns, frame_id),
        height=spec.height,
        width=spec.width,
        encoding=spec.camera,
        is_bigendian=0,
        step=spec.width * pixels.shape[2],
        data=np.ascontiguousarray(pixels).reshape(-1),
    )
    return TOPICS["camera"], msg


def tof_msg(spec: LogSpec, j: int, stamp_ns: int) -> tuple[str, Any]:
    """Return ToF frame j as (topic, message) in the spec's form."""
    depth = zone_depth_m(j, spec.grid)
    frame_id = "tof_optical_frame"
    if spec.tof == "zones":
        status = np.full(spec.grid, 5, np.uint8)
        status[INVALID_ZONE] = 255
        status[1, 1] = 9  # valid, merged pulse
        rows, cols = spec.grid
        msg = typestore().types[TOF_ZONES_TYPE](
            header=header_msg(stamp_ns, frame_id),
            rows=rows,
            cols=cols,
            fov_x_deg=45.0,
            fov_y_deg=45.0,
            distance_mm=np.round(depth * 1000).astype(np.int16).reshape(-1),
            range_sigma_mm=np.full(rows * cols, 15, np.uint16),
            target_status=status.reshape(-1),
        )
        return TOPICS["zones"], msg
    if spec.tof == "image32":
        pixels = depth.copy()
        pixels[INVALID_ZONE] = np.nan
        return TOPICS["tof_image"], image_msg(stamp_ns, frame_id, pixels, "32FC1")
    pixels16 = np.round(depth * 1000).astype(np.uint16)
    pixels16[INVALID_ZONE] = 0
    return TOPICS["tof_image"], image_msg(stamp_ns, frame_id, pixels16, "16UC1")


def tof_info(grid: tuple[int, int], fov_deg: float = 45.0) -> Intrinsics:
    """Return a ToF CameraInfo as skhbk/vl53l5cx_ros2 makes it: c = (w-1)/2, f = c/tan(fov/2)."""
    rows, cols = grid
    cx, cy = (cols - 1) / 2, (rows - 1) / 2
    t = math.tan(math.radians(fov_deg) / 2)
    return Intrinsics(cx / t, cy / t, cx, cy, cols, rows)


def gt_depth(spec: LogSpec) -> npt.NDArray[np.float32]:
    """Return the ground-truth depth image: GT_DEPTH_M, NaN in the top-left 10x10 pixels."""
    depth = np.full((spec.height, spec.width), GT_DEPTH_M, np.float32)
    depth[:10, :10] = np.nan
    return depth


def messages(spec: LogSpec) -> list[tuple[int, str, Any]]:
    """Return every (log time, topic, message) of a log in log-time order."""
    out: list[tuple[int, str, Any]] = []
    k = intrinsics(spec.width, spec.height)
    for i in range(spec.frames):
        t = T0_NS + i * CAMERA_PERIOD_NS
        stamp = t if spec.header_stamps else 0
        topic, msg = camera_msg(spec, i, stamp)
        out.append((t + 1000, topic, msg))
        if spec.camera_info:
            out.append((t + 2000, TOPICS["camera_info"], camera_info_msg(stamp, "cam", k)))
        if spec.gt:
            gt = image_msg(stamp, "camera_color_optical_frame", gt_depth(spec), "32FC1")
            out.append((t + 3000, TOPICS["gt"], gt))
    for j in range(spec.frames // 2):
        t = T0_NS + j * TOF_PERIOD_NS - TOF_LAG_NS
        stamp = t if spec.header_stamps else 0
        topic, msg = tof_msg(spec, j, stamp)
        out.append((t + 500, topic, msg))
        if spec.tof_info and spec.tof != "zones":
            info = camera_info_msg(stamp, "tof_optical_frame", tof_info(spec.grid))
            out.append((t + 600, TOPICS["tof_info"], info))
    out.sort(key=lambda x: x[0])
    return out


def write_log(path: Path, spec: LogSpec, fmt: str = "mcap") -> Path:
    """Write a log (mcap, sqlite3 folder or ros1 bag) through selftof's LogWriter."""
    with LogWriter(path, fmt) as writer:
        for log_time, topic, msg in messages(spec):
            writer.write(topic, msg, log_time)
    return path


def write_chunked_mcap(path: Path, spec: LogSpec, chunk_bytes: int = 64 * 1024) -> Path:
    """Write a ros2 MCAP with small chunks, as long recordings have many."""
    store = typestore()
    with path.open("wb") as f:
        writer = Writer(f, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="logmaker")
        channels: dict[str, int] = {}
        for log_time, topic, msg in messages(spec):
            msgtype = msg.__msgtype__
            if topic not in channels:
                text, _ = store.generate_msgdef(msgtype, ros_version=2)
                schema = writer.register_schema(msgtype, "ros2msg", text.encode())
                channels[topic] = writer.register_channel(topic, "cdr", schema)
            data = bytes(store.serialize_cdr(msg, msgtype))
            writer.add_message(channels[topic], log_time=log_time, data=data, publish_time=log_time)
        writer.finish()
    return path


def cut(path: Path, fraction: float) -> Path:
    """Return a copy of a file cut to `fraction` of its size (a recording that died)."""
    data = path.read_bytes()
    out = path.with_name(f"cut-{path.name}")
    out.write_bytes(data[: int(len(data) * fraction)])
    return out


# -- logs other tools write: ROS 1-profile MCAP, Foxglove JSON and protobuf -----------------------


def write_ros1_mcap(path: Path, spec: LogSpec) -> Path:
    """Write an MCAP with the ros1 profile (as `mcap convert file.bag` makes)."""
    ros1 = ros1_typestore()
    ros2 = typestore()
    with path.open("wb") as f:
        writer = Writer(f, compression=CompressionType.LZ4)
        writer.start(profile="ros1", library="logmaker")
        channels: dict[str, int] = {}
        for log_time, topic, msg in messages(spec):
            msgtype = msg.__msgtype__
            if topic not in channels:
                text, _ = ros1.generate_msgdef(msgtype, ros_version=1)
                name = msgtype.replace("/msg/", "/")
                schema = writer.register_schema(name, "ros1msg", text.encode())
                channels[topic] = writer.register_channel(topic, "ros1", schema)
            data = ros2.cdr_to_ros1(ros2.serialize_cdr(msg, msgtype), msgtype)
            writer.add_message(
                channels[topic], log_time=log_time, data=bytes(data), publish_time=log_time
            )
        writer.finish()
    return path


def write_foxglove_json(path: Path, spec: LogSpec) -> Path:
    """Write Foxglove JSON camera messages (CompressedImage or RawImage, CameraCalibration)
    beside CDR ToF zones, as a Foxglove-SDK recorder would."""
    k = intrinsics(spec.width, spec.height)
    with path.open("wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="logmaker")
        kind = "foxglove.CompressedImage" if spec.camera == "jpeg" else "foxglove.RawImage"
        cam_schema = writer.register_schema(kind, "jsonschema", b"{}")
        cal_schema = writer.register_schema("foxglove.CameraCalibration", "jsonschema", b"{}")
        cam = writer.register_channel("/cam/image", "json", cam_schema)
        cal = writer.register_channel("/cam/calibration", "json", cal_schema)
        text, _ = typestore().generate_msgdef(TOF_ZONES_TYPE, ros_version=2)
        tof_schema = writer.register_schema(TOF_ZONES_TYPE, "ros2msg", text.encode())
        tof = writer.register_channel(TOPICS["zones"], "cdr", tof_schema)
        for log_time, topic, msg in messages(spec):
            stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            stamp = {"sec": stamp_ns // 1_000_000_000, "nsec": stamp_ns % 1_000_000_000}
            if topic == TOPICS["zones"]:
                data = bytes(typestore().serialize_cdr(msg, TOF_ZONES_TYPE))
                writer.add_message(tof, log_time=log_time, data=data, publish_time=log_time)
                continue
            if topic == TOPICS["camera_info"]:
                body = {
                    "timestamp": stamp,
                    "frame_id": "cam",
                    "width": k.width,
                    "height": k.height,
                    "distortion_model": "",
                    "D": [],
                    "K": k.K.reshape(-1).tolist(),
                    "R": np.eye(3).reshape(-1).tolist(),
                    "P": np.hstack([k.K, np.zeros((3, 1))]).reshape(-1).tolist(),
                }
                channel = cal
            else:
                raw = bytes(np.asarray(msg.data, np.uint8))
                body = {
                    "timestamp": stamp,
                    "frame_id": "cam",
                    "data": base64.b64encode(raw).decode(),
                }
                if spec.camera == "jpeg":
                    body["format"] = "jpeg"
                else:
                    body.update(
                        width=msg.width, height=msg.height, encoding=msg.encoding, step=msg.step
                    )
                channel = cam
            writer.add_message(
                channel, log_time=log_time, data=json.dumps(body).encode(), publish_time=log_time
            )
        writer.finish()
    return path


def varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def pb(number: int, value: Any, wire: int = 2) -> bytes:
    """Encode one protobuf field: wire 0 varint, 2 bytes, 5 fixed32."""
    key = varint(number << 3 | wire)
    if wire == 0:
        return key + varint(value)
    if wire == 5:
        return key + int(value).to_bytes(4, "little")
    data = value.encode() if isinstance(value, str) else bytes(value)
    return key + varint(len(data)) + data


def pb_field(
    name: str, number: int, ftype: int, type_name: str = "", repeated: bool = False
) -> bytes:
    body = pb(1, name) + pb(3, number, 0) + pb(4, 3 if repeated else 1, 0) + pb(5, ftype, 0)
    if type_name:
        body += pb(6, type_name)
    return body


def foxglove_raw_image_descriptor() -> bytes:
    """Return a FileDescriptorSet of foxglove.RawImage and google.protobuf.Timestamp."""
    timestamp = (
        pb(1, "Timestamp") + pb(2, pb_field("seconds", 1, 3)) + pb(2, pb_field("nanos", 2, 5))
    )
    ts_file = pb(1, "google/protobuf/timestamp.proto") + pb(2, "google.protobuf") + pb(4, timestamp)
    fields = [
        pb_field("timestamp", 1, 11, ".google.protobuf.Timestamp"),
        pb_field("frame_id", 7, 9),
        pb_field("width", 2, 7),
        pb_field("height", 3, 7),
        pb_field("encoding", 4, 9),
        pb_field("step", 5, 7),
        pb_field("data", 6, 12),
    ]
    raw = pb(1, "RawImage") + b"".join(pb(2, f) for f in fields)
    img_file = pb(1, "foxglove/RawImage.proto") + pb(2, "foxglove") + pb(4, raw)
    return pb(1, ts_file) + pb(1, img_file)


def foxglove_raw_image(stamp_ns: int, rgb: npt.NDArray[np.uint8]) -> bytes:
    """Encode an rgb8 foxglove.RawImage protobuf message."""
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    height, width = rgb.shape[:2]
    return (
        pb(1, pb(1, sec, 0) + pb(2, nsec, 0))
        + pb(7, "cam")
        + pb(2, width, 5)
        + pb(3, height, 5)
        + pb(4, "rgb8")
        + pb(5, width * 3, 5)
        + pb(6, rgb.tobytes())
    )


def write_foxglove_protobuf(path: Path, spec: LogSpec) -> Path:
    """Write protobuf foxglove.RawImage frames beside CDR ToF zones and a CDR CameraInfo."""
    with path.open("wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="logmaker")
        cam_schema = writer.register_schema(
            "foxglove.RawImage", "protobuf", foxglove_raw_image_descriptor()
        )
        cam = writer.register_channel("/cam/image", "protobuf", cam_schema)
        cdr: dict[str, int] = {}
        for log_time, topic, msg in messages(spec):
            if topic == TOPICS["camera"]:
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                rgb = np.asarray(msg.data, np.uint8).reshape(spec.height, spec.width, 3)
                writer.add_message(
                    cam,
                    log_time=log_time,
                    data=foxglove_raw_image(stamp, rgb),
                    publish_time=log_time,
                )
                continue
            msgtype = msg.__msgtype__
            if topic not in cdr:
                text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
                schema = writer.register_schema(msgtype, "ros2msg", text.encode())
                cdr[topic] = writer.register_channel(topic, "cdr", schema)
            data = bytes(typestore().serialize_cdr(msg, msgtype))
            writer.add_message(cdr[topic], log_time=log_time, data=data, publish_time=log_time)
        writer.finish()
    return path
