"""Test helper: write a small session log with known content, and read `.rrd` files back.

The scene is a wall facing the camera at `WALL_M`: ground truth is `WALL_M` everywhere, the
enhanced depth `ENHANCED_M` (abs-rel exactly `ENHANCED_M / WALL_M - 1`), the ToF zones `WALL_M`
except `NO_TARGET_ZONE` (status 255) and `FLAGGED_ZONE` (status 3, sigma threshold). The camera
moves along x by `STEP_M` per frame; its image is a colour ramp (red = column, green = row).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from selftof.data.config import LayoutConfig
from selftof.data.layout import make_layout
from selftof.inference.enhance import EnhanceConfig
from selftof.io.msgdefs import TOF_ZONES_TYPE, typestore
from selftof.io.writer import (
    LogWriter,
    camera_info_msg,
    compressed_image_msg,
    header_msg,
    image_msg,
    pose_stamped_msg,
)
from selftof.types import Intrinsics

T0_NS = 1_700_000_000 * 1_000_000_000
CAMERA_PERIOD_NS = 33_333_333
WIDTH, HEIGHT = 64, 48
K = Intrinsics(64.0, 64.0, (WIDTH - 1) / 2, (HEIGHT - 1) / 2, WIDTH, HEIGHT)
MODEL_SIZE = 32
WALL_M = 2.0
ENHANCED_M = 2.2
STEP_M = 0.1
NO_TARGET_ZONE = (0, 0)
FLAGGED_ZONE = (3, 4)
GRID = (8, 8)


def ramp_image() -> npt.NDArray[np.uint8]:
    """Return the camera image: red = 4 * column, green = 5 * row, blue = 77."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH]
    return np.stack([4 * u, 5 * v, np.full_like(u, 77)], axis=-1).astype(np.uint8)


def jpeg_bytes() -> bytes:
    """Return the camera image as a JPEG file's bytes."""
    import cv2

    ok, data = cv2.imencode(".jpg", ramp_image()[:, :, ::-1])
    assert ok
    return bytes(data.tobytes())


def model_intrinsics() -> Intrinsics:
    """Return the intrinsics of enhanced depth at the model input size (the fov layout)."""
    layout = make_layout(LayoutConfig(width=MODEL_SIZE, height=MODEL_SIZE), K, GRID)
    return layout.intrinsics(K)


def _zones_msg(stamp_ns: int) -> Any:
    rows, cols = GRID
    distance = np.full(GRID, int(WALL_M * 1000), np.int16)
    status = np.full(GRID, 5, np.uint8)
    status[NO_TARGET_ZONE] = 255
    distance[NO_TARGET_ZONE] = 0
    status[FLAGGED_ZONE] = 3
    return typestore().types[TOF_ZONES_TYPE](
        header=header_msg(stamp_ns, "tof_optical_frame"),
        rows=rows,
        cols=cols,
        fov_x_deg=45.0,
        fov_y_deg=45.0,
        distance_mm=distance.reshape(-1),
        range_sigma_mm=np.full(rows * cols, 10, np.uint16),
        target_status=status.reshape(-1),
    )


def write_session(
    path: Path,
    frames: int = 6,
    *,
    gt: bool = True,
    pose: bool = True,
    enhanced: Literal["none", "camera", "model", "no-info"] = "model",
    depth_first: bool = False,
    stamp_offset_ns: int = 0,
    jpeg: bool = False,
    cut_jpeg_frame: int | None = None,
    depth_topic: str = "/selftof/depth",
    quaternion_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
) -> Path:
    """Write a session log: camera + info (30 Hz), ToF zones (15 Hz), optional ground truth,
    pose and enhanced depth (at the camera's grid, the model input's, or without its info).

    `depth_first` writes the depth images before their camera frame at the same log time;
    `stamp_offset_ns` stamps the depth images off their camera frame's stamp; `jpeg` writes the
    camera as JPEG CompressedImage (`jpeg_bytes()`), with frame `cut_jpeg_frame` truncated.
    """
    depth_K = model_intrinsics() if enhanced in ("model", "no-info") else K
    image = ramp_image()
    with LogWriter(path, "mcap") as log:
        for i in range(frames):
            stamp = T0_NS + i * CAMERA_PERIOD_NS
            t = stamp + 1_000_000
            depth_stamp = stamp + stamp_offset_ns
            extra: list[tuple[str, Any]] = []
            if gt:
                wall = np.full((HEIGHT, WIDTH), WALL_M, np.float32)
                extra.append(
                    (
                        "/ground_truth/depth",
                        image_msg(depth_stamp, "camera_color_optical_frame", wall, "32FC1"),
                    )
                )
            if enhanced != "none":
                dense = np.full((depth_K.height, depth_K.width), ENHANCED_M, np.float32)
                extra.append(
                    (
                        depth_topic,
                        image_msg(depth_stamp, "camera_color_optical_frame", dense, "32FC1"),
                    )
                )
                if enhanced != "no-info":
                    extra.append(
                        (
                            # Where enhance writes it.
                            EnhanceConfig(depth_topic=depth_topic).info_topic,
                            camera_info_msg(depth_stamp, "camera_color_optical_frame", depth_K),
                        )
                    )
            if jpeg:
                data = jpeg_bytes()[: 100 if i == cut_jpeg_frame else None]
                topic = "/camera/color/image_raw/compressed"
                msg = compressed_image_msg(stamp, "camera_color_optical_frame", data)
            else:
                topic = "/camera/color/image_raw"
                msg = image_msg(stamp, "camera_color_optical_frame", image, "rgb8")
            camera = [
                (topic, msg),
                (
                    "/camera/color/camera_info",
                    camera_info_msg(stamp, "camera_color_optical_frame", K),
                ),
            ]
            if pose:
                camera.append(
                    (
                        "/ground_truth/pose",
                        pose_stamped_msg(
                            stamp, "world", [STEP_M * i, 0.0, 0.0], list(quaternion_xyzw)
                        ),
                    )
                )
            for topic, msg in (extra + camera) if depth_first else (camera + extra):
                log.write(topic, msg, t)
            if i % 2 == 0:
                tof_stamp = stamp + 5_000_000
                log.write("/tof/zones", _zones_msg(tof_stamp), tof_stamp + 4_000_000)
    return path


@dataclass
class Rows:
    """Everything an `.rrd` recording holds for one entity: its columns, row by row."""

    columns: dict[str, list[Any]]

    @property
    def count(self) -> int:
        return max((len(v) for v in self.columns.values()), default=0)


def read_rrd(path: Path) -> dict[str, Rows]:
    """Return the recording's rows per entity path (blueprint excluded), in logging order.

    A column is None in the rows that do not hold it.
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    found: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        table = {}
        for name in batch.schema.names:
            column = batch.column(name)
            if pa.types.is_timestamp(column.type):
                column = column.cast(pa.int64())
            table[name] = column.to_pylist()
        for i in range(batch.num_rows):
            found[chunk.entity_path].append({name: values[i] for name, values in table.items()})
    out = {}
    for entity, rows in found.items():
        # Row ids are time-ordered (TUIDs, big-endian): sorting them restores logging order.
        rows.sort(key=lambda row: bytes(row.get("rerun.controls.RowId") or b""))
        names = sorted({name for row in rows for name in row})
        out[entity] = Rows({name: [row.get(name) for row in rows] for name in names})
    return out
