"""Configuration of a simulated session: camera, ToF sensor, scene, motion and log output.

Every number the simulator uses lives here with its default and its source. Ranges are
(low, high) pairs that a session's seed draws from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from selftof.config import check_frame_memory
from selftof.errors import UsageError
from selftof.geometry.tof_histogram import DELTAR_BIN_M, DELTAR_MAX_RANGE_M, DELTAR_MIN_COUNT
from selftof.types import Intrinsics

__all__ = [
    "SIM_PRESETS",
    "CameraConfig",
    "MotionConfig",
    "SceneConfig",
    "SimConfig",
    "ToFConfig",
    "sim_preset",
]

RENDER_BYTES_PER_PIXEL = 320
"""Memory one rendering process holds per camera pixel (measured: 1280x960 took 285 MB more than
640x480), so an image size that cannot fit is refused before any work."""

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
    """Read noise, standard deviation in units of full scale (about 2 of 255 levels)."""
    shot_noise: float = 0.00012
    """Shot noise: variance per unit of sRGB level (full scale 1), so bright pixels are noisier:
    at mid grey the total noise is about 0.011 of full scale (phone and webcam sensors)."""
    exposure: float = 1.0
    """Exposure gain at the start of the session (the target of the auto exposure)."""
    auto_exposure: bool = True
    """Auto exposure: the gain follows the scene's mean brightness with a lag, so brightness
    changes between views as on a real camera (and holds still while the view holds still)."""
    auto_exposure_strength: float = 0.5
    """How much of a brightness change the auto exposure undoes (0 none, 1 all)."""
    auto_white_balance: bool = True
    """Auto white balance: grey-world channel gains, following the scene's mean colour."""
    auto_white_balance_strength: float = 0.4
    """How much of a colour cast the auto white balance undoes (0 none, 1 all)."""
    auto_time_constant_s: float = 0.5
    """Lag of the auto exposure and white balance (first-order filter)."""
    exposure_time_s: float = 0.012
    """Shutter time: sets the motion blur (indoor video exposes 10-30 ms)."""
    motion_blur: bool = True
    """Blur each image along its pixels' motion during the shutter time."""
    motion_blur_max_samples: int = 9
    """Most sub-frame samples along a pixel's motion (the blur's cost bound)."""
    vignetting: float = 0.25
    """Brightness fall-off at the image corners (0: none; 0.25: corners get 75 %)."""
    jpeg_artefacts: bool = True
    """Raw images carry the blocks and ringing of a JPEG camera stream at `jpeg_quality` (a
    JPEG log already has them)."""
    latency_s: float = 0.010
    """Log time minus header stamp: the driver's transport delay."""
    jpeg_quality: int = 90
    """JPEG quality, of `image_format = "jpeg"` messages and of the artefacts."""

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
    integration_s: float = 0.04
    """Time the sensor integrates each ranging over, centred on its stamp: zones smear the
    motion of that window (the L5 in continuous mode integrates most of its 1/15 s period);
    0: an instant."""
    integration_samples: int = 2
    """Instants the integration window is sampled at (interleaved rows of the ray grid)."""
    drop_rate: float = 0.0
    """Probability that a zone is lost at random (status 1 or 255), as real sensors lose zones."""
    mounted_offset: bool = True
    """The ToF sits a few centimetres beside the camera, slightly turned (the true camera -> ToF
    transform is in /tf_static); off: exactly at the camera, looking the same way."""
    mount_offset_m: tuple[float, float, float] = (0.02, 0.0, 0.005)
    """Nominal ToF position in the camera optical frame (x right, y down, z forward)."""
    mount_jitter_m: float = 0.005
    """Per-session deviation of the position from nominal, uniform per axis."""
    mount_rotation_deg: float = 1.0
    """Per-session mounting rotation, uniform in +-this about each axis."""
    signal_dropouts: bool = True
    """Zones whose return signal (reflectance x cos(incidence) / range^2, summed over the kept
    peak) is too weak report status 1: dark, grazing or far surfaces drop out."""
    white_range_m: float = 7.0
    """Range at which a zone filled by a white (88 %) surface facing the sensor would reach the
    signal threshold (beyond the 4 m cap): sets the sensitivity so that grazing floors a few
    metres off, dark objects and far corners drop out, a few per cent of the zones in range
    (calibrated: docs/simulator.md)."""
    range_noise: bool = True
    """Add Gaussian range noise to valid zones, with the noise sigma the zone reports."""
    noise_at_threshold_m: float = 0.05
    """Range noise sigma at the signal threshold; it falls as 1 / sqrt(signal) (shot noise)."""
    noise_floor_m: float = 0.003
    """Smallest range noise sigma (strong returns)."""
    zone_bias: float = 0.01
    """Systematic range error of each zone, fixed for a session: a relative standard deviation
    (the datasheet's few per cent of ranging accuracy beyond the noise); 0: none."""
    merged_status: bool = True
    """Zones whose kept peak holds surfaces at clearly different depths report status 9
    (valid, merged pulse); off: every valid zone reports 5."""
    merge_min_sep_m: float = 0.1
    """Depth gap between two surfaces of one peak that makes it a merged pulse."""
    merge_min_share: float = 0.15
    """Share of the peak's samples a surface needs to count towards a merged pulse."""


