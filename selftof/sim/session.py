"""A simulated recording session: scene, camera path, the two sensors' clocks, and the log.

`SimSession` builds everything a seed decides and renders any camera or ToF frame on demand;
`simulate_session` writes a whole session as a robot log. Random streams are separate per purpose
(world, ToF clock, ToF mounting, each ToF frame's noise, each camera frame's noise), so switching
one effect on or off changes nothing else.

The camera: linear radiance, then vignetting, auto exposure and white balance gains, motion blur
along each pixel's motion during the shutter time, the tone curve, read and shot noise, 8-bit
rounding and a JPEG round trip. The ToF: its own pose (a few cm beside the camera, slightly
turned), DELTAR's dominant histogram peak per zone, a return signal from reflectance, incidence
and range that drops weak zones and sets the range noise, and ST's status codes.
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
from selftof.io.outputs import check_output
from selftof.io.writer import (
    LogWriter,
    camera_info_msg,
    compressed_image_msg,
    header_msg,
    image_msg,
    log_output,
    pose_stamped_msg,
)
from selftof.sim.config import SimConfig
from selftof.sim.render import Hits, RayGrid, Renderer
from selftof.sim.scene import Scene, furnish, make_room
from selftof.sim.trajectory import Trajectory, make_trajectory, quaternion_xyzw, stop_fraction
from selftof.types import Intrinsics, ProgressCallback, ToFFrame

__all__ = [
    "CAMERA_FRAME_ID",
    "SIM_PRODUCER",
    "TOF_FRAME_ID",
    "TOPICS",
    "SimCameraFrame",
    "SimSession",
    "SimSummary",
    "ToFRays",
    "simulate_session",
    "tof_image_intrinsics",
]

SIM_PRODUCER = "selftof.sim"
"""The mark of a simulated log: its MCAP metadata record (with the config), a bag's producer."""
CAMERA_FRAME_ID = "camera_color_optical_frame"
TOF_FRAME_ID = "tof_optical_frame"
WORLD_FRAME_ID = "world"

F32 = npt.NDArray[np.float32]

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
(
    _STREAM_WORLD,
    _STREAM_TOF_CLOCK,
    _STREAM_TOF_FRAME,
    _STREAM_CAMERA_NOISE,
    _STREAM_TOF_MOUNT,
    _STREAM_TOF_BIAS,
) = range(6)
# A white target for the ToF's range figures (ST's datasheets range on 88 % white).
_WHITE_REFLECTANCE = 0.88
# Rec. 709 luminance weights, for a material's brightness and the auto exposure's meter.
_LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
# The auto exposure and white balance meter the scene on a coarse grid of this many rays across.
_METER_RAYS = 40
# A box room has six faces.
_ROOM_FACES = 6
# Motion blur below this length (pixels) is not worth a sample.
_MIN_BLUR_PX = 0.5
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
class ToFRays:
    """The ToF's ray samples of one frame, on its (H, W) grid over the field of view."""

    depth_m: F32
    """(H, W) z-depth in the ToF frame, metres; 0 where a ray hits nothing."""
    signal: npt.NDArray[np.float64]
    """(H, W) each ray's return (see `SimSession._ray_signal`)."""
    surface: npt.NDArray[np.int64]
    """(H, W) which surface each ray hit: room faces 0-5, the scene's primitive k at k + 6; -1
    where none."""


