"""Write a simulated session as a robot log, its camera frames rendered by a pool of workers.

The messages of every stream (`TOPICS`) in log-time order, a `/tf_static` with the ToF's true
mounting, and for MCAP a metadata record with the config. The file is the same for any number of
workers: frames are pure functions of the config and their index.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import signal
from collections.abc import Generator, Iterator
from contextlib import closing, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import torch

from selftof._version import __version__
from selftof.config import to_dict
from selftof.io.msgdefs import TOF_ZONES_TYPE, typestore
from selftof.io.writer import (
    LogWriter,
    camera_info_msg,
    compressed_image_msg,
    header_msg,
    image_msg,
    pose_stamped_msg,
)
from selftof.sim.camera import SimCamera, SimCameraFrame, encode_jpeg
from selftof.sim.tof import MM_PER_M, TOF_FRAME_ID, tof_image_intrinsics
from selftof.sim.trajectory import quaternion_xyzw
from selftof.types import ProgressCallback, ToFFrame

if TYPE_CHECKING:
    from selftof.sim.session import SimSession

__all__ = [
    "CAMERA_FRAME_ID",
    "SIM_PRODUCER",
    "TOPICS",
    "WORLD_FRAME_ID",
    "LogTally",
    "render_camera_frames",
    "torch_single_thread",
    "write_session_log",
]

SIM_PRODUCER = "selftof.sim"
"""The mark of a simulated log: its MCAP metadata record (with the config), a bag's producer."""
CAMERA_FRAME_ID = "camera_color_optical_frame"
WORLD_FRAME_ID = "world"

TOPICS = {
    "image": "/camera/color/image_raw",
    "image_jpeg": "/camera/color/image_raw/compressed",
    "camera_info": "/camera/color/camera_info",
    "tof_zones": "/tof/zones",
    "tof_image": "/tof/depth/image_raw",
    "tof_info": "/tof/depth/camera_info",
    "gt_depth": "/ground_truth/depth",
    "gt_pose": "/ground_truth/pose",
    "tf_static": "/tf_static",
}
"""Topic of every stream the simulator writes, by role."""

# Frames handed to a worker at a time: enough to hide the hand-over, few enough to stay in order.
_WORKER_CHUNK = 2

_FORKED_CAMERA: SimCamera | None = None


def render_camera_frames(
    camera: SimCamera, frames: int, workers: int = 1
) -> Generator[SimCameraFrame, None, None]:
    """Yield camera frames 0 to `frames - 1` in order, rendered by `workers` processes.

    Worker processes are forked (they inherit the camera and its scene); where fork is not
    available frames render in this process.
    """
    indices = range(frames)
    if workers <= 1 or frames < 2 or "fork" not in mp.get_all_start_methods():
        yield from (camera.frame(i) for i in indices)
        return
    global _FORKED_CAMERA
    _FORKED_CAMERA = camera
    try:
        with mp.get_context("fork").Pool(workers, initializer=_ignore_interrupts) as pool:
            yield from pool.imap(_render_in_worker, indices, chunksize=_WORKER_CHUNK)
    finally:
        _FORKED_CAMERA = None


def _ignore_interrupts() -> None:
    """Leave Ctrl-C to the parent, which stops the pool and discards the partial log."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _render_in_worker(index: int) -> SimCameraFrame:
    assert _FORKED_CAMERA is not None, "worker forked without a camera"
    return _FORKED_CAMERA.frame(index)


@contextmanager
def torch_single_thread() -> Iterator[None]:
    """Run torch on one thread for the duration.

    On a two-core machine torch's OpenMP workers keep spinning after each parallel region and
    starve the numpy renderer (measured here: a ToF frame 168 ms instead of 15 ms, a camera frame
    181 ms instead of 132 ms); the histogram of a 448 x 448 frame needs no threads.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _zones_msg(frame: ToFFrame, grid: int) -> Any:
    types = typestore().types
    fov_x, fov_y = frame.fov_deg or (0.0, 0.0)
    return types[TOF_ZONES_TYPE](
        header=header_msg(frame.stamp_ns, frame.frame_id),
        rows=grid,
        cols=grid,
        fov_x_deg=float(fov_x),
        fov_y_deg=float(fov_y),
        distance_mm=np.round(frame.depth_m.reshape(-1) * MM_PER_M).astype(np.int16),
        range_sigma_mm=np.round(frame.sigma_m.reshape(-1) * MM_PER_M).astype(np.uint16),
        target_status=frame.status.reshape(-1).astype(np.uint8),
    )