@dataclass(frozen=True)
class SceneConfig:
    """Procedural indoor rooms."""

    room_size_m: Range = (2.5, 6.0)
    """Floor extent along each horizontal axis; rooms beyond 4 m put walls out of ToF range
    (NYU Depth v2's rooms: bedrooms, offices, kitchens, mostly within 5 m)."""
    room_height_m: Range = (2.4, 3.2)
    """Ceiling height."""
    furniture_count: tuple[int, int] = (8, 14)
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
    keep_out_m: float = 0.7
    """Minimum horizontal distance from the camera path to any furniture (people and robots
    keep clear of furniture; NYU's views rarely come closer)."""
    partitions: tuple[int, int] = (0, 2)
    """Floor-to-ceiling wall blocks in the room's corners and along its walls (L-shaped rooms,
    alcoves, chimney breasts), inclusive range."""
    near_wall_fraction: float = 0.5
    """Share of free-standing furniture placed just in front of a wall, so that zones see the
    piece and the wall behind it at different depths."""
    dark_fraction: float = 0.15
    """Share of the objects' materials that are dark (black plastic, dark fabric, stained wood):
    albedo scaled by `dark_scale`; weak returns for the ToF."""
    dark_scale: Range = (0.12, 0.35)
    """Albedo factor of dark materials."""
    glossy_fraction: float = 0.2
    """Share of materials with a specular highlight (varnish, plastic, tiles)."""
    specular: Range = (0.15, 0.5)
    """Specular reflectance of glossy materials (Blinn-Phong lobe, exponent 32)."""
    ir_reflectance: Range = (0.45, 0.5)
    """Reflectance at 940 nm from a material's mean visible albedo a: first + second * a, times
    the dark factor of dark materials. Paints, wood and fabric reflect the near infrared well
    whatever their colour (their pigments are transparent there); dark ones (carbon black) do
    not."""