def _surface_ids(hits: Hits) -> npt.NDArray[np.int64]:
    """Return (H, W) the surface each ray hit: the room's faces 0-5 (x=0, x=Lx, y=0, y=Ly,
    floor, ceiling), primitive k (hits.prim k + 1) at k + 6; -1 where nothing."""
    prim = hits.prim.astype(np.int64)
    axis = hits.room_axis.astype(np.int64)
    ahead = np.take_along_axis(hits.dirs, axis[None], axis=0)[0] > 0
    out: npt.NDArray[np.int64] = np.where(
        prim == 0, 2 * axis + ahead, np.where(prim > 0, prim + _ROOM_FACES - 1, -1)
    )
    return out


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
    motion_profile: str = "handheld"
    """The session's camera motion: handheld or robot."""
    still_fraction: float = 0.0
    """Share of camera frames taken while the camera stood still (a robot's stops)."""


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
        self._noise_pool = noise_rng.standard_normal(pixels * _NOISE_POOL_FACTOR).astype(np.float32)
        self.cam_T_tof = _mount(cfg)
        """(4, 4) pose of the ToF optical frame in the camera optical frame."""
        bias_rng = np.random.default_rng([cfg.seed, _STREAM_TOF_BIAS])
        self.zone_gain = 1.0 + tof.zone_bias * bias_rng.standard_normal((tof.grid, tof.grid))
        """(grid, grid) each zone's systematic range factor for the session."""
        self._ir = np.array([m.ir_reflectance for m in self.scene.materials], np.float64)
        self._vignette = _vignette(self.intrinsics, cam.vignetting)
        self.gains = self._auto_gains()
        """(frames, 3) per-channel gains of the auto exposure and white balance, per frame."""

    def camera_frame(self, index: int) -> SimCameraFrame:
        """Render camera frame `index`: image, depth and pose."""
        cam = self.cfg.camera
        time_s = self.camera_times_s[index]
        pose = self.trajectory.world_T_cam(np.array([time_s]))[0]
        hits = self.renderer.cast(self.camera_grid, pose)
        radiance = self.renderer.shade(hits)
        radiance *= (self.gains[index] * np.float32(cam.exposure))[None, None, :]
        if self._vignette is not None:
            radiance *= self._vignette[:, :, None]
        if cam.motion_blur and cam.exposure_time_s > 0:
            radiance = self._blur(radiance, hits, time_s)
        noise = None
        if cam.noise_std > 0 or cam.shot_noise > 0:
            pixels = cam.height * cam.width * 3
            rng = np.random.default_rng([self.cfg.seed, _STREAM_CAMERA_NOISE, index])
            offset = int(rng.integers(0, pixels * (_NOISE_POOL_FACTOR - 1) + 1))
            noise = self._noise_pool[offset : offset + pixels]
        rgb = self.renderer.to_srgb(radiance, noise, cam.noise_std, cam.shot_noise)
        if cam.jpeg_artefacts and self.cfg.image_format == "raw":
            rgb = _jpeg_round_trip(rgb, cam.jpeg_quality)
        depth = hits.depth_m.copy()
        depth[~np.isfinite(depth)] = np.nan
        return SimCameraFrame(
            index=index,
            stamp_ns=self.camera_stamps_ns[index],
            image_rgb=rgb,
            depth_m=depth,
            world_T_cam=pose,
        )

    def _auto_gains(self) -> npt.NDArray[np.float32]:
        """Return (frames, 3) channel gains: auto exposure times auto white balance, lagged.

        Each frame's scene is metered on a coarse grid (its mean linear RGB); the exposure aims
        to undo `auto_exposure_strength` of the change of mean brightness since the first
        frame, the white balance `auto_white_balance_strength` of the colour cast (grey world),
        both through a first-order lag of `auto_time_constant_s`. A still view keeps its gains.
        """
        cam = self.cfg.camera
        frames = self.cfg.frames
        if not (cam.auto_exposure or cam.auto_white_balance):
            return np.ones((frames, 3), np.float32)
        scale = _METER_RAYS / cam.width
        meter = RayGrid.from_intrinsics(
            Intrinsics(
                self.intrinsics.fx * scale,
                self.intrinsics.fy * scale,
                (self.intrinsics.cx + 0.5) * scale - 0.5,
                (self.intrinsics.cy + 0.5) * scale - 0.5,
                _METER_RAYS,
                max(1, round(cam.height * scale)),
            )
        )
        poses = self.trajectory.world_T_cam(self.camera_times_s)
        means = np.empty((frames, 3), np.float64)
        for i, pose in enumerate(poses):
            radiance = self.renderer.shade(self.renderer.cast(meter, pose))
            means[i] = radiance.reshape(-1, 3).mean(axis=0)
        means = np.maximum(means, 1e-6)
        luma = means @ _LUMA.astype(np.float64)
        target = np.zeros((frames, 3))
        if cam.auto_exposure:
            target += cam.auto_exposure_strength * np.log(luma[0] / luma)[:, None]
        if cam.auto_white_balance:
            target += cam.auto_white_balance_strength * np.log(luma[:, None] / means)
        alpha = 1.0 - math.exp(-1.0 / (cam.rate_hz * cam.auto_time_constant_s))
        log_gain = np.empty_like(target)
        log_gain[0] = target[0]
        for i in range(1, frames):
            log_gain[i] = log_gain[i - 1] + alpha * (target[i] - log_gain[i - 1])
        gains: npt.NDArray[np.float32] = np.exp(log_gain).astype(np.float32)
        return gains

    def _blur(self, radiance: F32, hits: Hits, time_s: float) -> F32:
        """Return radiance averaged along each pixel's image motion over the shutter time.

        Each pixel's surface point is projected at the shutter's opening and closing; the frame
        is resampled at points spread evenly along that motion and averaged. It is the blur of
        the one rendered view (no disocclusion), at a few resamplings instead of a render per
        sub-frame.
        """
        import cv2

        cam = self.cfg.camera
        intr = self.intrinsics
        half = cam.exposure_time_s / 2.0
        poses = self.trajectory.world_T_cam(np.array([time_s - half, time_s + half]))
        # The pixels' surface points, relative to the camera at mid-exposure (world axes).
        rel = hits.dirs * hits.depth_m[None]
        ends = []
        for pose in poses:
            rot = pose[:3, :3].astype(np.float32)
            shift = (pose[:3, 3] - hits.origin_m).astype(np.float32)
            # Camera coordinates at that instant: R^T (p - o), one axis at a time.
            x, y, z = (
                rot[0, a] * (rel[0] - shift[0])
                + rot[1, a] * (rel[1] - shift[1])
                + rot[2, a] * (rel[2] - shift[2])
                for a in range(3)
            )
            with np.errstate(divide="ignore", invalid="ignore"):
                ends.append((np.float32(intr.fx) * x / z, np.float32(intr.fy) * y / z))
        flow_u = ends[1][0] - ends[0][0]
        flow_v = ends[1][1] - ends[0][1]
        bad = ~(np.isfinite(flow_u) & np.isfinite(flow_v))
        flow_u[bad] = 0.0
        flow_v[bad] = 0.0
        length = float(np.sqrt(np.max(flow_u * flow_u + flow_v * flow_v)))
        if length < _MIN_BLUR_PX:
            return radiance
        samples = int(min(cam.motion_blur_max_samples, math.ceil(length) + 1))
        cols, rows = self._pixel_grid()
        out = np.zeros_like(radiance)
        for s in np.linspace(-0.5, 0.5, samples, dtype=np.float32):
            out += cv2.remap(
                radiance,
                cols - s * flow_u,
                rows - s * flow_v,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
        out *= np.float32(1.0 / samples)
        return out

    def _pixel_grid(self) -> tuple[F32, F32]:
        """Return (H, W) float32 column and row coordinates of the camera's pixels.

        Made once per session and kept on it (a `functools.cache` on the method kept every
        session alive for the life of the process: 12 GB after ~120 rooms in one worker)."""
        grid: tuple[F32, F32] | None = getattr(self, "_grid_cache", None)
        if grid is None:
            rows, cols = np.mgrid[0 : self.intrinsics.height, 0 : self.intrinsics.width]
            grid = (cols.astype(np.float32), rows.astype(np.float32))
            self._grid_cache = grid
        return grid

    def tof_pose(self, index: int, time_offset_s: float = 0.0) -> npt.NDArray[np.float64]:
        """Return (4, 4) world_T_tof at ToF stamp `index` (plus `time_offset_s`)."""
        t = self.tof_times_s[index : index + 1] + time_offset_s
        out: npt.NDArray[np.float64] = self.trajectory.world_T_cam(t)[0] @ self.cam_T_tof
        return out

    def tof_rays(self, index: int) -> ToFRays:
        """Cast the ToF's rays for frame `index`: what its zones histogram.

        The sensor integrates over `integration_s` around its stamp: the rows of the ray grid
        are split into `integration_samples` interleaved sets, each cast at its own instant,
        so every zone mixes the whole window (the cost of one cast).
        """
        tof = self.cfg.tof
        grid = self.tof_grid
        samples = tof.integration_samples if tof.integration_s > 0 else 1
        shape = (grid.height, grid.width)
        depth = np.zeros(shape, np.float32)
        signal = np.zeros(shape, np.float64)
        surface = np.full(shape, -1, np.int64)
        for k in range(samples):
            offset = ((k + 0.5) / samples - 0.5) * tof.integration_s
            sub = RayGrid(
                grid.x0,
                grid.dx,
                grid.width,
                grid.y0 + k * grid.dy,
                samples * grid.dy,
                len(range(k, grid.height, samples)),
            )
            hits = self.renderer.cast(sub, self.tof_pose(index, offset))
            depth[k::samples] = np.where(np.isfinite(hits.depth_m), hits.depth_m, 0.0)
            signal[k::samples] = self._ray_signal(hits)
            surface[k::samples] = _surface_ids(hits)
        return ToFRays(depth, signal, surface)

    def _ray_signal(self, hits: Hits) -> npt.NDArray[np.float64]:
        """Return (H, W) each ray's return: reflectance at 940 nm x cos(incidence) / range^2.

        The Lambertian return of a surface patch filling the ray's share of the zone: 1 for a
        perfect white surface facing the sensor 1 m away; 0 where a ray hits nothing.
        """
        order, mat, cos, range_m = self.renderer.incidence(hits)
        cos /= range_m
        cos /= range_m
        out = np.zeros(hits.depth_m.size, np.float64)
        out[order] = self._ir.take(mat) * cos
        return out.reshape(hits.depth_m.shape)

    def tof_frame(self, index: int) -> ToFFrame:
        """Measure ToF frame `index` as the VL53L5CX reports it (DELTAR's zone model)."""
        tof = self.cfg.tof
        rays = self.tof_rays(index)
        stats = zone_peak_stats(
            torch.from_numpy(rays.depth_m)[None, None],
            (tof.grid, tof.grid),
            bin_m=tof.bin_m,
            max_range_m=tof.max_range_m,
            min_count=tof.min_count,
        )
        mean = stats.mean_m[0].numpy().astype(np.float64)
        spread = stats.sigma_m[0].numpy().astype(np.float64)
        valid = stats.valid[0].numpy().copy()
        in_peak = stats.in_peak[0, 0].numpy()
        zone_ids = self._zone_ids()
        # The zone's return: its kept peak's rays (the others return nothing to it), per ray.
        signal = np.bincount(
            zone_ids[in_peak], weights=rays.signal[in_peak], minlength=tof.grid**2
        ).reshape(tof.grid, tof.grid) / (in_peak.size / tof.grid**2)
        status = np.full(valid.shape, STATUS_VALID, dtype=np.int64)
        if tof.merged_status:
            status[self._merged(rays, in_peak, zone_ids)] = STATUS_MERGED
        status[~valid] = STATUS_NO_TARGET
        threshold = _WHITE_REFLECTANCE / tof.white_range_m**2
        if tof.signal_dropouts:
            weak = valid & (signal < threshold)
            status[weak] = STATUS_LOW_SIGNAL
            valid &= ~weak
        # Shot-noise-limited ranging: sigma grows as 1 / sqrt(signal) towards the threshold.
        noise_sigma = tof.noise_at_threshold_m * np.sqrt(threshold / np.maximum(signal, 1e-12))
        noise_sigma = np.maximum(noise_sigma, tof.noise_floor_m)
        sigma = np.sqrt(spread**2 + noise_sigma**2) if tof.range_noise else spread
        rng = np.random.default_rng([self.cfg.seed, _STREAM_TOF_FRAME, index])
        noise = rng.standard_normal(mean.shape)
        dropped = rng.uniform(size=mean.shape) < tof.drop_rate
        drop_status = np.where(
            rng.uniform(size=mean.shape) < _DROP_LOW_SIGNAL_SHARE,
            STATUS_LOW_SIGNAL,
            STATUS_NO_TARGET,
        )
        mean = mean * self.zone_gain
        if tof.range_noise:
            mean = mean + noise * noise_sigma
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

    def _zone_ids(self) -> npt.NDArray[np.int64]:
        """Return (H, W) the zone index (row-major) of every ToF ray."""
        grid, rays = self.cfg.tof.grid, self.cfg.tof.rays_across
        per_zone = rays // grid
        zone = np.arange(rays) // per_zone
        out: npt.NDArray[np.int64] = zone[:, None] * grid + zone[None, :]
        return out

    def _merged(
        self, rays: ToFRays, in_peak: npt.NDArray[np.bool_], zone_ids: npt.NDArray[np.int64]
    ) -> npt.NDArray[np.bool_]:
        """Return (grid, grid) zones whose kept peak merges surfaces at different depths.

        A surface is a primitive or a wall of the room; those with at least `merge_min_share`
        of the peak's rays count, and the peak is merged when their mean depths lie
        `merge_min_sep_m` or more apart.
        """
        tof = self.cfg.tof
        zones = tof.grid**2
        n_surfaces = len(self.renderer.geoms) + _ROOM_FACES
        keep = in_peak & (rays.surface >= 0)
        keys = zone_ids[keep] * n_surfaces + rays.surface[keep]
        size = zones * n_surfaces
        counts = np.bincount(keys, minlength=size).reshape(zones, n_surfaces)
        sums = np.bincount(keys, weights=rays.depth_m[keep], minlength=size)
        sums = sums.reshape(zones, n_surfaces)
        peak = counts.sum(axis=1, keepdims=True)
        counted = (counts > 0) & (counts >= tof.merge_min_share * peak)
        big = np.float64(np.inf)
        means = sums / np.maximum(counts, 1)
        gap = np.where(counted, means, -big).max(axis=1) - np.where(counted, means, big).min(axis=1)
        merged: npt.NDArray[np.bool_] = (
            counted.any(axis=1) & (gap >= tof.merge_min_sep_m)
        ).reshape(tof.grid, tof.grid)
        return merged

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


def _rotation(angles_rad: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Return the rotation matrix of a rotation vector (Rodrigues)."""
    angle = float(np.linalg.norm(angles_rad))
    if angle == 0.0:
        return np.eye(3)
    k = angles_rad / angle
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    out: npt.NDArray[np.float64] = (
        np.eye(3) + math.sin(angle) * skew + (1.0 - math.cos(angle)) * skew @ skew
    )
    return out


def _mount(cfg: SimConfig) -> npt.NDArray[np.float64]:
    """Return (4, 4) cam_T_tof: where this session's ToF sits on the camera (its own stream)."""
    tof = cfg.tof
    rng = np.random.default_rng([cfg.seed, _STREAM_TOF_MOUNT])
    jitter = rng.uniform(-1.0, 1.0, size=3) * tof.mount_jitter_m
    angles = np.radians(rng.uniform(-1.0, 1.0, size=3) * tof.mount_rotation_deg)
    out = np.eye(4)
    if tof.mounted_offset:
        out[:3, :3] = _rotation(angles)
        out[:3, 3] = np.asarray(tof.mount_offset_m, dtype=np.float64) + jitter
    return out


def _vignette(intr: Intrinsics, strength: float) -> npt.NDArray[np.float32] | None:
    """Return (H, W) the lens's brightness fall-off, 1 - strength (r / r_corner)^2; None if 0."""
    if strength <= 0:
        return None
    rows = np.arange(intr.height, dtype=np.float64) - intr.cy
    cols = np.arange(intr.width, dtype=np.float64) - intr.cx
    r2 = rows[:, None] ** 2 + cols[None, :] ** 2
    corner_x = max(intr.cx, intr.width - 1 - intr.cx)
    corner_y = max(intr.cy, intr.height - 1 - intr.cy)
    corner2 = corner_x**2 + corner_y**2
    out: npt.NDArray[np.float32] = (1.0 - strength * r2 / max(corner2, 1e-9)).astype(np.float32)
    return out


def _jpeg_round_trip(rgb: npt.NDArray[np.uint8], quality: int) -> npt.NDArray[np.uint8]:
    """Return the image after JPEG compression at `quality` (a camera's compressed stream)."""
    import cv2

    decoded = cv2.imdecode(np.frombuffer(_jpeg(rgb, quality), np.uint8), cv2.IMREAD_COLOR)
    if decoded is None:  # pragma: no cover - OpenCV decodes what it encoded
        raise RuntimeError("JPEG decoding failed")
    out: npt.NDArray[np.uint8] = np.ascontiguousarray(decoded[:, :, ::-1])
    return out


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


def simulate_session(
    cfg: SimConfig,
    out_path: Path | str,
    progress: ProgressCallback | None = None,
    overwrite: bool = False,
    workers: int = 1,
) -> SimSummary:
    """Render a whole session and write it as a log at `out_path` (atomically).

    `workers` processes render the camera frames (the file is the same for any number). The
    output rule of `selftof.io.outputs` applies: `overwrite` replaces only a log of this format
    that `simulate_session` wrote.
    """
    check_output(
        out_path, log_output(cfg.log_format, SIM_PRODUCER, "selftof simulate"), force=overwrite
    )
    session = SimSession(cfg)
    events = session.events()
    counts: dict[str, int] = {}
    valid_zones = 0
    zones = 0
    tof_info = tof_image_intrinsics(cfg.tof.grid, cfg.tof.fov_deg)

    with (
        LogWriter(
            out_path,
            cfg.log_format,
            overwrite=overwrite,
            producer=SIM_PRODUCER,
            command="selftof simulate",
        ) as log,
        _torch_single_thread(),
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
        motion_profile=session.trajectory.profile,
        still_fraction=stop_fraction(session.trajectory, t) if len(t) else 0.0,
    )
