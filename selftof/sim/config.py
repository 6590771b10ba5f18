"""Configuration of a simulated session: camera, ToF sensor, scene, motion and log output.

Every number the simulator uses lives here with its default and its source. Ranges are
(low, high) pairs that a session's seed draws from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from selftof.errors import UsageError
from selftof.geometry.tof_histogram import DELTAR_BIN_M, DELTAR_MAX_RANGE_M, DELTAR_MIN_COUNT
from selftof.types import Intrinsics

__all__ = ["CameraConfig", "MotionConfig", "SceneConfig", "SimConfig", "ToFConfig"]

Range = tuple[float, float]


@dataclass(frozen=True)
class CameraConfig:
    """The RGB camera: a global-shutter pinhole without distortion."""

    width: int = 640
    """Image width in pixels."""
    height: int = 480
    """Image height in pixels."""
    fx: float = 525.0
    """Focal length in pixels (525: the Kinect / NYU Depth v2 camera the paper trains on)."""
    fy: float = 525.0
    """Vertical focal length in pixels."""
    cx: float | None = None
    """Principal point x in pixels (pixel centres at integers); None = the image centre."""
    cy: float | None = None
    """Principal point y in pixels; None = the image centre."""
    rate_hz: float = 30.0
    """Frame rate (RealSense / Kinect class RGB cameras)."""
    noise_std: float = 0.008
    """Sensor noise, standard deviation in units of full scale (about 2 of 255 levels)."""
    exposure: float = 1.0
    """Fixed exposure gain; fixed so that brightness stays constant along the session."""
    latency_s: float = 0.010
    """Log time minus header stamp: the driver's transport delay."""
    jpeg_quality: int = 90
    """JPEG quality with `image_format = "jpeg"`."""

    def intrinsics(self) -> Intrinsics:
        """Return the pinhole intrinsics."""
        cx = (self.width - 1) / 2.0 if self.cx is None else self.cx
        cy = (self.height - 1) / 2.0 if self.cy is None else self.cy
        return Intrinsics(self.fx, self.fy, cx, cy, self.width, self.height)


@dataclass(frozen=True)
class ToFConfig:
    """The multi-zone ToF sensor (ST VL53L5CX), co-located with the camera."""

    grid: int = 8
    """Zones per side: 8 (8x8 at up to 15 Hz) or 4 (4x4)."""
    fov_deg: float = 45.0
    """Square field of view across all zones (the L5's 45 x 45 degrees)."""
    rate_hz: float = 15.0
    """Ranging frequency (the L5's maximum in 8x8 mode)."""
    clock_offset_s: float | None = None
    """First ranging time after the first camera frame; None = drawn in [0, 1 / rate_hz)."""
    jitter_std_s: float = 0.001
    """Standard deviation of the ranging time around its nominal clock (clipped at 3 sigma)."""
    latency_s: float = 0.004
    """Log time minus header stamp (I2C read-out and driver)."""
    rays_across: int = 448
    """Depth samples across the field of view: 56 per 8x8 zone, the 56 px zones DELTAR
    histograms at NYU resolution, so the 20-count threshold means what it does there."""
    bin_m: float = DELTAR_BIN_M
    """Histogram bin width (DELTAR)."""
    max_range_m: float = DELTAR_MAX_RANGE_M
    """Range cap: surfaces at or beyond it return nothing (DELTAR; the L5's ~4 m)."""
    min_count: float = DELTAR_MIN_COUNT
    """Counts subtracted from every bin (DELTAR)."""
    drop_rate: float = 0.0
    """Probability that a zone is lost at random (status 1 or 255), as real sensors lose zones."""
    range_noise: bool = True
    """Add Gaussian range noise to valid zones."""
    range_noise_sigma_scale: float = 0.2
    """Range noise standard deviation as a multiple of the zone's sigma."""


