"""Rooms, camera paths and materials: limits, conventions, periodic textures, mip sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from selftof.sim import MotionConfig, SceneConfig
from selftof.sim.scene import Box, Cylinder, Sphere, furnish, make_room
from selftof.sim.textures import MATERIAL_KINDS, TextureAtlas, make_material
from selftof.sim.trajectory import make_trajectory, quaternion_xyzw


@pytest.mark.parametrize("seed", range(6))
def test_paths_keep_to_the_room_and_the_motion_limits(seed: int) -> None:
    cfg = MotionConfig()
    rng = np.random.default_rng(seed)
    room = make_room(SceneConfig(), rng)
    traj = make_trajectory(cfg, rng, room, duration_s=10.0)
    t = np.linspace(0.0, 10.0, 2001)  # 200 Hz, finer than the solver's samples
    speed = np.linalg.norm(traj.velocity(t), axis=1)
    rate = np.degrees(traj.angular_rate(t))
    assert speed.max() <= cfg.max_speed_m_s * 1.01
    assert rate.max() <= cfg.max_rate_deg_s * 1.01
    assert speed.mean() >= 0.1  # hand-held pace: 0.1 to 0.5 m/s
    assert rate.max() > 3.0  # it does turn
    # The velocity is the derivative of the position.
    numeric = np.gradient(traj.position(t), t, axis=0)
    np.testing.assert_allclose(numeric[5:-5], traj.velocity(t)[5:-5], atol=1e-3)
    xy = traj.position(t)[:, :2]
    margin = min(cfg.wall_margin_m, (room[:2].min() - 0.2) / 2)
    assert np.all(xy >= margin - 1e-9) and np.all(xy <= room[:2] - margin + 1e-9)


def test_poses_are_optical_frames() -> None:
    rng = np.random.default_rng(1)
    traj = make_trajectory(MotionConfig(), rng, np.array([5.0, 4.0, 2.8]), 5.0)
    poses = traj.world_T_cam(np.linspace(0, 5, 50))
    rot = poses[:, :3, :3]
    np.testing.assert_allclose(
        rot.transpose(0, 2, 1) @ rot, np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    # Camera y (down) points down in a z-up world; the view looks slightly down on average.
    assert np.all(rot[:, 2, 1] < -0.8)
    assert np.mean(rot[:, 2, 2]) < 0
    np.testing.assert_array_equal(poses[:, 3], np.broadcast_to([0, 0, 0, 1], (50, 4)))


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        x, y, z, w = q
        rot = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        back = quaternion_xyzw(rot)
        assert back[3] >= 0
        np.testing.assert_allclose(back, q if q[3] >= 0 else -q, atol=1e-12)


def _footprint_distance(prim: Box | Cylinder | Sphere, xy: np.ndarray) -> np.ndarray:
    if isinstance(prim, Box):
        c, s = math.cos(prim.yaw_rad), math.sin(prim.yaw_rad)
        rel = xy - prim.centre_m[:2]
        local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)
        out = np.maximum(np.abs(local) - prim.half_m[:2], 0.0)
        return np.hypot(out[:, 0], out[:, 1])
    centre = prim.centre_xy_m if isinstance(prim, Cylinder) else prim.centre_m[:2]
    return np.linalg.norm(xy - centre, axis=1) - prim.radius_m


@pytest.mark.parametrize("seed", range(4))
def test_furniture_stays_in_the_room_and_off_the_path(seed: int) -> None:
    cfg = SceneConfig(keep_out_m=0.5)
    rng = np.random.default_rng(seed)
    room = make_room(cfg, rng)
    path = np.stack([np.linspace(1.0, room[0] - 1.0, 50), np.full(50, room[1] / 2)], axis=1)
    scene = furnish(cfg, rng, room, path)
    assert len(scene.primitives) >= 5
    assert 2.4 <= room[2] <= 3.2 and np.all((room[:2] >= 2.5) & (room[:2] <= 8.0))
    kinds = {scene.materials[m].kind for m in scene.room.materials}
    assert kinds <= set(MATERIAL_KINDS)
    for prim in scene.primitives:
        if isinstance(prim, Box) and min(prim.half_m[:2]) < 0.035 and prim.centre_m[2] > 0.7:
            continue  # wall decor: flat on a wall, where the path never goes
        assert _footprint_distance(prim, path).min() >= cfg.keep_out_m - 1e-6, prim
    for light in scene.lights:
        assert np.all(light.position_m > 0) and np.all(light.position_m < room)


@pytest.mark.parametrize("kind", MATERIAL_KINDS)
def test_materials_tile_without_seams(kind: str) -> None:
    mat = make_material(kind, np.random.default_rng(0), size=64, texel_m=0.01)
    tile = mat.tile
    assert tile.shape == (64, 64, 3) and tile.dtype == np.float32
    assert tile.min() >= 0.03 and tile.max() <= 0.92
    inside = np.abs(np.diff(tile, axis=1)).mean() + 1e-4
    seam = np.abs(tile[:, 0] - tile[:, -1]).mean()
    assert seam < 4 * inside, (kind, seam, inside)
    again = make_material(kind, np.random.default_rng(0), size=64, texel_m=0.01)
    np.testing.assert_array_equal(tile, again.tile)


def test_plain_paint_is_low_texture() -> None:
    rng = np.random.default_rng(3)

    def contrast(tile: np.ndarray) -> float:
        return float((tile.std(axis=(0, 1)) / tile.mean(axis=(0, 1))).max())

    for _ in range(5):
        plain = make_material("plain", rng, 64).tile
        noise = make_material("noise", rng, 64).tile
        assert contrast(plain) < 0.03 < contrast(noise)


def test_atlas_samples_texels_wraps_and_blurs_with_distance() -> None:
    rng = np.random.default_rng(0)
    a, b = make_material("noise", rng, 16, 0.01), make_material("tiles", rng, 32, 0.02)
    atlas = TextureAtlas([a, b])
    i, j = np.array([3, 15, 0]), np.array([5, 0, 15])
    u = ((i + 0.5) * 0.01).astype(np.float32)
    v = ((j + 0.5) * 0.01).astype(np.float32)
    fine = np.full(3, 1e-4, np.float32)
    mat = np.zeros(3, np.int64)
    np.testing.assert_allclose(atlas.sample(mat, u, v, fine), a.tile[j, i], atol=1e-6)
    # One period further (0.16 m) is the same texel.
    np.testing.assert_allclose(atlas.sample(mat, u + 0.16, v - 0.16, fine), a.tile[j, i], atol=1e-5)
    # Seen from far away the texture averages to its mean colour (the coarsest mip level).
    far = atlas.sample(np.ones(3, np.int64), u, v, np.full(3, 10.0, np.float32))
    np.testing.assert_allclose(far, np.broadcast_to(b.tile.mean(axis=(0, 1)), (3, 3)), atol=0.03)
