"""A camera path inside the room: sums of slow sinusoids, time-scaled to realistic speeds.

Two profiles. Hand-held: 6-DoF, smooth walking motion. Ground robot: planar at a fixed mast
height and pitch, turning only about the vertical, and driving in stretches separated by stops
(smooth-step ramps in and out of each), so the log holds still stretches as a robot's does.

The pose is an analytic function of time, so the camera (30 Hz) and the ToF (15 Hz, its own clock)
are both rendered at their exact stamps; nothing is interpolated. Position: a few sinusoids per
axis around a point a third of the way along the room's long axis, inside the walls' margin.
Orientation: yaw pans left and right around the long axis (the camera looks across the room, at
its content), pitch looks slightly down, a little roll as a hand gives. Time scales are solved so
that the mean speed is the session's drawn speed while the speed and the angular rate stay under
`MotionConfig`'s limits.

A robot's stops are a time warp: the path is followed at path time tau(t) = integral of a speed
factor in [0, 1] (1 driving, 0 stopped), analytic like the path, so poses stay exact at any stamp.

Poses are `world_T_cam`: the camera optical frame (x right, y down, z forward) in the world frame
(z up).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from selftof.sim.config import MotionConfig

__all__ = ["Trajectory", "make_trajectory", "quaternion_xyzw", "stop_fraction"]

Array = npt.NDArray[np.float64]

# Channels of the sinusoid table: x, y, z (m), yaw, pitch, roll (rad).
_X, _Y, _Z, _YAW, _PITCH, _ROLL = range(6)
_TERMS = 2
# Frequencies (Hz at time scale 1) of the slow and the faster term of each channel.
_SLOW_HZ = (0.03, 0.07)
_FAST_HZ = (0.08, 0.16)
# Where the path's centre sits along the room's long axis (fraction from the back wall).
_CENTRE_ALONG = 0.35
# Share of the free half-width the slow and fast terms may use (together under 1).
_SLOW_SHARE = (0.4, 0.6)
_FAST_SHARE = (0.1, 0.3)
_BOB_M = (0.03, 0.12)
_YAW_JITTER_DEG = (3.0, 10.0)
_PITCH_SWING_DEG = (3.0, 10.0)
_ROLL_DEG = (1.0, 4.0)
# Solving the time scale: samples per second of session, fixed-point iterations, and the step
# of the numerical angular rate.
_SAMPLES_PER_S = 30
_SCALE_ITERS = 8
_RATE_DT_S = 1e-3
# A room too small for the margin keeps at least this much free width.
_MIN_FREE_M = 0.2


@dataclass(frozen=True)
class Trajectory:
    """world_T_cam(t), t in seconds since the first camera frame."""

    offset: Array
    """(6,) x, y, z in metres, yaw, pitch, roll in radians."""
    amplitude: Array
    """(6, K) amplitudes, same units."""
    freq_hz: Array
    """(6, K) frequencies at time scale 1."""
    phase: Array
    """(6, K) phases in radians."""
    position_scale: float = 1.0
    """Time scale of the position channels (sets the speed)."""
    rotation_scale: float = 1.0
    """Time scale of the orientation channels (sets the angular rate)."""
    stops_s: Array = field(default_factory=lambda: np.zeros((0, 2)))
    """(S, 2) start and end of each full stop, seconds; the ramps lie outside them."""
    ramp_s: float = 0.4
    """Duration of the ramp into and out of each stop."""
    profile: str = "handheld"
    """The motion profile that drew the path: handheld or robot."""

    def _scales(self) -> Array:
        return np.repeat([self.position_scale, self.rotation_scale], 3)[:, None]

    def path_time(self, t_s: Array) -> tuple[Array, Array]:
        """Return (N,) path time tau(t) and (N,) the speed factor d tau / dt in [0, 1]."""
        t = np.asarray(t_s, dtype=np.float64)
        tau = t.copy()
        factor = np.ones_like(t)
        r = self.ramp_s
        for start, end in self.stops_s:
            # Smooth-step ramp g(x) = 3x^2 - 2x^3 down to the stop, back up after it; tau loses
            # the integral of g: r (x^3 - x^4 / 2) on the way in, r (y - y^3 + y^4 / 2) out.
            x = np.clip((t - (start - r)) / r, 0.0, 1.0)
            y = np.clip((t - end) / r, 0.0, 1.0)
            held = np.clip(t - start, 0.0, end - start)
            tau -= r * (x**3 - x**4 / 2) + held + r * (y - y**3 + y**4 / 2)
            down = 3 * x**2 - 2 * x**3
            up = 3 * y**2 - 2 * y**3
            factor -= np.where(t < end, down, 1.0 - up)
        return tau, factor

    def _channels(self, t_s: Array) -> Array:
        path_t, _ = self.path_time(t_s)
        tau = path_t[:, None, None] * self._scales()
        waves = self.amplitude * np.sin(2.0 * math.pi * self.freq_hz * tau + self.phase)
        out: Array = self.offset + waves.sum(axis=-1)
        return out

    def position(self, t_s: Array) -> Array:
        """Return (N, 3) camera positions in the world."""
        return self._channels(t_s)[:, :3]

    def velocity(self, t_s: Array) -> Array:
        """Return (N, 3) velocities in m/s."""
        path_t, factor = self.path_time(t_s)
        tau = path_t[:, None, None] * self.position_scale
        omega = 2.0 * math.pi * self.freq_hz[:3]
        d = self.amplitude[:3] * omega * np.cos(omega * tau + self.phase[:3])
        out: Array = d.sum(axis=-1) * (self.position_scale * factor[:, None])
        return out

    def rotation(self, t_s: Array) -> Array:
        """Return (N, 3, 3) world_R_cam: columns are the camera's right, down, forward axes."""
        ch = self._channels(t_s)
        yaw, pitch, roll = ch[:, _YAW], ch[:, _PITCH], ch[:, _ROLL]
        forward = np.stack(
            [np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=1
        )
        # forward x world up, normalised: horizontal and to the right of the view.
        right0 = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], axis=1)
        down0 = np.cross(forward, right0)
        c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
        right = c * right0 + s * down0
        down = -s * right0 + c * down0
        return np.stack([right, down, forward], axis=2)

    def world_T_cam(self, t_s: Array) -> Array:
        """Return (N, 4, 4) poses of the camera optical frame in the world."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        out = np.zeros((len(t), 4, 4), dtype=np.float64)
        out[:, :3, :3] = self.rotation(t)
        out[:, :3, 3] = self.position(t)
        out[:, 3, 3] = 1.0
        return out

    def angular_rate(self, t_s: Array) -> Array:
        """Return (N,) angular speed in rad/s (numerical)."""
        t = np.asarray(t_s, dtype=np.float64)
        r0 = self.rotation(t)
        r1 = self.rotation(t + _RATE_DT_S)
        rel = np.einsum("nji,njk->nik", r0, r1)
        skew = rel - np.transpose(rel, (0, 2, 1))
        sin_angle = 0.5 * np.linalg.norm(
            np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1), axis=1
        )
        cos_angle = 0.5 * (np.trace(rel, axis1=1, axis2=2) - 1.0)
        out: Array = np.arctan2(sin_angle, cos_angle) / _RATE_DT_S
        return out


def _sinusoids(
    rng: np.random.Generator, amplitudes: tuple[float, float]
) -> tuple[Array, Array, Array]:
    freq = np.array([rng.uniform(*_SLOW_HZ), rng.uniform(*_FAST_HZ)])
    phase = rng.uniform(0.0, 2.0 * math.pi, size=_TERMS)
    return np.asarray(amplitudes, dtype=np.float64), freq, phase


def _stops(cfg: MotionConfig, rng: np.random.Generator, duration_s: float) -> Array:
    """Draw a robot's stops: (S, 2) start and end times, drives of `cfg.drive_s` between."""
    stops = []
    t = -rng.uniform(0.0, cfg.drive_s[1])  # the session starts somewhere in a drive
    while True:
        start = t + max(rng.uniform(*cfg.drive_s), 2.0 * cfg.ramp_s)
        end = start + rng.uniform(*cfg.stop_s)
        if start - cfg.ramp_s > duration_s:
            break
        if end + cfg.ramp_s > 0.0:
            stops.append((start, end))
        t = end + cfg.ramp_s
    return np.array(stops, dtype=np.float64).reshape(-1, 2)


