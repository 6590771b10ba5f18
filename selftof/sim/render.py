"""Vectorised ray casting of a scene into RGB and metric z-depth (numpy, float32).

A `RayGrid` is a separable grid of rays in normalised image coordinates (x/z, y/z): the camera's
pixel centres, or the ToF's sample grid over its square field of view. Each ray's direction has
z = 1 in the camera frame, so the ray parameter of a hit is its z-depth (REP 118's depth), not the
range along the ray.

Casting tests every primitive only against the rays inside the image rectangle its bounding box
projects to (the room, which surrounds the camera, against all). Shading sorts the hit pixels by
primitive so each primitive computes its normals and surface coordinates on one contiguous slice,
then samples all textures and lights in one pass: Lambertian reflection of point lights plus an
ambient term and, on glossy materials, a Blinn-Phong highlight; no shadows. Per pixel only exactly
rounded arithmetic and square roots run, so a frame's bytes do not depend on the machine's vector
units. `to_srgb` turns linear radiance into the camera's 8-bit sRGB with read and shot noise;
`incidence` gives the ToF what its return signal needs (material, incidence angle, range).

numpy rather than torch: single-threaded numpy measured 2x faster than torch's one-thread CPU
kernels on these element-wise passes here, and torch's two-thread kernels slow down several times
on a busy two-core machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from selftof.sim.scene import Box, Cylinder, Scene, Sphere
from selftof.sim.textures import TextureAtlas
from selftof.types import Intrinsics

__all__ = ["Hits", "RayGrid", "Renderer"]

Array = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
I64 = npt.NDArray[np.int64]
Rect = tuple[int, int, int, int]
Surface = tuple[F32, F32, F32, I64]

# Footprint of a pixel seen at a grazing angle grows as 1 / cos; capped so that grazing floors
# blur at most to this cosine's level.
_MIN_COS = 0.25
# Softens the point lights' 1/d^2 singularity (m^2): a lamp is not a point.
_LIGHT_SOFT_M2 = 0.05
# Tone curve: linear radiance is looked up in a table of this many sRGB levels.
_TONE_LEVELS = 4096
_SRGB_GAMMA = 2.2
# Extra rays around a primitive's projected rectangle, against rounding.
_RECT_PAD = 1
# Glossy lobe exponent 2 ** 5 = 32, by five squarings.
_SPECULAR_SQUARINGS = 5


@dataclass(frozen=True)
class RayGrid:
    """Rays through (x0 + i * dx, y0 + j * dy, 1) in the camera frame, i < width, j < height."""

    x0: float
    dx: float
    width: int
    y0: float
    dy: float
    height: int

    @classmethod
    def from_intrinsics(cls, intr: Intrinsics) -> RayGrid:
        """Return the rays through the pixel centres of a pinhole camera."""
        return cls(
            -intr.cx / intr.fx,
            1.0 / intr.fx,
            intr.width,
            -intr.cy / intr.fy,
            1.0 / intr.fy,
            intr.height,
        )

    @classmethod
    def square_fov(cls, fov_deg: float, samples: int) -> RayGrid:
        """Return `samples` x `samples` rays tiling a square field of view uniformly in x/z."""
        half = math.tan(math.radians(fov_deg) / 2.0)
        step = 2.0 * half / samples
        return cls(-half + step / 2, step, samples, -half + step / 2, step, samples)

    def xs(self) -> F32:
        """Return (width,) float32 normalised x of the columns."""
        return (self.x0 + self.dx * np.arange(self.width)).astype(np.float32)

    def ys(self) -> F32:
        """Return (height,) float32 normalised y of the rows."""
        return (self.y0 + self.dy * np.arange(self.height)).astype(np.float32)


@dataclass
class Hits:
    """The nearest surface along every ray of a grid."""

    depth_m: F32
    """(H, W) float32 z-depth; inf where a ray hits nothing."""
    prim: npt.NDArray[np.int16]
    """(H, W) int16 primitive index: 0 the room, i + 1 the scene's primitive i, -1 nothing."""
    dirs: F32
    """(3, H, W) float32 ray directions in the world frame (z = 1 in the camera frame)."""
    origin_m: Array
    """(3,) camera position in the world."""
    grid: RayGrid
    room_axis: npt.NDArray[np.int8]
    """(H, W) int8 axis (0 x, 1 y, 2 z) of the room wall each ray leaves through."""