def _tf_static(stamp_ns: int, cam_T_tof: npt.NDArray[np.float64]) -> Any:
    """Return the TFMessage linking the camera optical frame to the ToF's (its true mounting)."""
    types = typestore().types
    x, y, z = (float(v) for v in cam_T_tof[:3, 3])
    qx, qy, qz, qw = (float(v) for v in quaternion_xyzw(cam_T_tof[:3, :3]))
    transform = types["geometry_msgs/msg/Transform"](
        translation=types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
        rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
    )
    # tf2: the child frame's pose in the parent frame, p_camera = cam_T_tof @ p_tof.
    link = types["geometry_msgs/msg/TransformStamped"](
        header=header_msg(stamp_ns, CAMERA_FRAME_ID),
        child_frame_id=TOF_FRAME_ID,
        transform=transform,
    )
    return types["tf2_msgs/msg/TFMessage"](transforms=[link])


@dataclass
class LogTally:
    """What `write_session_log` wrote."""

    messages: dict[str, int] = field(default_factory=dict)
    """Messages per topic."""
    valid_zones: int = 0
    """ToF zones with a valid status, of `zones` written."""
    zones: int = 0


def write_session_log(
    session: SimSession,
    out_path: Path | str,
    progress: ProgressCallback | None = None,
    overwrite: bool = False,
    workers: int = 1,
) -> LogTally:
    """Write every frame of `session` to a log at `out_path` (atomically), in log-time order.

    The caller has checked the output (`selftof.io.outputs.check_output`).
    """
    cfg = session.cfg
    events = session.events()
    tally = LogTally()
    counts = tally.messages
    tof_info = tof_image_intrinsics(cfg.tof.grid, cfg.tof.fov_deg)

    with (
        LogWriter(
            out_path,
            cfg.log_format,
            overwrite=overwrite,
            producer=SIM_PRODUCER,
            command="selftof simulate",
        ) as log,
        torch_single_thread(),
        closing(session.camera_frames(workers)) as camera_frames,
    ):

        def put(role: str, msg: object, log_time_ns: int) -> None:
            topic = TOPICS[role]
            log.write(topic, msg, log_time_ns)
            counts[topic] = counts.get(topic, 0) + 1

        if cfg.log_format == "mcap":
            log.add_metadata(
                SIM_PRODUCER,
                {"version": __version__, "seed": str(cfg.seed), "config": json.dumps(to_dict(cfg))},
            )
        first = session.camera_stamps_ns[0]
        put("tf_static", _tf_static(first, session.cam_T_tof), first)
        for done, (log_time, kind, index) in enumerate(events):
            if kind == "camera":
                frame = next(camera_frames)
                assert frame.index == index, "camera frames arrive in order"
                stamp = frame.stamp_ns
                if cfg.image_format == "jpeg":
                    data = encode_jpeg(frame.image_rgb, cfg.camera.jpeg_quality)
                    put("image_jpeg", compressed_image_msg(stamp, CAMERA_FRAME_ID, data), log_time)
                else:
                    put(
                        "image",
                        image_msg(stamp, CAMERA_FRAME_ID, frame.image_rgb, "rgb8"),
                        log_time,
                    )
                put(
                    "camera_info",
                    camera_info_msg(stamp, CAMERA_FRAME_ID, session.intrinsics),
                    log_time,
                )
                put("gt_depth", image_msg(stamp, CAMERA_FRAME_ID, frame.depth_m, "32FC1"), log_time)
                rotation = frame.world_T_cam[:3, :3]
                pose = pose_stamped_msg(
                    stamp, WORLD_FRAME_ID, frame.world_T_cam[:3, 3], quaternion_xyzw(rotation)
                )
                put("gt_pose", pose, log_time)
            else:
                tof = session.tof_frame(index)
                tally.valid_zones += int(tof.valid.sum())
                tally.zones += tof.valid.size
                if cfg.tof_format == "image":
                    depth = np.where(tof.valid, tof.depth_m, np.float32(np.nan)).astype(np.float32)
                    put(
                        "tof_image", image_msg(tof.stamp_ns, TOF_FRAME_ID, depth, "32FC1"), log_time
                    )
                    put("tof_info", camera_info_msg(tof.stamp_ns, TOF_FRAME_ID, tof_info), log_time)
                else:
                    put("tof_zones", _zones_msg(tof, cfg.tof.grid), log_time)
            if progress is not None:
                progress(done + 1, len(events))
    return tally
