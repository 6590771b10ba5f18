"""The simulated VL53L5CX: zone distances against the ground truth, clock, statuses, dropouts."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from selftof.sim import CameraConfig, SimSession, ToFConfig, sim_preset

# The ToF clock is put on every other camera frame (offset 0, no jitter) so each zone can be
# compared with the camera's ground truth at the same instant.
# The clean sensor (co-located, instantaneous, no noise, dropouts or merged-pulse status) on
# the simple preset's camera.
_CLEAN = sim_preset("simple", seed=2, frames=13)
SYNCED = dataclasses.replace(
    _CLEAN,
    camera=dataclasses.replace(_CLEAN.camera, width=320, height=240, fx=262.5, fy=262.5),
    tof=dataclasses.replace(_CLEAN.tof, clock_offset_s=0.0, jitter_std_s=0.0),
)


def _zone_pixels(session: SimSession) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Return the camera pixel rows and columns of every zone (interface 2 geometry)."""
    intr = session.intrinsics
    grid = session.cfg.tof.grid
    half = math.tan(math.radians(session.cfg.tof.fov_deg) / 2)
    xs = intr.cx - intr.fx * half + 2 * intr.fx * half * np.arange(grid + 1) / grid
    ys = intr.cy - intr.fy * half + 2 * intr.fy * half * np.arange(grid + 1) / grid
    cols, rows = np.arange(intr.width), np.arange(intr.height)
    return [
        [
            (rows[(rows >= ys[r]) & (rows < ys[r + 1])], cols[(cols >= xs[c]) & (cols < xs[c + 1])])
            for c in range(grid)
        ]
        for r in range(grid)
    ]


def test_zone_means_agree_with_the_ground_truth_median() -> None:
    session = SimSession(SYNCED)
    tof = SYNCED.tof
    zones = _zone_pixels(session)
    close, total, single = 0, 0, 0
    for k, stamp in enumerate(session.tof_stamps_ns):
        i = session.camera_stamps_ns.index(stamp)
        frame = session.tof_frame(k)
        camera = session.camera_frame(i)
        prim = session.renderer.cast(session.camera_grid, camera.world_T_cam).prim
        for r in range(tof.grid):
            for c in range(tof.grid):
                if not frame.valid[r, c]:
                    continue
                rows, cols = zones[r][c]
                depth = camera.depth_m[np.ix_(rows, cols)]
                in_range = depth[depth < tof.max_range_m]
                median = float(np.median(in_range))
                error = abs(float(frame.depth_m[r, c]) - median)
                total += 1
                close += error <= tof.bin_m
                one_surface = (
                    len(np.unique(prim[np.ix_(rows, cols)])) == 1
                    and in_range.size == depth.size
                    and frame.status[r, c] == 5
                )
                if one_surface:
                    single += 1
                    # One surface: the peak's mean is the depths' mean to half a bin, and the
                    # mean differs from the median only by the skew of a slanted surface.
                    skew = abs(float(in_range.mean()) - median)
                    assert error <= tof.bin_m / 2 + skew, (k, r, c, error, skew)
    assert single > 0.25 * total  # cluttered rooms: many zones straddle surfaces
    # Zones further off than one bin straddle surfaces (table edges, legs, far walls).
    assert close > 0.8 * total


def test_clock_is_15_hz_with_offset_and_jitter() -> None:
    cfg = dataclasses.replace(SYNCED, frames=91, camera=CameraConfig(width=64, height=48, fx=52.5))
    session = SimSession(dataclasses.replace(cfg, tof=ToFConfig(jitter_std_s=0.001)))
    stamps = np.array(session.tof_stamps_ns) - cfg.start_time_ns
    period = 1e9 / 15
    assert len(stamps) in (45, 46)
    assert 0 <= stamps[0] < period + 3e6
    offsets = stamps - stamps[0] - np.arange(len(stamps)) * period
    assert 0 < np.abs(offsets).max() <= 6e6  # two jitters of at most 3 sigma
    assert not set(session.tof_stamps_ns) & set(session.camera_stamps_ns)
    synced = SimSession(cfg)
    assert set(synced.tof_stamps_ns) <= set(synced.camera_stamps_ns)


def test_statuses_noise_and_dropouts() -> None:
    cfg = dataclasses.replace(
        SYNCED,
        frames=31,
        camera=CameraConfig(width=64, height=48, fx=52.5),
        tof=dataclasses.replace(SYNCED.tof, rays_across=224),
    )
    clean = SimSession(cfg)
    noisy = SimSession(dataclasses.replace(cfg, tof=dataclasses.replace(cfg.tof, range_noise=True)))
    dropped = SimSession(dataclasses.replace(cfg, tof=dataclasses.replace(cfg.tof, drop_rate=0.3)))
    n_valid = n_dropped = 0
    for k in range(len(clean.tof_stamps_ns)):
        a, b, c = clean.tof_frame(k), noisy.tof_frame(k), dropped.tof_frame(k)
        assert set(np.unique(a.status)) <= {5, 9, 255}
        np.testing.assert_array_equal(a.valid, np.isin(a.status, (5, 9)))
        assert np.all(a.depth_m[~a.valid] == 0) and np.all(a.sigma_m[~a.valid] == 0)
        # Noise moves valid zones within a few of the sigmas they report, touches nothing else.
        np.testing.assert_array_equal(a.valid, b.valid)
        shift = np.abs(b.depth_m - a.depth_m)[a.valid]
        assert np.all(shift <= 5 * b.sigma_m[a.valid] + 0.001)
        assert np.all(b.sigma_m[a.valid] >= a.sigma_m[a.valid])
        # Dropping only removes zones (status 1 or 255); the others keep their values.
        assert np.all(c.valid <= a.valid)
        lost = a.valid & ~c.valid
        assert set(np.unique(c.status[lost])) <= {1, 255}
        np.testing.assert_array_equal(c.depth_m[c.valid], a.depth_m[c.valid])
        n_valid += int(a.valid.sum())
        n_dropped += int(lost.sum())
    assert n_dropped / n_valid == pytest.approx(0.3, abs=0.05)


def test_4x4_grid_and_far_walls_without_target() -> None:
    cfg = dataclasses.replace(
        SYNCED,
        frames=3,
        camera=CameraConfig(width=64, height=48, fx=52.5),
        tof=dataclasses.replace(SYNCED.tof, grid=4),
    )
    frame = SimSession(cfg).tof_frame(0)
    assert frame.depth_m.shape == (4, 4) and frame.grid == (4, 4)
    # With the range lifted to 100 m (SelfToF's "oracle") every zone has a target.
    far = dataclasses.replace(cfg, tof=dataclasses.replace(cfg.tof, max_range_m=100.0))
    assert SimSession(far).tof_frame(0).valid.all()
