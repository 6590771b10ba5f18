"""The ray caster against analytic answers: depths of walls, boxes, cylinders and spheres, the
culling, and Lambertian shading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from selftof.sim import SimConfig, SimSession
from selftof.sim.render import RayGrid, Renderer
from selftof.sim.scene import Box, Cylinder, Light, Room, Scene, Sphere
from selftof.sim.textures import Material
from selftof.types import Intrinsics

ROOM = np.array([6.0, 4.0, 3.0])
INTR = Intrinsics(
    fx=100.0, fy=100.0, cx=40.0, cy=30.0, width=81, height=61
)  # centre pixel (40, 30)
GRID = RayGrid.from_intrinsics(INTR)


def _flat(albedo: float = 0.5) -> Material:
    return Material("plain", np.full((8, 8, 3), albedo, np.float32), 0.01)


def _scene(*prims: Box | Cylinder | Sphere, lights: tuple[Light, ...] = ()) -> Scene:
    return Scene(Room(ROOM), tuple(prims), (_flat(),), lights, ambient=0.3)


def _looking_along_x(x: float, y: float, z: float) -> np.ndarray:
    """Return world_T_cam for a camera at (x, y, z) looking along +x, level, upright."""
    pose = np.eye(4)
    pose[:3, 0] = [0.0, -1.0, 0.0]  # right
    pose[:3, 1] = [0.0, 0.0, -1.0]  # down
    pose[:3, 2] = [1.0, 0.0, 0.0]  # forward
    pose[:3, 3] = [x, y, z]
    return pose


def _centre(depth: np.ndarray) -> float:
    return float(depth[30, 40])


def test_empty_room_depth_is_the_z_distance_to_the_walls() -> None:
    renderer = Renderer(_scene(), near_m=0.05)
    hits = renderer.cast(GRID, _looking_along_x(1.0, 2.0, 1.5))
    assert _centre(hits.depth_m) == pytest.approx(5.0, abs=1e-5)  # the wall x = 6
    # z-depth, not ray length: a whole row at the wall's height sees the same wall at depth 5.
    np.testing.assert_allclose(hits.depth_m[30, 20:61], 5.0, atol=1e-5)
    # Every hit lies on the room's boundary.
    p = hits.dirs * hits.depth_m + np.array([1.0, 2.0, 1.5])[:, None, None]
    gaps = np.minimum(p, ROOM[:, None, None] - p).min(axis=0)
    assert np.abs(gaps).max() < 1e-4
    assert (hits.prim == 0).all()


def test_boxes_cylinders_and_spheres_at_their_analytic_depths() -> None:
    materials = (0, 0, 0, 0, 0, 0)
    cases = [
        (Box(np.array([4.0, 2.0, 1.5]), np.array([0.5, 0.5, 0.5]), 0.0, materials), 2.5),
        # A cube turned 45 degrees shows its vertical edge at centre - half * sqrt(2).
        (
            Box(np.array([4.0, 2.0, 1.5]), np.array([0.5, 0.5, 0.5]), math.pi / 4, materials),
            3.0 - 0.5 * math.sqrt(2),
        ),
        (Box(np.array([4.0, 2.0, 1.5]), np.array([0.5, 0.2, 0.5]), math.pi / 2, materials), 2.8),
        (Cylinder(np.array([4.0, 2.0]), 0.0, 2.0, 0.3, (0, 0, 0)), 2.7),
        (Sphere(np.array([4.0, 2.0, 1.5]), 0.4, 0), 2.6),
    ]
    for prim, expected in cases:
        hits = Renderer(_scene(prim), near_m=0.05).cast(GRID, _looking_along_x(1.0, 2.0, 1.5))
        assert _centre(hits.depth_m) == pytest.approx(expected, abs=1e-4), prim
        assert hits.prim[30, 40] == 1
        assert hits.prim[0, 0] == 0  # the corner ray still sees the room


def test_cylinder_top_seen_from_above() -> None:
    cyl = Cylinder(np.array([3.0, 2.0]), 0.0, 0.5, 0.4, (0, 0, 0))
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = [0, -1, 0], [-1, 0, 0], [0, 0, -1]  # looking down
    pose[:3, 3] = [3.0, 2.0, 2.0]
    hits = Renderer(_scene(cyl), near_m=0.05).cast(GRID, pose)
    assert _centre(hits.depth_m) == pytest.approx(1.5, abs=1e-5)
    normal, _, _, _ = (
        Renderer(_scene(cyl), near_m=0.05)
        .geoms[1]
        .surface(np.array([[3.1], [2.0], [0.5]], np.float32))
    )
    np.testing.assert_allclose(normal[:, 0], [0.0, 0.0, 1.0])


def test_culling_changes_nothing() -> None:
    """Testing each primitive only inside its projected rectangle equals testing every ray."""
    session = SimSession(SimConfig(seed=5, frames=30))
    renderer = session.renderer
    full = (0, session.camera_grid.height, 0, session.camera_grid.width)
    for t in (0.0, 0.5, 0.9):
        pose = session.trajectory.world_T_cam(np.array([t]))[0]
        culled = renderer.cast(session.camera_grid, pose)
        rects = renderer._rects(pose[:3, :3], pose[:3, 3], session.camera_grid)
        assert any(r is None or r != full for r in rects)  # culling does cut work here
        renderer._rects = lambda *_, n=len(rects): [full] * n  # type: ignore[method-assign]
        brute = renderer.cast(session.camera_grid, pose)
        del renderer._rects
        np.testing.assert_array_equal(culled.depth_m, brute.depth_m)
        np.testing.assert_array_equal(culled.prim, brute.prim)


def test_lambertian_shading_of_a_flat_wall() -> None:
    light = Light(np.array([5.0, 2.0, 1.5]), 1.0)  # 1 m in front of the wall x = 6
    scene = Scene(Room(ROOM), (), (_flat(0.5),), (light,), ambient=0.3, light_ref_m=2.0)
    renderer = Renderer(scene, near_m=0.05)
    hits = renderer.cast(GRID, _looking_along_x(1.0, 2.0, 1.5))
    radiance = renderer.shade(hits)
    # Centre: the wall point straight under the light, cos = 1, distance 1 m.
    direct = 1.0 * 2.0**2 / (1.0 + 0.05)
    expected = 0.5 * (0.3 + 0.7 * direct)
    np.testing.assert_allclose(radiance[30, 40], expected, rtol=1e-5)
    # Off-centre the wall gets the light at an angle and further away: darker.
    assert radiance[30, 80, 0] < radiance[30, 40, 0]
    image = renderer.image(hits, exposure=1.0)
    assert image.dtype == np.uint8 and image.shape == (61, 81, 3)
    assert image[30, 40, 0] == 255  # a lamp 1 m away saturates
