"""A simulated recording session: scene, camera path, the two sensors' clocks, and the log.

`SimSession` builds everything a seed decides and renders any camera or ToF frame on demand;
`simulate_session` writes a whole session as a robot log. Random streams are separate per purpose
(world, ToF clock, each ToF frame's noise, each camera frame's noise), so switching one effect on
or off changes nothing else.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import signal
from collections.abc import Generator, Iterator
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from selftof._version import __version__
from selftof.config import to_dict
from selftof.geometry.tof_histogram import zone_peak_stats
from selftof.io.msgdefs import TOF_ZONES_TYPE, typestore
from selftof.io.writer import (
    LogWriter,
    camera_info_msg,
    compressed_image_msg,
    header_msg,
    image_msg,
    pose_stamped_msg,
)
from selftof.sim.config import SimConfig
from selftof.sim.render import Hits, RayGrid, Renderer
from selftof.sim.scene import Scene, furnish, make_room
from selftof.sim.trajectory import Trajectory, make_trajectory, quaternion_xyzw
from selftof.types import Intrinsics, ProgressCallback, ToFFrame

__all__ = [
    "CAMERA_FRAME_ID",
    "TOF_FRAME_ID",
    "TOPICS",
    "SimCameraFrame",
    "SimSession",
    "SimSummary",
    "simulate_session",
    "tof_image_intrinsics",
]

CAMERA_FRAME_ID = "camera_color_optical_frame"
TOF_FRAME_ID = "tof_optical_frame"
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

# ST status codes (VL53L5CX ULD): 5 valid, 9 valid with merged pulse, 1 signal too low,
# 255 no target.
STATUS_VALID, STATUS_MERGED, STATUS_LOW_SIGNAL, STATUS_NO_TARGET = 5, 9, 1, 255
_NS_PER_S = 1_000_000_000
_MM_PER_M = 1000.0
# A dropped zone reports "signal too low" (1) this often, "no target" (255) otherwise.
_DROP_LOW_SIGNAL_SHARE = 0.5
# int16 distance_mm holds at most 32.767 m.
_MAX_DISTANCE_MM = 32767
# Random streams, one per purpose (the second word of the seed sequence).
_STREAM_WORLD, _STREAM_TOF_CLOCK, _STREAM_TOF_FRAME, _STREAM_CAMERA_NOISE = range(4)
# Image noise comes from one pool per session, read at a random offset per frame.
_NOISE_POOL_FACTOR = 2
# Frames handed to a worker at a time: enough to hide the hand-over, few enough to stay in order.
_WORKER_CHUNK = 2
# Camera path sampling for the furniture keep-out, per second.
_PATH_SAMPLES_PER_S = 20


@dataclass(frozen=True)
class SimCameraFrame:
    """One rendered camera frame with its ground truth."""

    index: int
    stamp_ns: int
    image_rgb: npt.NDArray[np.uint8]
    """(H, W, 3) uint8 sRGB."""
    depth_m: npt.NDArray[np.float32]
    """(H, W) float32 z-depth in metres; NaN where no surface."""
    world_T_cam: npt.NDArray[np.float64]
    """(4, 4) pose of the camera optical frame in the world."""


@dataclass(frozen=True)
class SimSummary:
    """What `simulate_session` wrote."""

    path: str
    log_format: str
    frames: int
    tof_frames: int
    duration_s: float
    room_size_m: tuple[float, float, float]
    primitives: int
    mean_speed_m_s: float
    max_rate_deg_s: float
    valid_zone_fraction: float
    """Share of zones with status 5 or 9 over the session."""
    messages: dict[str, int]
    """Messages per topic."""


class SimSession:
    """The world a config's seed decides, rendered frame by frame on request."""

    def __init__(self, cfg: SimConfig) -> None:
        cfg.validate()
        self.cfg = cfg
        cam, tof = cfg.camera, cfg.tof
        self.intrinsics: Intrinsics = cam.intrinsics()
        self.duration_s = (cfg.frames - 1) / cam.rate_hz
        rng = np.random.default_rng([cfg.seed, _STREAM_WORLD])
        room_size = make_room(cfg.scene, rng)
        self.trajectory: Trajectory = make_trajectory(cfg.motion, rng, room_size, self.duration_s)
        path_t = np.linspace(
            0.0, self.duration_s, max(2, int(self.duration_s * _PATH_SAMPLES_PER_S))
        )
        path_xy = self.trajectory.position(path_t)[:, :2]
        self.scene: Scene = furnish(cfg.scene, rng, room_size, path_xy)
        self.renderer = Renderer(self.scene, cfg.motion.near_m)
        self.camera_grid = RayGrid.from_intrinsics(self.intrinsics)
        self.tof_grid = RayGrid.square_fov(tof.fov_deg, tof.rays_across)

        self.camera_times_s = np.arange(cfg.frames, dtype=np.float64) / cam.rate_hz
        self.camera_stamps_ns = [cfg.start_time_ns + _ns(t) for t in self.camera_times_s]
        clock = np.random.default_rng([cfg.seed, _STREAM_TOF_CLOCK])
        period = 1.0 / tof.rate_hz
        offset = clock.uniform(0.0, period) if tof.clock_offset_s is None else tof.clock_offset_s
        count = max(0, math.floor((self.duration_s - offset) * tof.rate_hz + 1e-9) + 1)
        jitter = np.clip(clock.standard_normal(count), -3.0, 3.0) * tof.jitter_std_s
        times = np.sort(offset + np.arange(count) / tof.rate_hz + jitter)
        self.tof_times_s = times[(times >= 0.0) & (times <= self.duration_s)]
        self.tof_stamps_ns = [cfg.start_time_ns + _ns(t) for t in self.tof_times_s]

        pixels = cam.height * cam.width * 3
        noise_rng = np.random.default_rng([cfg.seed, _STREAM_CAMERA_NOISE])
        self._noise_pool = (
            noise_rng.standard_normal(pixels * _NOISE_POOL_FACTOR) * (cam.noise_std * 255.0)
        ).astype(np.float32)

    def camera_frame(self, index: int) -> SimCameraFrame:
        """Render camera frame `index`: image, depth and pose."""
        cam = self.cfg.camera
        pose = self.trajectory.world_T_cam(self.camera_times_s[index : index + 1])[0]
        hits = self.renderer.cast(self.camera_grid, pose)
        noise = None
        if cam.noise_std > 0:
            pixels = cam.height * cam.width * 3
            rng = np.random.default_rng([self.cfg.seed, _STREAM_CAMERA_NOISE, index])
            offset = int(rng.integers(0, pixels * (_NOISE_POOL_FACTOR - 1) + 1))
            noise = self._noise_pool[offset : offset + pixels]
        rgb = self.renderer.image(hits, cam.exposure, noise)
        depth = hits.depth_m.copy()
        depth[~np.isfinite(depth)] = np.nan
        return SimCameraFrame(
            index=index,
            stamp_ns=self.camera_stamps_ns[index],
            image_rgb=rgb,
            depth_m=depth,
            world_T_cam=pose,
        )

    def tof_hits(self, index: int) -> Hits:
        """Cast the ToF's rays at its stamp `index` (the depth its zones histogram)."""
        pose = self.trajectory.world_T_cam(self.tof_times_s[index : index + 1])[0]
        return self.renderer.cast(self.tof_grid, pose)

    def tof_frame(self, index: int) -> ToFFrame:
        """Measure ToF frame `index` as the VL53L5CX reports it (DELTAR's zone model)."""
        tof = self.cfg.tof
        depth = self.tof_hits(index).depth_m
        depth = np.where(np.isfinite(depth), depth, np.float32(0.0))
        stats = zone_peak_stats(
            torch.from_numpy(depth)[None, None],
            (tof.grid, tof.grid),
            bin_m=tof.bin_m,
            max_range_m=tof.max_range_m,
            min_count=tof.min_count,
        )
        mean = stats.mean_m[0].numpy().astype(np.float64)
        sigma = stats.sigma_m[0].numpy().astype(np.float64)
        valid = stats.valid[0].numpy().copy()
        status = np.where(
            valid,
            np.where(stats.n_peaks[0].numpy() > 1, STATUS_MERGED, STATUS_VALID),
            STATUS_NO_TARGET,
        )
        rng = np.random.default_rng([self.cfg.seed, _STREAM_TOF_FRAME, index])
        noise = rng.standard_normal(mean.shape)
        dropped = rng.uniform(size=mean.shape) < tof.drop_rate
        drop_status = np.where(
            rng.uniform(size=mean.shape) < _DROP_LOW_SIGNAL_SHARE,
            STATUS_LOW_SIGNAL,
            STATUS_NO_TARGET,
        )
        if tof.range_noise:
            mean = mean + noise * tof.range_noise_sigma_scale * sigma
        status = np.where(valid & dropped, drop_status, status)
        valid &= ~dropped
        distance_mm = np.where(valid, np.clip(np.round(mean * _MM_PER_M), 1, _MAX_DISTANCE_MM), 0)
        sigma_mm = np.where(valid, np.round(sigma * _MM_PER_M), 0)
        return ToFFrame(
            stamp_ns=self.tof_stamps_ns[index],
            depth_m=(distance_mm / _MM_PER_M).astype(np.float32),
            valid=valid,
            sigma_m=(sigma_mm / _MM_PER_M).astype(np.float32),
            status=status.astype(np.uint8),
            fov_deg=(tof.fov_deg, tof.fov_deg),
            frame_id=TOF_FRAME_ID,
        )

    def camera_frames(self, workers: int = 1) -> Generator[SimCameraFrame, None, None]:
        """Yield every camera frame in order, rendered by `workers` processes.

        Frames are pure functions of the config and their index, so the output does not depend
        on `workers`. Worker processes are forked (they inherit this session); where fork is not
        available frames render in this process.
        """
        indices = range(self.cfg.frames)
        if workers <= 1 or self.cfg.frames < 2 or "fork" not in mp.get_all_start_methods():
            yield from (self.camera_frame(i) for i in indices)
            return
        global _FORKED_SESSION
        _FORKED_SESSION = self
        try:
            with mp.get_context("fork").Pool(workers, initializer=_ignore_interrupts) as pool:
                yield from pool.imap(_render_in_worker, indices, chunksize=_WORKER_CHUNK)
        finally:
            _FORKED_SESSION = None

    def events(self) -> list[tuple[int, str, int]]:
        """Return (log time ns, "camera" | "tof", index) for every frame, in log-time order."""
        cam_lat = _ns(self.cfg.camera.latency_s)
        tof_lat = _ns(self.cfg.tof.latency_s)
        out = [(s + cam_lat, "camera", i) for i, s in enumerate(self.camera_stamps_ns)]
        out += [(s + tof_lat, "tof", k) for k, s in enumerate(self.tof_stamps_ns)]
        return sorted(out)


