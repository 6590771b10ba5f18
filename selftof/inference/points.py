"""Enhanced depth as a point cloud: back-projection and the `sensor_msgs/msg/PointCloud2` form."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from selftof.io.msgdefs import typestore
from selftof.io.writer import header_msg
from selftof.types import Intrinsics

__all__ = ["backproject", "pack_rgb", "point_cloud_msg"]

# sensor_msgs/msg/PointField.FLOAT32
_FLOAT32 = 7


def backproject(
    depth_m: npt.NDArray[np.float32], k: Intrinsics, stride: int = 1
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Return the points (N, 3) in the camera optical frame of every `stride`-th pixel with a
    finite, positive depth in `depth_m` (H, W), and their pixel rows and columns (N,).

    Pixel centres are at integer coordinates (OpenCV / ROS CameraInfo): x = (u - cx) / fx * z.
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    sub = depth_m[::stride, ::stride]
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(sub) & (sub > 0)
    rows, cols = np.nonzero(keep)
    rows = rows * stride
    cols = cols * stride
    z = depth_m[rows, cols].astype(np.float32)
    x = (cols - k.cx) / k.fx * z
    y = (rows - k.cy) / k.fy * z
    return np.stack([x, y, z], axis=1).astype(np.float32), rows, cols


def pack_rgb(rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
    """Pack (N, 3) uint8 colours into float32s whose bits are 0x00RRGGBB (PCL's `rgb` field)."""
    rgb = rgb.astype(np.uint32)
    packed = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    return packed.astype(np.uint32).view(np.float32)


def point_cloud_msg(
    stamp_ns: int,
    frame_id: str,
    points: npt.NDArray[np.float32],
    colors: npt.NDArray[np.uint8] | None = None,
) -> Any:
    """Return an unorganised sensor_msgs/msg/PointCloud2 of points (N, 3) in metres: float32
    fields x, y, z, and `rgb` (PCL packing) when colours (N, 3) are given."""
    types = typestore().types
    names = ["x", "y", "z"] + (["rgb"] if colors is not None else [])
    columns = [points[:, 0], points[:, 1], points[:, 2]]
    if colors is not None:
        columns.append(pack_rgb(colors))
    data = np.ascontiguousarray(np.stack(columns, axis=1), dtype="<f4")
    step = 4 * len(names)
    fields = [
        types["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=_FLOAT32, count=1)
        for i, n in enumerate(names)
    ]
    return types["sensor_msgs/msg/PointCloud2"](
        header=header_msg(stamp_ns, frame_id),
        height=1,
        width=int(points.shape[0]),
        fields=fields,
        is_bigendian=False,
        point_step=step,
        row_step=step * int(points.shape[0]),
        data=data.reshape(-1).view(np.uint8),
        is_dense=True,
    )
