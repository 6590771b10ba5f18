"""Each realism switch of the simulator changes what it should and nothing else.

Camera effects change the image only (never the depth, the pose or the zones); ToF effects change
the zones only; scene finishes change the look, not the geometry; the mounting changes the ToF's
pose and nothing of the camera. Sessions are small (96 x 72 camera, 160 x 160 ToF rays).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from selftof.config import apply_overrides
from selftof.io.msgdefs import typestore
from selftof.sim import SimConfig, SimSession, sim_preset, simulate_session
from selftof.sim.scene import Box
from selftof.sim.trajectory import quaternion_xyzw

WIDTH, HEIGHT = 96, 72
_FOCAL = 525.0 * WIDTH / 640
_CAMERA_OFF = [
    "camera.noise_std=0",
    "camera.shot_noise=0",
    "camera.auto_exposure=false",
    "camera.auto_white_balance=false",
    "camera.motion_blur=false",
    "camera.vignetting=0",
    "camera.jpeg_artefacts=false",
]


def _cfg(*overrides: str, seed: int = 5, frames: int = 12, scene: str = "default") -> SimConfig:
    base = sim_preset(scene, seed=seed, frames=frames)
    small = dataclasses.replace(
        base,
        camera=dataclasses.replace(base.camera, width=WIDTH, height=HEIGHT, fx=_FOCAL, fy=_FOCAL),
        tof=dataclasses.replace(base.tof, rays_across=160),
        # Fewer pieces: quicker to build and render, still a room with depth steps.
        scene=dataclasses.replace(base.scene, furniture_count=(4, 6), wall_decor_count=(1, 2)),
    )
    return apply_overrides(small, list(overrides))


def _pair(
    name: str, on: str, off: str, *common: str, **kw: object
) -> tuple[SimSession, SimSession]:
    """Return sessions with the switch `name` set to `on` and to `off`, all else equal."""
    return (
        SimSession(_cfg(*common, f"{name}={on}", **kw)),  # type: ignore[arg-type]
        SimSession(_cfg(*common, f"{name}={off}", **kw)),  # type: ignore[arg-type]
    )


def _same_geometry_and_zones(a: SimSession, b: SimSession, frames: range) -> None:
    for i in frames:
        fa, fb = a.camera_frame(i), b.camera_frame(i)
        np.testing.assert_array_equal(fa.depth_m, fb.depth_m)
        np.testing.assert_array_equal(fa.world_T_cam, fb.world_T_cam)
    for k in (0, len(a.tof_stamps_ns) - 1):
        za, zb = a.tof_frame(k), b.tof_frame(k)
        np.testing.assert_array_equal(za.depth_m, zb.depth_m)
        np.testing.assert_array_equal(za.status, zb.status)


# -- camera ------------------------------------------------------------------------------------


def test_vignetting_darkens_the_corners_only() -> None:
    on, off = _pair("camera.vignetting", "0.25", "0", *_CAMERA_OFF)
    a, b = on.camera_frame(4).image_rgb.astype(int), off.camera_frame(4).image_rgb.astype(int)
    centre = (slice(HEIGHT // 2 - 2, HEIGHT // 2 + 2), slice(WIDTH // 2 - 2, WIDTH // 2 + 2))
    assert np.abs(a[centre] - b[centre]).max() <= 1
    for corner in ((0, 0), (0, -1), (-1, 0), (-1, -1)):
        assert a[corner].sum() < b[corner].sum()
    # Linear radiance x 0.75 in the corners: sRGB about 0.75 ** (1 / 2.2) = 0.88.
    ratio = a[[0, 0, -1, -1], [0, -1, 0, -1]].sum() / b[[0, 0, -1, -1], [0, -1, 0, -1]].sum()
    assert ratio == pytest.approx(0.75 ** (1 / 2.2), abs=0.04)
    _same_geometry_and_zones(on, off, range(0, 12, 4))


def test_auto_exposure_and_white_balance_follow_the_scene() -> None:
    ae, fixed = _pair("camera.auto_exposure", "true", "false", *_CAMERA_OFF, frames=40)
    np.testing.assert_array_equal(fixed.gains, np.ones_like(fixed.gains))
    gain = ae.gains
    assert np.all(gain[:, 0] == gain[:, 1]) and np.all(gain[:, 1] == gain[:, 2])  # no colour
    assert gain[0, 0] == 1.0 and np.ptp(gain) > 0.01  # it moves as the view changes
    # Lagged: the gain changes by at most the filter's step between frames.
    assert np.abs(np.diff(np.log(gain[:, 0]))).max() < 0.1
    assert not np.array_equal(ae.camera_frame(30).image_rgb, fixed.camera_frame(30).image_rgb)
    _same_geometry_and_zones(ae, fixed, range(0, 40, 30))

    awb = SimSession(_cfg(*_CAMERA_OFF, "camera.auto_white_balance=true", frames=40))
    assert np.ptp(awb.gains, axis=1).max() > 0.01  # channels get their own gains


def test_a_still_camera_keeps_its_exposure() -> None:
    cfg = _cfg(
        *_CAMERA_OFF,
        "camera.auto_exposure=true",
        "motion.profile=robot",
        "motion.stop_s=2,2",
        "motion.drive_s=2,2",
        frames=150,
    )
    session = SimSession(cfg)
    stops = session.trajectory.stops_s
    t = session.camera_times_s
    inside = (t > stops[0, 0] + 1.5) & (t < stops[0, 1])  # after the lag has settled
    assert inside.sum() >= 10
    gains = session.gains[inside]
    assert np.ptp(gains, axis=0).max() < 0.01


def test_motion_blur_smears_moving_frames_only() -> None:
    # A long shutter, so that a small image blurs by pixels.
    common = [*_CAMERA_OFF, "camera.exposure_time_s=0.08", "motion.profile=robot"]
    common.append("motion.stop_s=1.5,1.5")
    blur, sharp = _pair("camera.motion_blur", "true", "false", *common, frames=120)
    session = blur
    _, factor = session.trajectory.path_time(session.camera_times_s)
    moving = int(np.argmax(factor))
    still = int(np.flatnonzero(factor == 0)[0])

    def energy(img: np.ndarray) -> float:
        return float(np.abs(np.diff(img.astype(float), axis=1)).mean())

    a, b = blur.camera_frame(moving).image_rgb, sharp.camera_frame(moving).image_rgb
    assert not np.array_equal(a, b) and energy(a) < energy(b)
    np.testing.assert_array_equal(
        blur.camera_frame(still).image_rgb, sharp.camera_frame(still).image_rgb
    )
    _same_geometry_and_zones(blur, sharp, range(moving, moving + 1))


def test_jpeg_artefacts_are_small_and_only_on_raw_images() -> None:
    on, off = _pair("camera.jpeg_artefacts", "true", "false", *_CAMERA_OFF[:6], frames=4)
    a, b = on.camera_frame(3).image_rgb.astype(int), off.camera_frame(3).image_rgb.astype(int)
    assert 0 < np.abs(a - b).mean() < 4.0
    _same_geometry_and_zones(on, off, range(0, 4, 3))
    # A JPEG log's compression is the artefact: the switch then changes nothing.
    on.cfg = dataclasses.replace(on.cfg, image_format="jpeg")
    np.testing.assert_array_equal(on.camera_frame(3).image_rgb, b)


def test_shot_noise_grows_with_brightness() -> None:
    session = SimSession(_cfg(*_CAMERA_OFF))
    unit = np.random.default_rng(0).standard_normal(3 * 200 * 200).astype(np.float32)
    for level in (0.05, 0.5):
        radiance = np.full((200, 200, 3), level, np.float32)
        clean = session.renderer.to_srgb(radiance).astype(float)
        read = session.renderer.to_srgb(radiance, unit, 0.004, 0.0).astype(float)
        shot = session.renderer.to_srgb(radiance, unit, 0.004, 0.0004).astype(float)
        assert (read - clean).std() == pytest.approx(0.004 * 255, rel=0.25)
        expected = math.sqrt(0.004**2 + 0.0004 * clean.mean() / 255) * 255
        assert (shot - clean).std() == pytest.approx(expected, rel=0.15)


# -- ToF ---------------------------------------------------------------------------------------


def test_mounting_moves_the_tof_only_and_is_logged(tmp_path: Path) -> None:
    on, off = _pair("tof.mounted_offset", "true", "false", *_CAMERA_OFF[:2])
    np.testing.assert_array_equal(off.cam_T_tof, np.eye(4))
    tof = on.cfg.tof
    offset = on.cam_T_tof[:3, 3] - np.asarray(tof.mount_offset_m)
    assert np.all(np.abs(offset) <= tof.mount_jitter_m)
    angle = math.degrees(math.acos((np.trace(on.cam_T_tof[:3, :3]) - 1) / 2))
    assert 0 < angle <= math.sqrt(3) * tof.mount_rotation_deg
    for i in (0, 6):
        np.testing.assert_array_equal(on.camera_frame(i).image_rgb, off.camera_frame(i).image_rgb)
    assert not np.array_equal(on.tof_frame(2).depth_m, off.tof_frame(2).depth_m)

    log = tmp_path / "m.mcap"
    simulate_session(dataclasses.replace(on.cfg, frames=3), log)
    with AnyReader([log], default_typestore=typestore()) as reader:
        (conn,) = [c for c in reader.connections if c.topic == "/tf_static"]
        _, _, raw = next(reader.messages(connections=[conn]))
        link = reader.deserialize(raw, conn.msgtype).transforms[0]
    assert (link.header.frame_id, link.child_frame_id) == (
        "camera_color_optical_frame",
        "tof_optical_frame",
    )
    t, q = link.transform.translation, link.transform.rotation
    np.testing.assert_allclose([t.x, t.y, t.z], on.cam_T_tof[:3, 3])
    np.testing.assert_allclose([q.x, q.y, q.z, q.w], quaternion_xyzw(on.cam_T_tof[:3, :3]))


def test_signal_dropouts_lose_dark_and_far_zones_with_status_1() -> None:
    on, off = _pair("tof.signal_dropouts", "true", "false", *_CAMERA_OFF)
    for k in range(0, len(on.tof_stamps_ns), 2):
        a, b = on.tof_frame(k), off.tof_frame(k)
        assert np.all(a.valid <= b.valid) and 1 not in b.status
        lost = b.valid & ~a.valid
        assert np.all(a.status[lost] == 1)
        np.testing.assert_array_equal(a.depth_m[a.valid], b.depth_m[a.valid])
    # A black room returns too little anywhere; a dim sensor loses its far zones first.
    on._ir[:] = 0.02
    assert not on.tof_frame(0).valid.any()
    on._ir[:] = 0.9
    bright = off.tof_frame(0)
    for white_range_m in (3.0, 2.5, 2.0, 1.5, 1.0):
        on.cfg = dataclasses.replace(
            on.cfg, tof=dataclasses.replace(on.cfg.tof, white_range_m=white_range_m)
        )
        kept = on.tof_frame(0).valid
        lost = bright.valid & ~kept
        if lost.any() and kept.any():
            break
    assert lost.any() and kept.any()
    assert bright.depth_m[lost].mean() > bright.depth_m[kept].mean()


def test_merged_status_marks_zones_over_depth_steps() -> None:
    on, off = _pair(
        "tof.merged_status", "true", "false", *_CAMERA_OFF, "scene.furniture_count=10,12", frames=30
    )
    merged = 0
    for k in range(len(on.tof_stamps_ns)):
        a, b = on.tof_frame(k), off.tof_frame(k)
        assert 9 not in b.status
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
        assert np.all(b.status[a.status == 9] == 5)
        merged += int((a.status == 9).sum())
    assert merged > 0


def test_zone_bias_scales_each_zone_by_a_fixed_factor() -> None:
    on, off = _pair("tof.zone_bias", "0.02", "0", "tof.range_noise=false", *_CAMERA_OFF)
    assert np.all(off.zone_gain == 1.0)
    assert 0.005 < np.std(on.zone_gain) < 0.04
    for k in range(len(on.tof_stamps_ns)):
        a, b = on.tof_frame(k), off.tof_frame(k)
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_allclose(
            a.depth_m[a.valid], (b.depth_m * on.zone_gain)[a.valid], atol=0.0011
        )


def test_integration_smears_zones_only_while_moving() -> None:
    common = [*_CAMERA_OFF, "motion.profile=robot", "motion.stop_s=1.5,1.5"]
    smear, instant = _pair("tof.integration_s", "0.06", "0", *common, frames=120)
    _, factor = smear.trajectory.path_time(smear.tof_times_s)
    # Still for the whole window (plus the ramps): the same rays, the same zones.
    still = np.flatnonzero(factor == 0)
    settled = [k for k in still if k - 1 in still and k + 1 in still]
    assert settled
    for k in settled[:2]:
        np.testing.assert_array_equal(smear.tof_rays(k).depth_m, instant.tof_rays(k).depth_m)
    moving = int(np.argmax(factor))
    assert not np.array_equal(smear.tof_rays(moving).depth_m, instant.tof_rays(moving).depth_m)
    for i in (0, 60):
        np.testing.assert_array_equal(
            smear.camera_frame(i).image_rgb, instant.camera_frame(i).image_rgb
        )


# -- scene and motion --------------------------------------------------------------------------


def _full_height_blocks(session: SimSession) -> list[Box]:
    height = session.scene.room.size_m[2]
    return [
        p
        for p in session.scene.primitives
        if isinstance(p, Box) and abs(2 * p.half_m[2] - height) < 1e-9 and p.centre_m[2] > 0
    ]


def test_partitions_shape_the_room_and_keep_the_path() -> None:
    with_blocks = [SimSession(_cfg(*_CAMERA_OFF, "scene.partitions=2,2", seed=s)) for s in (0, 1)]
    without = [SimSession(_cfg(*_CAMERA_OFF, "scene.partitions=0,0", seed=s)) for s in (0, 1)]
    assert any(_full_height_blocks(s) for s in with_blocks)
    assert not any(_full_height_blocks(s) for s in without)
    for a, b in zip(with_blocks, without, strict=True):
        t = a.camera_times_s
        np.testing.assert_array_equal(a.trajectory.world_T_cam(t), b.trajectory.world_T_cam(t))
        np.testing.assert_array_equal(a.scene.room.size_m, b.scene.room.size_m)
        for block in _full_height_blocks(a):
            # Against a wall: some face is flush with the room's boundary.
            lo = block.centre_m[:2] - block.half_m[:2]
            hi = block.centre_m[:2] + block.half_m[:2]
            size = a.scene.room.size_m[:2]
            assert np.any(np.isclose(lo, 0.0)) or np.any(np.isclose(hi, size))


@pytest.mark.parametrize(
    ("name", "on", "off"),
    [
        ("scene.dark_fraction", "0.5", "0"),
        ("scene.glossy_fraction", "0.5", "0"),
    ],
)
def test_material_finishes_change_the_look_not_the_geometry(name: str, on: str, off: str) -> None:
    a, b = _pair(name, on, off, *_CAMERA_OFF, frames=4)
    mats_a, mats_b = a.scene.materials, b.scene.materials
    assert len(mats_a) == len(mats_b)
    if "dark" in name:
        darker = [m1.tile.mean() < m2.tile.mean() for m1, m2 in zip(mats_a, mats_b, strict=True)]
        assert any(darker)
        assert all(
            m1.ir_reflectance < m2.ir_reflectance
            for m1, m2, d in zip(mats_a, mats_b, darker, strict=True)
            if d
        )
    else:
        assert any(m.specular > 0 for m in mats_a) and all(m.specular == 0 for m in mats_b)
    assert not np.array_equal(a.camera_frame(3).image_rgb, b.camera_frame(3).image_rgb)
    for i in (0, 3):
        np.testing.assert_array_equal(a.camera_frame(i).depth_m, b.camera_frame(i).depth_m)


def test_robot_profile_is_planar_and_stops() -> None:
    session = SimSession(_cfg(*_CAMERA_OFF, "motion.profile=robot", frames=300))
    traj = session.trajectory
    t = np.linspace(0.0, session.duration_s, 1201)
    poses = traj.world_T_cam(t)
    assert traj.profile == "robot" and len(traj.stops_s) >= 1
    np.testing.assert_allclose(poses[:, 2, 3], poses[0, 2, 3])  # a fixed mast height
    forward, right = poses[:, :3, 2], poses[:, :3, 0]
    np.testing.assert_allclose(forward[:, 2], forward[0, 2], atol=1e-12)  # a fixed pitch
    np.testing.assert_allclose(right[:, 2], 0.0, atol=1e-12)  # no roll
    _, factor = traj.path_time(t)
    stopped = factor == 0
    assert 0.05 < stopped.mean() < 0.6
    speed = np.linalg.norm(traj.velocity(t), axis=1)
    assert np.all(speed[stopped] == 0) and speed.max() <= session.cfg.motion.max_speed_m_s * 1.01
    still = poses[stopped]
    first_stop = still[: np.argmax(np.diff(np.flatnonzero(stopped)) > 1) or len(still)]
    np.testing.assert_array_equal(first_stop, np.broadcast_to(first_stop[0], first_stop.shape))
    numeric = np.gradient(traj.position(t), t, axis=0)
    np.testing.assert_allclose(numeric[5:-5], traj.velocity(t)[5:-5], atol=2e-3)

    handheld = SimSession(_cfg(*_CAMERA_OFF, "motion.profile=handheld", frames=300)).trajectory
    assert handheld.profile == "handheld" and len(handheld.stops_s) == 0
    assert np.ptp(handheld.position(t)[:, 2]) > 0.005  # it bobs


def test_simple_preset_switches_every_effect_off() -> None:
    cfg = sim_preset("simple")
    cam, tof, scene = cfg.camera, cfg.tof, cfg.scene
    assert cam.noise_std == cam.shot_noise == cam.vignetting == 0
    assert not (cam.auto_exposure or cam.auto_white_balance or cam.motion_blur)
    assert not cam.jpeg_artefacts
    assert not (tof.mounted_offset or tof.signal_dropouts or tof.range_noise)
    assert not tof.merged_status and tof.zone_bias == 0 and tof.integration_s == 0
    assert scene.partitions == (0, 0) and scene.dark_fraction == scene.glossy_fraction == 0
    assert scene.near_wall_fraction == 0 and cfg.motion.profile == "handheld"
    default = sim_preset("default", seed=3, frames=9)
    assert default == SimConfig(seed=3, frames=9)


def test_every_effect_on_stays_reproducible_across_workers(tmp_path: Path) -> None:
    cfg = _cfg(frames=5)
    simulate_session(cfg, tmp_path / "a.mcap")
    simulate_session(cfg, tmp_path / "b.mcap", workers=2)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