_FORKED_SESSION: SimSession | None = None


def _ignore_interrupts() -> None:
    """Leave Ctrl-C to the parent, which stops the pool and discards the partial log."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _render_in_worker(index: int) -> SimCameraFrame:
    assert _FORKED_SESSION is not None, "worker forked without a session"
    return _FORKED_SESSION.camera_frame(index)


@contextmanager
def _torch_single_thread() -> Iterator[None]:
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


def _ns(seconds: float) -> int:
    return round(float(seconds) * _NS_PER_S)


def _jpeg(rgb: npt.NDArray[np.uint8], quality: int) -> bytes:
    import cv2

    ok, data = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 image
        raise RuntimeError("JPEG encoding failed")
    return bytes(data.tobytes())


def _zones_msg(frame: ToFFrame, grid: int) -> Any:
    types = typestore().types
    fov_x, fov_y = frame.fov_deg or (0.0, 0.0)
    return types[TOF_ZONES_TYPE](
        header=header_msg(frame.stamp_ns, frame.frame_id),
        rows=grid,
        cols=grid,
        fov_x_deg=float(fov_x),
        fov_y_deg=float(fov_y),
        distance_mm=np.round(frame.depth_m.reshape(-1) * _MM_PER_M).astype(np.int16),
        range_sigma_mm=np.round(frame.sigma_m.reshape(-1) * _MM_PER_M).astype(np.uint16),
        target_status=frame.status.reshape(-1).astype(np.uint8),
    )


def tof_image_intrinsics(grid: int, fov_deg: float) -> Intrinsics:
    """Return the ToF image's CameraInfo intrinsics as skhbk/vl53l5cx_ros2 publishes them."""
    c = (grid - 1) / 2.0
    f = c / math.tan(math.radians(fov_deg) / 2.0)
    return Intrinsics(f, f, c, c, grid, grid)