@dataclass(frozen=True)
class MotionConfig:
    """The camera's path: hand-held (6-DoF) or on a ground robot (planar, with stops)."""

    profile: Literal["handheld", "robot", "mixed"] = "mixed"
    """handheld: smooth 6-DoF walking motion; robot: planar, yaw only, drives and stops;
    mixed: each session draws one (`robot_share` robot)."""
    robot_share: float = 0.5
    """Share of robot sessions with `profile = "mixed"`."""
    speed_m_s: Range = (0.2, 0.4)
    """Mean translational speed of a session while moving, drawn from this range (at 30 Hz and
    sources 1/3 s away, a 7-13 cm baseline: the paper's parallax)."""
    max_speed_m_s: float = 0.5
    """Translational speed never exceeds this."""
    max_rate_deg_s: float = 30.0
    """Angular speed never exceeds this."""
    height_m: Range = (0.9, 1.6)
    """Mean camera height above the floor of a hand-held session."""
    wall_margin_m: float = 0.6
    """The path keeps at least this far from the walls."""
    yaw_sweep_deg: Range = (20.0, 45.0)
    """Amplitude of the left-right panning."""
    pitch_deg: Range = (-25.0, -5.0)
    """Mean pitch of a hand-held session (negative looks down, at the floor and furniture)."""
    robot_height_m: Range = (0.5, 1.1)
    """Camera height of a robot session (a mobile base's mast)."""
    robot_pitch_deg: Range = (-15.0, -3.0)
    """Fixed pitch of a robot's camera."""
    drive_s: Range = (2.0, 5.0)
    """Length of a robot's drives between stops."""
    stop_s: Range = (0.6, 1.5)
    """Length of a robot's stops (frames that ingest's still-triplet filter drops)."""
    ramp_s: float = 0.4
    """Time a robot takes to reach full speed or to stop (smooth-step ramps)."""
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
            (self.seed >= 0, "the seed must not be negative"),
            (self.frames >= 1, "frames must be at least 1"),
            (cam.width >= 8 and cam.height >= 8, "the image must be at least 8x8 pixels"),
            (cam.fx > 0 and cam.fy > 0, "focal lengths must be positive"),
            (cam.rate_hz > 0 and tof.rate_hz > 0, "rates must be positive"),
            (tof.grid in (4, 8), "the ToF grid must be 4 or 8 zones per side"),
            (0.0 < tof.fov_deg < 120.0, "the ToF field of view must be in (0, 120) degrees"),
            (tof.rays_across % tof.grid == 0, "tof.rays_across must be a multiple of the grid"),
            (0.0 <= tof.drop_rate <= 1.0, "the drop rate must be in [0, 1]"),
            (tof.white_range_m > 0, "tof.white_range_m must be positive"),
            (0.0 <= tof.zone_bias < 0.5, "tof.zone_bias must be in [0, 0.5)"),
            (tof.integration_s >= 0, "tof.integration_s must not be negative"),
            (
                1 <= tof.integration_samples <= tof.rays_across,
                "tof.integration_samples must be in [1, tof.rays_across]",
            ),
            (0.0 <= cam.vignetting < 1.0, "camera.vignetting must be in [0, 1)"),
            (cam.exposure > 0 and cam.exposure_time_s >= 0, "the exposure must be positive"),
            (cam.motion_blur_max_samples >= 1, "camera.motion_blur_max_samples must be >= 1"),
            (cam.auto_time_constant_s > 0, "camera.auto_time_constant_s must be positive"),
            (0.0 <= self.motion.robot_share <= 1.0, "motion.robot_share must be in [0, 1]"),
            (self.motion.ramp_s > 0, "motion.ramp_s must be positive"),
            (1 <= cam.jpeg_quality <= 100, "the JPEG quality must be in [1, 100]"),
            (self.start_time_ns >= 0, "start_time_ns must not be negative"),
        ]
        for ok, message in checks:
            if not ok:
                raise UsageError(message)
        check_frame_memory(cam.width, cam.height, RENDER_BYTES_PER_PIXEL, "the camera image")


SIM_PRESETS: tuple[str, ...] = ("default", "simple")
"""Scene presets: `default`, cluttered rooms with a realistic sensor, camera and motion
(calibrated against NYU: docs/simulator.md), and `simple`, the clean rooms of selftof 0.1:
box rooms, a co-located noise-free ToF, an ideal camera, hand-held motion."""


def sim_preset(name: str, seed: int = 0, frames: int = 300) -> SimConfig:
    """Return the SimConfig of scene preset `name` (SIM_PRESETS)."""
    if name == "default":
        return SimConfig(seed=seed, frames=frames)
    if name != "simple":
        raise UsageError(f"unknown scene preset {name!r}; choose from {', '.join(SIM_PRESETS)}")
    camera = CameraConfig(
        noise_std=0.0,
        shot_noise=0.0,
        auto_exposure=False,
        auto_white_balance=False,
        motion_blur=False,
        vignetting=0.0,
        jpeg_artefacts=False,
    )
    tof = ToFConfig(
        integration_s=0.0,
        zone_bias=0.0,
        mounted_offset=False,
        signal_dropouts=False,
        range_noise=False,
        merged_status=False,
    )
    scene = SceneConfig(
        room_size_m=(2.5, 8.0),
        furniture_count=(6, 12),
        keep_out_m=0.5,
        partitions=(0, 0),
        near_wall_fraction=0.0,
        dark_fraction=0.0,
        glossy_fraction=0.0,
    )
    return SimConfig(
        seed=seed,
        frames=frames,
        camera=camera,
        tof=tof,
        scene=scene,
        motion=MotionConfig(profile="handheld"),
    )