@dataclass(frozen=True)
class SceneConfig:
    """Procedural indoor rooms."""

    room_size_m: Range = (2.5, 8.0)
    """Floor extent along each horizontal axis; rooms beyond 4 m put walls out of ToF range."""
    room_height_m: Range = (2.4, 3.2)
    """Ceiling height."""
    furniture_count: tuple[int, int] = (6, 12)
    """Pieces of furniture and clutter (each a few primitives), inclusive range."""
    wall_decor_count: tuple[int, int] = (2, 6)
    """Posters, doors and window panes flat on the walls."""
    plain_fraction: float = 0.25
    """Share of object materials that are nearly uniform paint: the low-texture patches of real
    rooms."""
    plain_wall_fraction: float = 0.15
    """Share of walls, floors and ceilings that are nearly uniform paint."""
    lights: tuple[int, int] = (1, 2)
    """Point lights under the ceiling."""
    ambient: float = 0.30
    """Ambient share of the lighting (light bounced off the room)."""
    texel_m: Range = (0.004, 0.009)
    """Texture resolution on surfaces, metres per texel."""
    keep_out_m: float = 0.5
    """Minimum horizontal distance from the camera path to any furniture."""


@dataclass(frozen=True)
class MotionConfig:
    """A smooth hand-held / robot-like camera path inside the room."""

    speed_m_s: Range = (0.2, 0.4)
    """Mean translational speed of a session, drawn from this range."""
    max_speed_m_s: float = 0.5
    """Translational speed never exceeds this."""
    max_rate_deg_s: float = 30.0
    """Angular speed never exceeds this."""
    height_m: Range = (0.9, 1.6)
    """Mean camera height above the floor (robot to hand-held)."""
    wall_margin_m: float = 0.6
    """The path keeps at least this far from the walls."""
    yaw_sweep_deg: Range = (20.0, 45.0)
    """Amplitude of the left-right panning."""
    pitch_deg: Range = (-25.0, -5.0)
    """Mean pitch (negative looks down, at the floor and the furniture)."""
    near_m: float = 0.05
    """Near clipping distance of the renderer."""


@dataclass(frozen=True)
class SimConfig:
    """A whole simulated session."""

    seed: int = 0
    """Seeds the room, the path and every random effect; equal seeds give equal files."""
    frames: int = 300
    """Camera frames (10 s at 30 Hz)."""
    camera: CameraConfig = field(default_factory=CameraConfig)
    tof: ToFConfig = field(default_factory=ToFConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    image_format: Literal["raw", "jpeg"] = "raw"
    """Camera messages: raw rgb8 Image or JPEG CompressedImage."""
    tof_format: Literal["zones", "image"] = "zones"
    """ToF messages: selftof_msgs/msg/ToFZones or an 8x8 32FC1 Image (the common driver's)."""
    log_format: Literal["mcap", "sqlite3", "ros1"] = "mcap"
    """Output container: MCAP file, ROS 2 sqlite3 bag folder or ROS 1 .bag."""
    start_time_ns: int = 1_717_171_717_000_000_000
    """Header stamp of the first camera frame (a fixed date: no wall clock anywhere)."""

    def validate(self) -> None:
        """Raise UsageError for values the simulator cannot honour."""
        cam, tof = self.camera, self.tof
        checks = [
            (self.frames >= 1, "frames must be at least 1"),
            (cam.width >= 8 and cam.height >= 8, "the image must be at least 8x8 pixels"),
            (cam.fx > 0 and cam.fy > 0, "focal lengths must be positive"),
            (cam.rate_hz > 0 and tof.rate_hz > 0, "rates must be positive"),
            (tof.grid in (4, 8), "the ToF grid must be 4 or 8 zones per side"),
            (0.0 < tof.fov_deg < 120.0, "the ToF field of view must be in (0, 120) degrees"),
            (tof.rays_across % tof.grid == 0, "tof.rays_across must be a multiple of the grid"),
            (0.0 <= tof.drop_rate <= 1.0, "the drop rate must be in [0, 1]"),
            (1 <= cam.jpeg_quality <= 100, "the JPEG quality must be in [1, 100]"),
            (self.start_time_ns >= 0, "start_time_ns must not be negative"),
        ]
        for ok, message in checks:
            if not ok:
                raise UsageError(message)