def _tf_static(stamp_ns: int) -> Any:
    types = typestore().types
    identity = types["geometry_msgs/msg/Transform"](
        translation=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        rotation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    # The ToF is co-located with the camera and looks the same way.
    link = types["geometry_msgs/msg/TransformStamped"](
        header=header_msg(stamp_ns, CAMERA_FRAME_ID),
        child_frame_id=TOF_FRAME_ID,
        transform=identity,
    )
    return types["tf2_msgs/msg/TFMessage"](transforms=[link])


def simulate_session(
    cfg: SimConfig,
    out_path: Path | str,
    progress: ProgressCallback | None = None,
    overwrite: bool = False,
    workers: int = 1,
) -> SimSummary:
    """Render a whole session and write it as a log at `out_path` (atomically).

    `workers` processes render the camera frames (the file is the same for any number).
    """
    session = SimSession(cfg)
    events = session.events()
    counts: dict[str, int] = {}
    valid_zones = 0
    zones = 0
    tof_info = tof_image_intrinsics(cfg.tof.grid, cfg.tof.fov_deg)

    with (
        LogWriter(out_path, cfg.log_format, overwrite=overwrite) as log,
        _torch_single_thread(),
        closing(session.camera_frames(workers)) as camera_frames,
    ):

        def put(role: str, msg: object, log_time_ns: int) -> None:
            topic = TOPICS[role]
            log.write(topic, msg, log_time_ns)
            counts[topic] = counts.get(topic, 0) + 1

        if cfg.log_format == "mcap":
            log.add_metadata(
                "selftof.sim",
                {"version": __version__, "seed": str(cfg.seed), "config": json.dumps(to_dict(cfg))},
            )
        first = session.camera_stamps_ns[0]
        put("tf_static", _tf_static(first), first)
        for done, (log_time, kind, index) in enumerate(events):
            if kind == "camera":
                frame = next(camera_frames)
                assert frame.index == index, "camera frames arrive in order"
                stamp = frame.stamp_ns
                if cfg.image_format == "jpeg":
                    data = _jpeg(frame.image_rgb, cfg.camera.jpeg_quality)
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
                valid_zones += int(tof.valid.sum())
                zones += tof.valid.size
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

    t = session.camera_times_s
    speed = np.linalg.norm(session.trajectory.velocity(t), axis=1) if len(t) else np.zeros(1)
    rates = session.trajectory.angular_rate(t) if len(t) else np.zeros(1)
    size = session.scene.room.size_m
    return SimSummary(
        path=str(out_path),
        log_format=cfg.log_format,
        frames=cfg.frames,
        tof_frames=len(session.tof_stamps_ns),
        duration_s=session.duration_s,
        room_size_m=(float(size[0]), float(size[1]), float(size[2])),
        primitives=len(session.scene.primitives),
        mean_speed_m_s=float(speed.mean()),
        max_rate_deg_s=float(np.degrees(rates.max())),
        valid_zone_fraction=valid_zones / zones if zones else 0.0,
        messages=counts,
    )