def _slab(d: F32, inv: F32, o: Array, lo: Array, hi: Array, near: float) -> F32:
    """Return the entry depth of rays o + t d into the box [lo, hi] (inf where they miss)."""
    t_near = np.full(d.shape[1:], -np.inf, dtype=np.float32)
    t_far = np.full(d.shape[1:], np.inf, dtype=np.float32)
    for a in range(3):
        ta = inv[a] * np.float32(lo[a] - o[a])
        tb = inv[a] * np.float32(hi[a] - o[a])
        np.maximum(t_near, np.minimum(ta, tb), out=t_near)
        np.minimum(t_far, np.maximum(ta, tb, out=ta), out=t_far)
    miss = (t_near > t_far) | (t_near <= near)
    np.copyto(t_near, np.float32(np.inf), where=miss)
    return t_near


def _box_corners(centre: Array, half: Array, yaw: float) -> Array:
    c, s = math.cos(yaw), math.sin(yaw)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    local = signs * half
    world = np.stack(
        [c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]], axis=1
    )
    out: Array = world + centre
    return out


def _dot3(a: F32, b: F32) -> F32:
    """Return the per-column dot product of (3, n) arrays, summed in a fixed order."""
    out: F32 = a[0] * b[0]
    out += a[1] * b[1]
    out += a[2] * b[2]
    return out


def _argmax3(a: F32, b: F32, c: F32, smallest: bool = False) -> I64:
    """Return per point which of three (n,) arrays is largest (or smallest): 0, 1 or 2."""
    if smallest:
        a, b, c = -a, -b, -c
    axis = (b > a).astype(np.int64)
    best = np.maximum(a, b)
    axis[c > best] = 2
    return axis


def _select3(axis: npt.NDArray[np.integer], a: F32, b: F32, c: F32) -> F32:
    """Return a, b or c per point as `axis` says (arrays broadcast)."""
    out: F32 = np.where(axis == 0, a, np.where(axis == 1, b, c))
    return out


def _face_uv(axis: npt.NDArray[np.integer], p: F32) -> tuple[F32, F32]:
    """Return surface coordinates on a face normal to `axis`: the other two coordinates."""
    u: F32 = np.where(axis == 0, p[1], p[0])
    v: F32 = np.where(axis == 2, p[1], p[2])
    return u, v


@dataclass(frozen=True)
class _SortedSurfaces:
    """Hit rays sorted by primitive: flat indices, depth, directions, points, surfaces."""

    order: I64
    t: F32
    d: F32
    p: F32
    normal: F32
    u: F32
    v: F32
    mat: I64


class _Geometry:
    """One primitive's intersection and surface model."""

    corners: Array | None = None
    """(8, 3) world bounding-box corners; None: test every ray."""

    def intersect(self, d: F32, inv: F32, o: Array, near: float) -> F32:  # pragma: no cover
        """Return the z-depth of the first hit of rays o + t d (3, h, w); inf where none."""
        raise NotImplementedError

    def surface(self, p: F32) -> Surface:  # pragma: no cover
        """Return normal (3, n), u (n,), v (n,) in metres and material (n,) at points (3, n)."""
        raise NotImplementedError


