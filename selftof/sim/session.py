"""A simulated recording session: scene, camera path, the two sensors' clocks, and the log.

`SimSession` builds everything a seed decides and renders any camera or ToF frame on demand;
`simulate_session` writes a whole session as a robot log. Random streams are separate per purpose
(world, ToF clock, ToF mounting, each ToF frame's noise, each camera frame's noise), so switching
one effect on or off changes nothing else.

The parts: the camera model (`selftof.sim.camera`), the ToF sensor model (`selftof.sim.tof`),
and the log writing with its pool of rendering workers (`selftof.sim.recording`); this module
composes them and keeps the clocks.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from selftof.io.outputs import check_output
from selftof.io.writer import log_output
from selftof.sim.camera import SimCamera, SimCameraFrame
from selftof.sim.config import SimConfig
from selftof.sim.recording import (
    CAMERA_FRAME_ID,
    SIM_PRODUCER,
    TOPICS,
    render_camera_frames,
    write_session_log,
)
from selftof.sim.render import RayGrid, Renderer
from selftof.sim.scene import Scene, furnish, make_room
from selftof.sim.tof import TOF_FRAME_ID, SimToF, ToFRays, tof_image_intrinsics
from selftof.sim.trajectory import Trajectory, make_trajectory, stop_fraction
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

_NS_PER_S = 1_000_000_000
# Random streams, one per purpose (the second word of the seed sequence): 0 the world and 1 the
# ToF clock here; 3 the camera noise (selftof.sim.camera); 2 each ToF frame's noise, 4 the ToF's
# mounting, 5 its zone bias (selftof.sim.tof).
_STREAM_WORLD, _STREAM_TOF_CLOCK = 0, 1
# Camera path sampling for the furniture keep-out, per second.
_PATH_SAMPLES_PER_S = 20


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

        self.camera = SimCamera(
            cfg, self.trajectory, self.renderer, self.camera_times_s, self.camera_stamps_ns
        )
        """The camera model (`selftof.sim.camera`)."""
        self.tof = SimToF(
            cfg, self.trajectory, self.renderer, self.scene, self.tof_times_s, self.tof_stamps_ns
        )
        """The ToF sensor model (`selftof.sim.tof`)."""

    @property
    def cfg(self) -> SimConfig:
        """Return the session's config: the camera and ToF models read this one."""
        return self._cfg

    @cfg.setter
    def cfg(self, cfg: SimConfig) -> None:
        # A replaced config (a test switching one effect on a built session) reaches both models.
        self._cfg = cfg
        for model in (getattr(self, "camera", None), getattr(self, "tof", None)):
            if model is not None:
                model.cfg = cfg

    @property
    def camera_grid(self) -> RayGrid:
        """Return the camera's ray grid (one ray per pixel)."""
        return self.camera.grid

    @property
    def tof_grid(self) -> RayGrid:
        """Return the ToF's ray grid over its field of view."""
        return self.tof.grid

    @property
    def gains(self) -> npt.NDArray[np.float32]:
        """Return (frames, 3) the auto exposure and white balance gains, per frame."""
        return self.camera.gains

    @property
    def cam_T_tof(self) -> npt.NDArray[np.float64]:
        """Return (4, 4) the pose of the ToF optical frame in the camera optical frame."""
        return self.tof.cam_T_tof

    @property
    def zone_gain(self) -> npt.NDArray[np.float64]:
        """Return (grid, grid) each zone's systematic range factor for the session."""
        return self.tof.zone_gain

    @property
    def _ir(self) -> npt.NDArray[np.float64]:
        """Return each material's reflectance at 940 nm (the array the ToF model reads)."""
        return self.tof.ir

    def camera_frame(self, index: int) -> SimCameraFrame:
        """Render camera frame `index`: image, depth and pose."""
        return self.camera.frame(index)

    def tof_pose(self, index: int, time_offset_s: float = 0.0) -> npt.NDArray[np.float64]:
        """Return (4, 4) world_T_tof at ToF stamp `index` (plus `time_offset_s`)."""
        return self.tof.pose(index, time_offset_s)

    def tof_rays(self, index: int) -> ToFRays:
        """Cast the ToF's rays for frame `index`: what its zones histogram."""
        return self.tof.rays(index)

    def tof_frame(self, index: int) -> ToFFrame:
        """Measure ToF frame `index` as the VL53L5CX reports it (DELTAR's zone model)."""
        return self.tof.frame(index)

    def camera_frames(self, workers: int = 1) -> Generator[SimCameraFrame, None, None]:
        """Yield every camera frame in order, rendered by `workers` processes.

        Frames are pure functions of the config and their index, so the output does not depend
        on `workers` (`selftof.sim.recording.render_camera_frames`).
        """
        return render_camera_frames(self.camera, self.cfg.frames, workers)

    def events(self) -> list[tuple[int, str, int]]:
        """Return (log time ns, "camera" | "tof", index) for every frame, in log-time order."""
        cam_lat = _ns(self.cfg.camera.latency_s)
        tof_lat = _ns(self.cfg.tof.latency_s)
        out = [(s + cam_lat, "camera", i) for i, s in enumerate(self.camera_stamps_ns)]
        out += [(s + tof_lat, "tof", k) for k, s in enumerate(self.tof_stamps_ns)]
        return sorted(out)


def _ns(seconds: float) -> int:
    return round(float(seconds) * _NS_PER_S)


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
    tally = write_session_log(session, out_path, progress, overwrite, workers)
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
        valid_zone_fraction=tally.valid_zones / tally.zones if tally.zones else 0.0,
        messages=tally.messages,
        motion_profile=session.trajectory.profile,
        still_fraction=stop_fraction(session.trajectory, t) if len(t) else 0.0,
    )
