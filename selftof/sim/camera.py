"""The simulated camera: the image a session's camera takes of its scene, frame by frame.

Linear radiance, then vignetting, auto exposure and white balance gains, motion blur along each
pixel's motion during the shutter time, the tone curve, read and shot noise, 8-bit rounding and
a JPEG round trip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from selftof.sim.config import SimConfig
from selftof.sim.render import Hits, RayGrid, Renderer
from selftof.sim.trajectory import Trajectory
from selftof.types import Intrinsics

__all__ = ["STREAM_CAMERA_NOISE", "SimCamera", "SimCameraFrame", "encode_jpeg"]

F32 = npt.NDArray[np.float32]

# The camera noise's random stream (the second word of the seed sequence: selftof.sim.session).
STREAM_CAMERA_NOISE = 3
# Rec. 709 luminance weights, for a material's brightness and the auto exposure's meter.
_LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
# The auto exposure and white balance meter the scene on a coarse grid of this many rays across.
_METER_RAYS = 40
# Motion blur below this length (pixels) is not worth a sample.
_MIN_BLUR_PX = 0.5
# Image noise comes from one pool per session, read at a random offset per frame.
_NOISE_POOL_FACTOR = 2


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


class SimCamera:
    """The camera of one session: its frames at the session's camera stamps."""

    def __init__(
        self,
        cfg: SimConfig,
        trajectory: Trajectory,
        renderer: Renderer,
        times_s: npt.NDArray[np.float64],
        stamps_ns: list[int],
    ) -> None:
        cam = cfg.camera
        self.cfg = cfg
        self.trajectory = trajectory
        self.renderer = renderer
        self.times_s = times_s
        self.stamps_ns = stamps_ns
        self.intrinsics: Intrinsics = cam.intrinsics()
        self.grid = RayGrid.from_intrinsics(self.intrinsics)
        pixels = cam.height * cam.width * 3
        noise_rng = np.random.default_rng([cfg.seed, STREAM_CAMERA_NOISE])
        self.noise_pool = noise_rng.standard_normal(pixels * _NOISE_POOL_FACTOR).astype(np.float32)
        self.vignette = _vignette(self.intrinsics, cam.vignetting)
        self._grid_cache: tuple[F32, F32] | None = None
        self.gains = self._auto_gains()
        """(frames, 3) per-channel gains of the auto exposure and white balance, per frame."""

    def frame(self, index: int) -> SimCameraFrame:
        """Render camera frame `index`: image, depth and pose."""
        cam = self.cfg.camera
        time_s = self.times_s[index]
        pose = self.trajectory.world_T_cam(np.array([time_s]))[0]
        hits = self.renderer.cast(self.grid, pose)
        radiance = self.renderer.shade(hits)
        radiance *= (self.gains[index] * np.float32(cam.exposure))[None, None, :]
        if self.vignette is not None:
            radiance *= self.vignette[:, :, None]
        if cam.motion_blur and cam.exposure_time_s > 0:
            radiance = self._blur(radiance, hits, time_s)
        noise = None
        if cam.noise_std > 0 or cam.shot_noise > 0:
            pixels = cam.height * cam.width * 3
            rng = np.random.default_rng([self.cfg.seed, STREAM_CAMERA_NOISE, index])
            offset = int(rng.integers(0, pixels * (_NOISE_POOL_FACTOR - 1) + 1))
            noise = self.noise_pool[offset : offset + pixels]
        rgb = self.renderer.to_srgb(radiance, noise, cam.noise_std, cam.shot_noise)
        if cam.jpeg_artefacts and self.cfg.image_format == "raw":
            rgb = _jpeg_round_trip(rgb, cam.jpeg_quality)
        depth = hits.depth_m.copy()
        depth[~np.isfinite(depth)] = np.nan
        return SimCameraFrame(
            index=index,
            stamp_ns=self.stamps_ns[index],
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
        poses = self.trajectory.world_T_cam(self.times_s)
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
        grid = self._grid_cache
        if grid is None:
            rows, cols = np.mgrid[0 : self.intrinsics.height, 0 : self.intrinsics.width]
            grid = (cols.astype(np.float32), rows.astype(np.float32))
            self._grid_cache = grid
        return grid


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

    decoded = cv2.imdecode(np.frombuffer(encode_jpeg(rgb, quality), np.uint8), cv2.IMREAD_COLOR)
    if decoded is None:  # pragma: no cover - OpenCV decodes what it encoded
        raise RuntimeError("JPEG decoding failed")
    out: npt.NDArray[np.uint8] = np.ascontiguousarray(decoded[:, :, ::-1])
    return out


def encode_jpeg(rgb: npt.NDArray[np.uint8], quality: int) -> bytes:
    """Return (H, W, 3) RGB as JPEG bytes at `quality`."""
    import cv2

    ok, data = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 image
        raise RuntimeError("JPEG encoding failed")
    return bytes(data.tobytes())