def stop_fraction(traj: Trajectory, t_s: Array) -> float:
    """Return the share of the instants `t_s` at which the camera stands still."""
    _, factor = traj.path_time(t_s)
    return float(np.mean(factor <= 0.0))


def make_trajectory(
    cfg: MotionConfig, rng: np.random.Generator, room_size_m: Array, duration_s: float
) -> Trajectory:
    """Draw a path in a room of `room_size_m` (Lx, Ly, H) for a session of `duration_s`."""
    size = np.asarray(room_size_m, dtype=np.float64)
    robot_draw = rng.uniform()
    robot = cfg.profile == "robot" or (cfg.profile == "mixed" and robot_draw < cfg.robot_share)
    long_axis = int(np.argmax(size[:2]))
    offset = np.zeros(6)
    amplitude = np.zeros((6, _TERMS))
    freq = np.zeros((6, _TERMS))
    phase = np.zeros((6, _TERMS))
    forward_sign = 1.0 if rng.uniform() < 0.5 else -1.0
    for axis in (_X, _Y):
        length = float(size[axis])
        margin = min(cfg.wall_margin_m, (length - _MIN_FREE_M) / 2.0)
        lo, hi = margin, length - margin
        if axis == long_axis:
            along = _CENTRE_ALONG if forward_sign > 0 else 1.0 - _CENTRE_ALONG
            centre = float(np.clip(along * length, lo, hi))
        else:
            centre = length / 2.0
        budget = min(centre - lo, hi - centre)
        offset[axis] = centre
        shares = (rng.uniform(*_SLOW_SHARE) * budget, rng.uniform(*_FAST_SHARE) * budget)
        amplitude[axis], freq[axis], phase[axis] = _sinusoids(rng, shares)
    offset[_Z] = rng.uniform(*(cfg.robot_height_m if robot else cfg.height_m))
    amplitude[_Z], freq[_Z], phase[_Z] = _sinusoids(rng, (rng.uniform(*_BOB_M), 0.0))
    # Look down the long axis, towards the far end of the room.
    offset[_YAW] = (0.0 if long_axis == _X else math.pi / 2) + (
        0.0 if forward_sign > 0 else math.pi
    )
    sweep = (
        math.radians(rng.uniform(*cfg.yaw_sweep_deg)),
        math.radians(rng.uniform(*_YAW_JITTER_DEG)),
    )
    amplitude[_YAW], freq[_YAW], phase[_YAW] = _sinusoids(rng, sweep)
    offset[_PITCH] = math.radians(rng.uniform(*cfg.pitch_deg))
    swing = (math.radians(rng.uniform(*_PITCH_SWING_DEG)), 0.0)
    amplitude[_PITCH], freq[_PITCH], phase[_PITCH] = _sinusoids(rng, swing)
    roll = (math.radians(rng.uniform(*_ROLL_DEG)), 0.0)
    amplitude[_ROLL], freq[_ROLL], phase[_ROLL] = _sinusoids(rng, roll)
    robot_pitch = math.radians(rng.uniform(*cfg.robot_pitch_deg))
    stops = _stops(cfg, rng, duration_s)
    if robot:
        # A mobile base: the camera rides at a fixed height and pitch and turns only about the
        # vertical (no bob, no roll).
        offset[_PITCH] = robot_pitch
        amplitude[[_Z, _PITCH, _ROLL]] = 0.0

    target_speed = rng.uniform(*cfg.speed_m_s)
    span = max(duration_s, 1.0)
    t = np.linspace(0.0, span, max(2, int(span * _SAMPLES_PER_S)))
    max_rate = math.radians(cfg.max_rate_deg_s)

    def make(pos: float, rot: float) -> Trajectory:
        return Trajectory(offset, amplitude, freq, phase, pos, rot, ramp_s=cfg.ramp_s)

    # Translation and rotation get their own time scales: a hand carries the camera at walking
    # pace while it turns slowly. Fixed-point iterations on the mean speed, then shrinking while
    # a limit is crossed (a little under it, for the instants between the samples). Stops only
    # slow the path down, so the scales are solved without them: the mean speed is that of the
    # drives.
    pos = 1.0
    for _ in range(_SCALE_ITERS):
        speed = np.linalg.norm(make(pos, 1.0).velocity(t), axis=1)
        pos *= target_speed / max(float(speed.mean()), 1e-9)
    for _ in range(_SCALE_ITERS):
        over = float(np.linalg.norm(make(pos, 1.0).velocity(t), axis=1).max()) / cfg.max_speed_m_s
        if over <= 1.0:
            break
        pos *= 0.98 / over
    rot = pos
    for _ in range(_SCALE_ITERS):
        over = float(make(pos, rot).angular_rate(t).max()) / max_rate
        if over <= 1.0:
            break
        rot *= 0.98 / over
    traj = make(pos, rot)
    return dataclasses.replace(traj, stops_s=stops, profile="robot") if robot else traj