class _RoomGeometry(_Geometry):
    def __init__(self, size: Array, materials: tuple[int, ...]) -> None:
        self.size = size
        self.materials = np.array(materials, dtype=np.int64)
        # Inward normals of the faces x=0, x=Lx, y=0, y=Ly, floor, ceiling.
        self.normals = np.array(
            [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float32
        ).T.copy()

    def intersect(self, d: F32, inv: F32, o: Array, near: float) -> F32:
        return self.exit(inv, o)[0]

    def exit(self, inv: F32, o: Array) -> tuple[F32, npt.NDArray[np.int8]]:
        """Return where rays from inside leave the room: depth and the axis of the wall."""
        # Along each axis the ray meets the wall ahead of it; the nearest of the three wins.
        t = np.maximum(inv[0] * np.float32(self.size[0] - o[0]), inv[0] * np.float32(-o[0]))
        axis = np.zeros(t.shape, dtype=np.int8)
        for a in (1, 2):
            far = inv[a] * np.float32(self.size[a] - o[a])
            np.maximum(far, inv[a] * np.float32(-o[a]), out=far)
            closer = far < t
            np.copyto(t, far, where=closer)
            np.copyto(axis, np.int8(a), where=closer)
        return t, axis

    def surface(self, p: F32) -> Surface:
        # The face is the one the point lies on: the axis with the smallest gap to a wall.
        half = (self.size / 2.0).astype(np.float32)
        gaps = [np.float32(half[a]) - np.abs(p[a] - half[a]) for a in range(3)]
        return self.surface_on(p, _argmax3(gaps[0], gaps[1], gaps[2], smallest=True))

    def surface_on(self, p: F32, axis: npt.NDArray[np.integer]) -> Surface:
        """Return the surface at points (3, n) known to lie on walls normal to `axis` (n,)."""
        half = (self.size / 2.0).astype(np.float32)
        coord = _select3(axis, p[0], p[1], p[2])
        centre = _select3(axis, *(np.full(1, h, np.float32) for h in half))
        face = axis * 2 + (coord > centre)
        normal = self.normals[:, face]
        u, v = _face_uv(axis, p)
        return normal, u, v, self.materials[face]


class _BoxGeometry(_Geometry):
    def __init__(self, box: Box) -> None:
        self.centre = box.centre_m
        self.half = box.half_m
        self.cos, self.sin = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
        quarter = box.yaw_rad / (math.pi / 2)
        self.aligned = abs(quarter - round(quarter)) < 1e-12
        if self.aligned:
            # A quarter turn only swaps the extents: the world-axis slab test applies.
            turns = round(quarter) % 4
            self.cos, self.sin = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[turns]
            world_half = self.half[[1, 0, 2]] if turns % 2 else self.half
            self.lo, self.hi = self.centre - world_half, self.centre + world_half
        self.materials = np.array(box.materials, dtype=np.int64)
        self.offset = (np.float32(box.uv_offset_m[0]), np.float32(box.uv_offset_m[1]))
        self.half32 = self.half.astype(np.float32)[:, None]
        self.corners = _box_corners(self.centre, self.half, box.yaw_rad)

    def intersect(self, d: F32, inv: F32, o: Array, near: float) -> F32:
        if self.aligned:
            return _slab(d, inv, o, self.lo, self.hi, near)
        c, s = np.float32(self.cos), np.float32(self.sin)
        rel = o - self.centre
        local_o = np.array(
            [self.cos * rel[0] + self.sin * rel[1], self.cos * rel[1] - self.sin * rel[0], rel[2]]
        )
        with np.errstate(divide="ignore"):
            local_inv = np.stack([1.0 / (d[0] * c + d[1] * s), 1.0 / (d[1] * c - d[0] * s), inv[2]])
        return _slab(d, local_inv, local_o, -self.half, self.half, near)

    def surface(self, p: F32) -> Surface:
        c, s = np.float32(self.cos), np.float32(self.sin)
        rx = p[0] - np.float32(self.centre[0])
        ry = p[1] - np.float32(self.centre[1])
        local = np.stack([rx * c + ry * s, ry * c - rx * s, p[2] - np.float32(self.centre[2])])
        ratio = np.abs(local) / self.half32
        axis = _argmax3(ratio[0], ratio[1], ratio[2])
        positive = _select3(axis, local[0], local[1], local[2]) > 0
        sign = np.where(positive, np.float32(1.0), np.float32(-1.0))
        nx = np.where(axis == 0, sign, np.float32(0.0))
        ny = np.where(axis == 1, sign, np.float32(0.0))
        nz = np.where(axis == 2, sign, np.float32(0.0))
        normal = np.stack([nx * c - ny * s, nx * s + ny * c, nz])
        u, v = _face_uv(axis, local)
        return normal, u + self.offset[0], v + self.offset[1], self.materials[axis * 2 + positive]


class _CylinderGeometry(_Geometry):
    def __init__(self, cyl: Cylinder) -> None:
        self.cx, self.cy = float(cyl.centre_xy_m[0]), float(cyl.centre_xy_m[1])
        self.z0, self.z1, self.r = cyl.z0_m, cyl.z1_m, cyl.radius_m
        self.materials = cyl.materials
        self.offset = (np.float32(cyl.uv_offset_m[0]), np.float32(cyl.uv_offset_m[1]))
        centre = np.array([self.cx, self.cy, (self.z0 + self.z1) / 2])
        half = np.array([self.r, self.r, (self.z1 - self.z0) / 2])
        self.corners = _box_corners(centre, half, 0.0)

    def intersect(self, d: F32, inv: F32, o: Array, near: float) -> F32:
        ox, oy, oz = np.float32(o[0] - self.cx), np.float32(o[1] - self.cy), float(o[2])
        r2 = np.float32(self.r * self.r)
        a = d[0] * d[0] + d[1] * d[1]
        b = d[0] * ox + d[1] * oy
        disc = b * b - a * (ox * ox + oy * oy - r2)
        hit_side = disc >= 0
        np.sqrt(np.maximum(disc, 0.0, out=disc), out=disc)
        t = (-b - disc) / a
        z = t * d[2] + np.float32(oz)
        hit_side &= (t > near) & (z >= self.z0) & (z <= self.z1)
        t[~hit_side] = np.inf
        if oz > self.z1 or oz < self.z0:
            cap_z = self.z1 if oz > self.z1 else self.z0
            t_cap = inv[2] * np.float32(cap_z - oz)
            px = t_cap * d[0] + ox
            py = t_cap * d[1] + oy
            cap = (px * px + py * py <= r2) & (t_cap > near) & (t_cap < t)
            t[cap] = t_cap[cap]
        return t

    def surface(self, p: F32) -> Surface:
        rx = p[0] - np.float32(self.cx)
        ry = p[1] - np.float32(self.cy)
        radius = np.maximum(np.sqrt(rx * rx + ry * ry), np.float32(1e-9))
        side_err = np.abs(radius - np.float32(self.r))
        to_top = np.abs(p[2] - np.float32(self.z1))
        to_bottom = np.abs(p[2] - np.float32(self.z0))
        top = to_top < np.minimum(side_err, to_bottom)
        bottom = (to_bottom < side_err) & ~top
        cap = top | bottom
        zero = np.float32(0.0)
        cap_n = top.astype(np.float32) - bottom.astype(np.float32)
        normal = np.stack(
            [np.where(cap, zero, rx / radius), np.where(cap, zero, ry / radius), cap_n]
        )
        # Around the side: the "diamond angle" in [0, 4), a monotonic stand-in for the polar
        # angle that needs no transcendental function; times pi/2 it is close to radians.
        t = rx / np.maximum(np.abs(rx) + np.abs(ry), np.float32(1e-12))
        angle = np.where(ry >= 0, 1.0 - t, 3.0 + t)
        u = np.where(cap, p[0], angle * np.float32(self.r * math.pi / 2)) + self.offset[0]
        v = np.where(cap, p[1], p[2]) + self.offset[1]
        side_mat, bottom_mat, top_mat = self.materials
        mat = np.where(top, top_mat, np.where(bottom, bottom_mat, side_mat)).astype(np.int64)
        return normal, u.astype(np.float32), v, mat


class _SphereGeometry(_Geometry):
    def __init__(self, sphere: Sphere) -> None:
        self.centre = sphere.centre_m
        self.r = sphere.radius_m
        self.material = sphere.material
        self.offset = (np.float32(sphere.uv_offset_m[0]), np.float32(sphere.uv_offset_m[1]))
        self.corners = _box_corners(self.centre, np.full(3, self.r), 0.0)

    def intersect(self, d: F32, inv: F32, o: Array, near: float) -> F32:
        ox, oy, oz = (np.float32(v) for v in (o - self.centre))
        b = d[0] * ox + d[1] * oy + d[2] * oz
        a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        disc = b * b - a * (ox * ox + oy * oy + oz * oz - np.float32(self.r * self.r))
        hit = disc >= 0
        np.sqrt(np.maximum(disc, 0.0, out=disc), out=disc)
        t = (-b - disc) / a
        hit &= t > near
        t[~hit] = np.inf
        return t

    def surface(self, p: F32) -> Surface:
        centre = self.centre.astype(np.float32)[:, None]
        normal = (p - centre) / np.float32(self.r)
        # Cube mapping: project onto the plane across the dominant normal axis.
        mag = np.abs(normal)
        u, v = _face_uv(_argmax3(mag[0], mag[1], mag[2]), p)
        u += self.offset[0]
        v += self.offset[1]
        return normal, u, v, np.full(u.shape, self.material, dtype=np.int64)


class Renderer:
    """Render linear radiance and z-depth of a scene from any pose and ray grid."""

    def __init__(self, scene: Scene, near_m: float) -> None:
        self.scene = scene
        self.near_m = near_m
        self.atlas = TextureAtlas(scene.materials)
        self._room = _RoomGeometry(scene.room.size_m, scene.room.materials)
        geoms: list[_Geometry] = [self._room]
        for prim in scene.primitives:
            if isinstance(prim, Box):
                geoms.append(_BoxGeometry(prim))
            elif isinstance(prim, Cylinder):
                geoms.append(_CylinderGeometry(prim))
            else:
                geoms.append(_SphereGeometry(prim))
        if len(geoms) > np.iinfo(np.int16).max:
            raise ValueError(f"too many primitives ({len(geoms)}) for int16 ids")
        self.geoms = geoms
        corners = [g.corners for g in geoms[1:] if g.corners is not None]
        self._corners = np.stack(corners) if corners else np.zeros((0, 8, 3))
        self._lights = [
            (light.position_m.astype(np.float32)[:, None], np.float32(light.weight))
            for light in scene.lights
        ]
        self._specular = np.array([m.specular for m in scene.materials], dtype=np.float32)
        levels = np.arange(_TONE_LEVELS, dtype=np.float64) / (_TONE_LEVELS - 1)
        self._tone = (np.power(levels, 1.0 / _SRGB_GAMMA) * 255.0).astype(np.float32)

    def _rects(self, rotation: Array, origin: Array, grid: RayGrid) -> list[Rect | None]:
        """Return each primitive's ray rectangle (row0, row1, col0, col1); None when unseen."""
        if not len(self._corners):
            return []
        full: Rect = (0, grid.height, 0, grid.width)
        cam = (self._corners - origin) @ rotation  # (P, 8, 3) in the camera frame
        z = cam[..., 2]
        front = z > self.near_m
        with np.errstate(divide="ignore", invalid="ignore"):
            x = cam[..., 0] / z
            y = cam[..., 1] / z
        c0 = np.ceil((x.min(axis=1) - grid.x0) / grid.dx) - _RECT_PAD
        c1 = np.floor((x.max(axis=1) - grid.x0) / grid.dx) + 1 + _RECT_PAD
        r0 = np.ceil((y.min(axis=1) - grid.y0) / grid.dy) - _RECT_PAD
        r1 = np.floor((y.max(axis=1) - grid.y0) / grid.dy) + 1 + _RECT_PAD
        rects: list[Rect | None] = []
        for k in range(len(cam)):
            if not front[k].any():
                rects.append(None)
            elif not front[k].all():
                rects.append(full)  # straddles the camera plane: test everything
            else:
                rect = (
                    int(max(0, r0[k])),
                    int(min(grid.height, r1[k])),
                    int(max(0, c0[k])),
                    int(min(grid.width, c1[k])),
                )
                rects.append(rect if rect[1] > rect[0] and rect[3] > rect[2] else None)
        return rects

    def cast(self, grid: RayGrid, world_T_cam: Array) -> Hits:
        """Return the nearest hit along every ray of `grid` from the camera pose (4, 4)."""
        rotation = np.asarray(world_T_cam[:3, :3], dtype=np.float64)
        origin = np.asarray(world_T_cam[:3, 3], dtype=np.float64)
        xs, ys = grid.xs(), grid.ys()
        rot = rotation.astype(np.float32)
        dirs = np.empty((3, grid.height, grid.width), dtype=np.float32)
        for a in range(3):
            np.add((rot[a, 1] * ys + rot[a, 2])[:, None], (rot[a, 0] * xs)[None, :], out=dirs[a])
        with np.errstate(divide="ignore"):
            inv = 1.0 / dirs
        depth, room_axis = self._room.exit(inv, origin)
        prim = np.zeros(depth.shape, dtype=np.int16)
        with np.errstate(invalid="ignore"):
            for k, rect in enumerate(self._rects(rotation, origin, grid)):
                if rect is None:
                    continue
                r0, r1, c0, c1 = rect
                t = self.geoms[k + 1].intersect(
                    dirs[:, r0:r1, c0:c1], inv[:, r0:r1, c0:c1], origin, self.near_m
                )
                current = depth[r0:r1, c0:c1]
                closer = t < current
                np.copyto(current, t, where=closer)
                np.copyto(prim[r0:r1, c0:c1], np.int16(k + 1), where=closer)
        prim[~np.isfinite(depth)] = -1
        return Hits(
            depth_m=depth, prim=prim, dirs=dirs, origin_m=origin, grid=grid, room_axis=room_axis
        )

    def _surfaces(self, hits: Hits) -> _SortedSurfaces:
        """Return the hit rays sorted by primitive with their surface points and materials."""
        ids = hits.prim.reshape(-1)
        order = np.argsort(ids, kind="stable")  # a radix sort for int16 ids
        counts = np.bincount(ids.astype(np.int64) + 1, minlength=len(self.geoms) + 1)
        order = order[counts[0] :]  # drop the rays that hit nothing
        t = hits.depth_m.reshape(-1).take(order)
        d = hits.dirs.reshape(3, -1).take(order, axis=1)
        p = d * t
        p += hits.origin_m.astype(np.float32)[:, None]
        n = p.shape[1]
        normal = np.empty((3, n), dtype=np.float32)
        u = np.empty(n, dtype=np.float32)
        v = np.empty(n, dtype=np.float32)
        mat = np.empty(n, dtype=np.int64)
        start = 0
        for k, count in enumerate(counts[1:].tolist()):
            if count == 0:
                continue
            end = start + count
            if k == 0:  # the room: the cast already knows which wall each ray met
                axis = hits.room_axis.reshape(-1).take(order[:count])
                nk, uk, vk, mk = self._room.surface_on(p[:, :count], axis)
            else:
                nk, uk, vk, mk = self.geoms[k].surface(p[:, start:end])
            normal[:, start:end] = nk
            u[start:end] = uk
            v[start:end] = vk
            mat[start:end] = mk
            start = end
        return _SortedSurfaces(order, t, d, p, normal, u, v, mat)

    def incidence(self, hits: Hits) -> tuple[I64, I64, F32, F32]:
        """Return the hit rays' flat indices (n,), their material (n,), the cosine (n,) of the
        angle between each ray and the surface normal, and the range (n,) along the ray in
        metres (for the ToF's return signal)."""
        surf = self._surfaces(hits)
        length = np.sqrt(_dot3(surf.d, surf.d))
        cos = np.abs(_dot3(surf.d, surf.normal))
        cos /= length
        length *= surf.t
        return surf.order, surf.mat, cos, length

    def _shade_sorted(self, hits: Hits) -> tuple[I64, F32]:
        """Return the hit rays' flat indices (n,), sorted by primitive, and radiance (n, 3)."""
        surf = self._surfaces(hits)
        t, d, p, normal, mat = surf.t, surf.d, surf.p, surf.normal, surf.mat
        n = len(t)
        d_norm2 = _dot3(d, d)
        facing = np.abs(_dot3(d, normal))
        np.maximum(facing, np.sqrt(d_norm2) * np.float32(_MIN_COS), out=facing)
        pixel = np.float32(0.5 * (hits.grid.dx + hits.grid.dy))
        footprint = t * pixel
        footprint *= d_norm2
        footprint /= facing
        albedo = self.atlas.sample(mat, surf.u, surf.v, footprint)

        scene = self.scene
        direct = np.zeros(n, dtype=np.float32)
        ref2 = np.float32(scene.light_ref_m**2)
        specular = self._specular.take(mat)
        glossy = np.flatnonzero(specular > 0)
        highlight = np.zeros(len(glossy), dtype=np.float32)
        view = (-d[:, glossy] / np.sqrt(d_norm2[glossy])).astype(np.float32, copy=False)
        for position, weight in self._lights:
            to_light = position - p
            dist2 = _dot3(to_light, to_light)
            inv_dist = np.float32(1.0) / np.sqrt(dist2)
            cos = _dot3(to_light, normal)
            np.maximum(cos, 0.0, out=cos)
            cos *= inv_dist
            falloff = np.float32(weight) * ref2 / (dist2 + np.float32(_LIGHT_SOFT_M2))
            cos *= falloff
            direct += cos
            if len(glossy):
                # Blinn-Phong: the half vector of light and view; the lobe by repeated squaring
                # (exact arithmetic only, like the rest of a frame).
                half = (to_light[:, glossy] * inv_dist[glossy] + view).astype(
                    np.float32, copy=False
                )
                half /= np.sqrt(_dot3(half, half))
                lobe = np.maximum(_dot3(half, normal[:, glossy]), np.float32(0.0))
                for _ in range(_SPECULAR_SQUARINGS):
                    lobe *= lobe
                lobe *= falloff[glossy]
                highlight += lobe
        ambient = np.float32(scene.ambient)
        direct *= np.float32(1.0) - ambient
        direct += ambient
        albedo *= direct[:, None]
        if len(glossy):
            highlight *= (np.float32(1.0) - ambient) * specular.take(glossy)
            albedo[glossy] += highlight[:, None]
        return surf.order, albedo

    def shade(self, hits: Hits) -> F32:
        """Return (H, W, 3) float32 linear radiance of the hits (0 where nothing was hit)."""
        height, width = hits.depth_m.shape
        order, radiance = self._shade_sorted(hits)
        out = np.zeros((height * width, 3), dtype=np.float32)
        out[order] = radiance
        return out.reshape(height, width, 3)

    def to_srgb(
        self,
        radiance: F32,
        unit_noise: F32 | None = None,
        read_noise: float = 0.0,
        shot_noise: float = 0.0,
    ) -> npt.NDArray[np.uint8]:
        """Return the uint8 sRGB image of linear radiance (H, W, 3), exposure applied.

        `unit_noise` is standard normal noise, (3 * H * W,) or longer; it is scaled per pixel to
        the sensor's noise at that pixel's level, sqrt(read_noise^2 + shot_noise * level), in
        units of full scale, and added before rounding.
        """
        levels = radiance * np.float32(_TONE_LEVELS - 1)
        np.clip(levels, 0.0, _TONE_LEVELS - 1, out=levels)
        srgb = self._tone.take(levels.astype(np.int32))
        if unit_noise is not None:
            # Noise variance in 0..255 units: read^2 + shot * level, level in [0, 1].
            var = srgb * np.float32(shot_noise * 255.0)
            var += np.float32((read_noise * 255.0) ** 2)
            std = np.sqrt(var)
            std *= unit_noise[: srgb.size].reshape(srgb.shape)
            srgb += std
        srgb += 0.5
        np.clip(srgb, 0.0, 255.0, out=srgb)
        return srgb.astype(np.uint8)

    def image(self, hits: Hits, exposure: float, noise: F32 | None = None) -> npt.NDArray[np.uint8]:
        """Return the (H, W, 3) uint8 sRGB image of the hits.

        `noise` is sensor noise in 0..255 units, (3 * H * W,) or longer, added before rounding.
        """
        radiance = self.shade(hits)
        radiance *= np.float32(exposure)
        unit = None if noise is None else noise / np.float32(255.0)
        return self.to_srgb(radiance, unit, read_noise=1.0)
