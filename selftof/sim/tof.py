"""The simulated ToF sensor: a VL53L5CX beside the camera, frame by frame.

Its own pose (a few cm beside the camera, slightly turned), DELTAR's dominant histogram peak per
zone, a return signal from reflectance, incidence and range that drops weak zones and sets the
range noise, and ST's status codes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch

from selftof.geometry.tof_histogram import zone_peak_stats
from selftof.sim.config import SimConfig
from selftof.sim.render import Hits, RayGrid, Renderer
from selftof.sim.scene import Scene
from selftof.sim.trajectory import Trajectory
from selftof.types import Intrinsics, ToFFrame

__all__ = [
    "STATUS_LOW_SIGNAL",
    "STATUS_MERGED",
    "STATUS_NO_TARGET",
    "STATUS_VALID",
    "TOF_FRAME_ID",
    "SimToF",
    "ToFRays",
    "tof_image_intrinsics",
]

TOF_FRAME_ID = "tof_optical_frame"

F32 = npt.NDArray[np.float32]

# ST status codes (VL53L5CX ULD): 5 valid, 9 valid with merged pulse, 1 signal too low,
# 255 no target.
STATUS_VALID, STATUS_MERGED, STATUS_LOW_SIGNAL, STATUS_NO_TARGET = 5, 9, 1, 255
MM_PER_M = 1000.0
# A dropped zone reports "signal too low" (1) this often, "no target" (255) otherwise.
_DROP_LOW_SIGNAL_SHARE = 0.5
# int16 distance_mm holds at most 32.767 m.
_MAX_DISTANCE_MM = 32767
# The ToF's random streams (the second word of the seed sequence: selftof.sim.session).
STREAM_TOF_FRAME, STREAM_TOF_MOUNT, STREAM_TOF_BIAS = 2, 4, 5
# A white target for the ToF's range figures (ST's datasheets range on 88 % white).
_WHITE_REFLECTANCE = 0.88
# A box room has six faces.
_ROOM_FACES = 6


@dataclass(frozen=True)
class ToFRays:
    """The ToF's ray samples of one frame, on its (H, W) grid over the field of view."""

    depth_m: F32
    """(H, W) z-depth in the ToF frame, metres; 0 where a ray hits nothing."""
    signal: npt.NDArray[np.float64]
    """(H, W) each ray's return (see `SimToF._ray_signal`)."""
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


class SimToF:
    """The ToF sensor of one session: its frames at the session's ToF stamps."""

    def __init__(
        self,
        cfg: SimConfig,
        trajectory: Trajectory,
        renderer: Renderer,
        scene: Scene,
        times_s: npt.NDArray[np.float64],
        stamps_ns: list[int],
    ) -> None:
        tof = cfg.tof
        self.cfg = cfg
        self.trajectory = trajectory
        self.renderer = renderer
        self.times_s = times_s
        self.stamps_ns = stamps_ns
        self.grid = RayGrid.square_fov(tof.fov_deg, tof.rays_across)
        self.cam_T_tof = _mount(cfg)
        """(4, 4) pose of the ToF optical frame in the camera optical frame."""
        bias_rng = np.random.default_rng([cfg.seed, STREAM_TOF_BIAS])
        self.zone_gain = 1.0 + tof.zone_bias * bias_rng.standard_normal((tof.grid, tof.grid))
        """(grid, grid) each zone's systematic range factor for the session."""
        self.ir = np.array([m.ir_reflectance for m in scene.materials], np.float64)
        """Each material's reflectance at 940 nm."""

    def pose(self, index: int, time_offset_s: float = 0.0) -> npt.NDArray[np.float64]:
        """Return (4, 4) world_T_tof at ToF stamp `index` (plus `time_offset_s`)."""
        t = self.times_s[index : index + 1] + time_offset_s
        out: npt.NDArray[np.float64] = self.trajectory.world_T_cam(t)[0] @ self.cam_T_tof
        return out

    def rays(self, index: int) -> ToFRays:
        """Cast the ToF's rays for frame `index`: what its zones histogram.

        The sensor integrates over `integration_s` around its stamp: the rows of the ray grid
        are split into `integration_samples` interleaved sets, each cast at its own instant,
        so every zone mixes the whole window (the cost of one cast).
        """
        tof = self.cfg.tof
        grid = self.grid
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
            hits = self.renderer.cast(sub, self.pose(index, offset))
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
        out[order] = self.ir.take(mat) * cos
        return out.reshape(hits.depth_m.shape)

    def frame(self, index: int) -> ToFFrame:
        """Measure ToF frame `index` as the VL53L5CX reports it (DELTAR's zone model)."""
        tof = self.cfg.tof
        rays = self.rays(index)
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
        rng = np.random.default_rng([self.cfg.seed, STREAM_TOF_FRAME, index])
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
        distance_mm = np.where(valid, np.clip(np.round(mean * MM_PER_M), 1, _MAX_DISTANCE_MM), 0)
        sigma_mm = np.where(valid, np.round(sigma * MM_PER_M), 0)
        return ToFFrame(
            stamp_ns=self.stamps_ns[index],
            depth_m=(distance_mm / MM_PER_M).astype(np.float32),
            valid=valid,
            sigma_m=(sigma_mm / MM_PER_M).astype(np.float32),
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
    rng = np.random.default_rng([cfg.seed, STREAM_TOF_MOUNT])
    jitter = rng.uniform(-1.0, 1.0, size=3) * tof.mount_jitter_m
    angles = np.radians(rng.uniform(-1.0, 1.0, size=3) * tof.mount_rotation_deg)
    out = np.eye(4)
    if tof.mounted_offset:
        out[:3, :3] = _rotation(angles)
        out[:3, 3] = np.asarray(tof.mount_offset_m, dtype=np.float64) + jitter
    return out


def tof_image_intrinsics(grid: int, fov_deg: float) -> Intrinsics:
    """Return the ToF image's CameraInfo intrinsics as skhbk/vl53l5cx_ros2 publishes them."""
    c = (grid - 1) / 2.0
    f = c / math.tan(math.radians(fov_deg) / 2.0)
    return Intrinsics(f, f, c, c, grid, grid)