def quaternion_xyzw(rotation: Array) -> Array:
    """Return the unit quaternion (x, y, z, w), w >= 0, of a (3, 3) rotation matrix."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    # Shepperd's method: divide by the largest of the four candidates for stability.
    if trace > max(m[0, 0], m[1, 1], m[2, 2]):
        w = math.sqrt(1.0 + trace) / 2.0
        q = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], 4 * w * w]) / (4 * w)
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        x = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) / 2.0
        q = np.array([4 * x * x, m[0, 1] + m[1, 0], m[0, 2] + m[2, 0], m[2, 1] - m[1, 2]]) / (4 * x)
    elif m[1, 1] >= m[2, 2]:
        y = math.sqrt(1.0 - m[0, 0] + m[1, 1] - m[2, 2]) / 2.0
        q = np.array([m[0, 1] + m[1, 0], 4 * y * y, m[1, 2] + m[2, 1], m[0, 2] - m[2, 0]]) / (4 * y)
    else:
        z = math.sqrt(1.0 - m[0, 0] - m[1, 1] + m[2, 2]) / 2.0
        q = np.array([m[0, 2] + m[2, 0], m[1, 2] + m[2, 1], 4 * z * z, m[1, 0] - m[0, 1]]) / (4 * z)
    q /= np.linalg.norm(q)
    out: Array = q if q[3] >= 0 else -q
    return out
