"""Procedural indoor rooms: a box room with furniture, clutter, wall decor, materials and lights.

World frame `world`: x and y horizontal along the room's walls, z up (REP 103), origin at a floor
corner, metres; the room spans [0, Lx] x [0, Ly] x [0, H]. Furniture is made of boxes (rotated
about the vertical axis), vertical cylinders and spheres. Thin parts (table and chair legs, a
lamp's pole, shelf boards) and clutter make zones that straddle several surfaces, as real rooms do.
Nothing is placed within `SceneConfig.keep_out_m` of the camera path, so the camera never enters
an object. Floor-to-ceiling partitions in corners and along walls make L-shaped rooms and alcoves;
half the free-standing pieces stand just in front of a wall; some materials are dark or glossy.

Each part of a room (partitions, room materials, furniture, wall decor, lights, material finish)
draws from its own random stream, so switching one feature off leaves the others as they were.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from selftof.sim.config import SceneConfig
from selftof.sim.textures import Material, make_material

__all__ = ["Box", "Cylinder", "Light", "Primitive", "Room", "Scene", "Sphere", "furnish"]

Vec = npt.NDArray[np.float64]

# Tile sizes in texels: big surfaces get big tiles so the repetition period is several metres.
_ROOM_TILE = 512
_OBJECT_TILE = 256
# Placement: tries per object before giving up on it, and the gap kept between objects.
_PLACE_TRIES = 80
# Small things on tables and cabinets: how many (low, high exclusive), half sizes (m), and the
# highest cabinet that gets them.
_ITEMS_PER_SURFACE = (1, 5)
_ITEM_HALF_M = (0.03, 0.12)
_ITEMS_MAX_HEIGHT_M = 1.3
_GAP_M = 0.05
# Rec. 709 luminance weights, for a material's brightness.
_LUMA = np.array([0.2126, 0.7152, 0.0722])
# Reflectance limits: nothing returns all or none of the light.
_IR_LIMITS = (0.02, 0.95)
# Free-standing pieces placed in front of a wall leave this gap to it (m).
_NEAR_WALL_GAP_M = (0.03, 0.4)
# Partitions: footprint half-sizes of corner blocks and of blocks along a wall (m).
_CORNER_HALF_M = (0.25, 0.9)
_PIER_HALF_M = ((0.25, 0.8), (0.1, 0.35))
# Random streams of a room's parts, drawn from the world stream in this order.
_STREAMS = ("partitions", "room", "furniture", "decor", "lights", "finish")
# Texture start offsets (m): more than any object's half size.
_UV_OFFSET_M = (2.0, 12.0)
# Rounding slack for footprints flush with a wall.
_EPS_M = 1e-9
# Lighting: lights hang this far under the ceiling; irradiance is 1 at this distance.
_LIGHT_DROP_M = 0.3
_LIGHT_REF_M = 2.0


@dataclass(frozen=True)
class Box:
    """A box rotated by `yaw_rad` about the vertical axis through its centre."""

    centre_m: Vec
    """(3,) world."""
    half_m: Vec
    """(3,) half extents along the box's own axes."""
    yaw_rad: float
    materials: tuple[int, int, int, int, int, int]
    """Material of the faces -x, +x, -y, +y, -z (bottom), +z (top), in the box's axes."""
    uv_offset_m: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder with flat caps."""

    centre_xy_m: Vec
    """(2,) world."""
    z0_m: float
    z1_m: float
    radius_m: float
    materials: tuple[int, int, int]
    """Material of the side, the bottom cap and the top cap."""
    uv_offset_m: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Sphere:
    """A sphere."""

    centre_m: Vec
    radius_m: float
    material: int
    uv_offset_m: tuple[float, float] = (0.0, 0.0)


Primitive = Box | Cylinder | Sphere


@dataclass(frozen=True)
class Room:
    """The room's inside: [0, Lx] x [0, Ly] x [0, H]."""

    size_m: Vec
    """(3,) Lx, Ly, H."""
    materials: tuple[int, int, int, int, int, int] = (0, 0, 0, 0, 0, 0)
    """Walls x=0, x=Lx, y=0, y=Ly, then the floor and the ceiling."""


@dataclass(frozen=True)
class Light:
    """A point light; `weight` is its share of the direct light."""

    position_m: Vec
    weight: float


@dataclass(frozen=True)
class Scene:
    """Everything the renderer needs."""

    room: Room
    primitives: tuple[Primitive, ...]
    materials: tuple[Material, ...]
    lights: tuple[Light, ...]
    ambient: float
    light_ref_m: float = _LIGHT_REF_M
    """Distance at which a light gives unit irradiance (fixes the exposure)."""


@dataclass
class _Builder:
    """Collects materials and primitives while a room is furnished."""

    cfg: SceneConfig
    rng: np.random.Generator
    room_size: Vec
    path_xy: Vec
    finish_rng: np.random.Generator
    """Draws every material's finish (dark, glossy), the same number of draws per material."""
    materials: list[Material] = field(default_factory=list)
    primitives: list[Primitive] = field(default_factory=list)
    footprints: list[tuple[Vec, Vec]] = field(default_factory=list)
    """Axis-aligned bounds (lo, hi) of every placed footprint."""

    def material(self, kinds: tuple[str, ...], room: bool = False) -> int:
        """Add a material of a kind drawn from `kinds` (or plain paint) and return its index.

        `room` materials (walls, floor, ceiling) get big tiles: their period is several metres.
        Some materials come out glossy, some objects' dark (`SceneConfig`).
        """
        share = self.cfg.plain_wall_fraction if room else self.cfg.plain_fraction
        tile = _ROOM_TILE if room else _OBJECT_TILE
        plain = self.rng.uniform() < share
        kind = "plain" if plain else str(self.rng.choice(kinds))
        texel = self.rng.uniform(*self.cfg.texel_m)
        material = make_material(kind, self.rng, tile, texel)
        luma = float(material.tile.reshape(-1, 3).mean(axis=0) @ _LUMA)
        ir = self.cfg.ir_reflectance[0] + self.cfg.ir_reflectance[1] * luma
        dark, scale, glossy, specular = self.finish_rng.uniform(size=4)
        factor = 1.0
        if dark < self.cfg.dark_fraction and not room:
            low, high = self.cfg.dark_scale
            factor = float(low + (high - low) * scale)
        material = dataclasses.replace(
            material,
            tile=material.tile * np.float32(factor) if factor != 1.0 else material.tile,
            ir_reflectance=float(np.clip(ir * factor, *_IR_LIMITS)),
        )
        if glossy < self.cfg.glossy_fraction:
            low, high = self.cfg.specular
            material = dataclasses.replace(material, specular=float(low + (high - low) * specular))
        self.materials.append(material)
        return len(self.materials) - 1

    def offset(self) -> tuple[float, float]:
        """Draw where a surface starts in its texture; positive past any local coordinate, so
        texture coordinates stay positive (the sampler's wrap assumes it)."""
        low, high = _UV_OFFSET_M
        return (float(self.rng.uniform(low, high)), float(self.rng.uniform(low, high)))

    def fits(self, centre_xy: Vec, half_xy: Vec, yaw: float) -> bool:
        """Return whether a footprint is inside the room, off the path and clear of the rest."""
        ext = _extent(half_xy, yaw)
        lo, hi = centre_xy - ext, centre_xy + ext
        if np.any(lo < -_EPS_M) or np.any(hi > self.room_size[:2] + _EPS_M):
            return False
        if len(self.path_xy):
            c, s = math.cos(yaw), math.sin(yaw)
            rel = self.path_xy - centre_xy
            local = np.stack(
                [c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1
            )
            outside = np.maximum(np.abs(local) - half_xy, 0.0)
            if np.min(np.hypot(outside[:, 0], outside[:, 1])) < self.cfg.keep_out_m:
                return False
        for other_lo, other_hi in self.footprints:
            if np.all(lo < other_hi + _GAP_M) and np.all(hi > other_lo - _GAP_M):
                return False
        return True

    def claim(self, centre_xy: Vec, half_xy: Vec, yaw: float) -> None:
        ext = _extent(half_xy, yaw)
        self.footprints.append((centre_xy - ext, centre_xy + ext))

    def place_free(self, half_xy: Vec) -> tuple[Vec, float] | None:
        """Find a spot on the floor with a random heading: anywhere, or (a share
        `near_wall_fraction` of pieces) just in front of a wall."""
        near_wall = self.rng.uniform() < self.cfg.near_wall_fraction
        for _ in range(_PLACE_TRIES):
            yaw = float(self.rng.uniform(-math.pi, math.pi))
            reach = float(np.max(_extent(half_xy, yaw)))
            centre = self.rng.uniform(reach, self.room_size[:2] - reach)
            wall, gap = int(self.rng.integers(4)), self.rng.uniform(*_NEAR_WALL_GAP_M)
            if near_wall:
                # Push the spot against one wall, leaving a gap the far wall shows through.
                axis, high = wall // 2, wall % 2
                ext = _extent(half_xy, yaw)[axis]
                centre[axis] = self.room_size[axis] - ext - gap if high else ext + gap
            if self.fits(centre, half_xy, yaw):
                self.claim(centre, half_xy, yaw)
                return centre, yaw
        return None

    def place_wall(self, half_xy: Vec) -> tuple[Vec, float] | None:
        """Find a spot with the back against a wall; local +y faces into the room."""
        for _ in range(_PLACE_TRIES):
            wall = int(self.rng.integers(4))
            lx, ly = self.room_size[0], self.room_size[1]
            along = lx if wall in (2, 3) else ly
            if along < 2 * half_xy[0] + 0.1:
                continue
            t = self.rng.uniform(half_xy[0], along - half_xy[0])
            # Headings are exact multiples of 90 degrees so the renderer's axis-aligned path
            # applies; the footprint's (x, y) then swap for walls along y.
            if wall == 0:
                centre, yaw = np.array([half_xy[1], t]), -math.pi / 2
            elif wall == 1:
                centre, yaw = np.array([lx - half_xy[1], t]), math.pi / 2
            elif wall == 2:
                centre, yaw = np.array([t, half_xy[1]]), 0.0
            else:
                centre, yaw = np.array([t, ly - half_xy[1]]), math.pi
            if self.fits(centre, half_xy, yaw):
                self.claim(centre, half_xy, yaw)
                return centre, yaw
        return None

    def box(
        self,
        centre_xy: Vec,
        yaw: float,
        local_xy: tuple[float, float],
        z0: float,
        half: tuple[float, float, float],
        mats: int | tuple[int, int, int, int, int, int],
    ) -> None:
        """Add a box whose centre sits at `local_xy` in the object's frame, bottom at z0."""
        c, s = math.cos(yaw), math.sin(yaw)
        x = centre_xy[0] + c * local_xy[0] - s * local_xy[1]
        y = centre_xy[1] + s * local_xy[0] + c * local_xy[1]
        faces = (mats,) * 6 if isinstance(mats, int) else mats
        self.primitives.append(
            Box(
                centre_m=np.array([x, y, z0 + half[2]]),
                half_m=np.array(half, dtype=np.float64),
                yaw_rad=_canonical_yaw(yaw),
                materials=faces,
                uv_offset_m=self.offset(),
            )
        )


def _extent(half_xy: Vec, yaw: float) -> Vec:
    """Return the half extents along x and y of a rectangle turned by `yaw`."""
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    return np.array([c * half_xy[0] + s * half_xy[1], s * half_xy[0] + c * half_xy[1]])


def _canonical_yaw(yaw: float) -> float:
    """Return yaw folded so that exact multiples of 90 degrees stay exact (cos/sin of 0 or pi/2)."""
    quarter = yaw / (math.pi / 2)
    if abs(quarter - round(quarter)) < 1e-12:
        return (round(quarter) % 4) * (math.pi / 2)
    return yaw


# -- furniture ---------------------------------------------------------------------------------


def _items(b: _Builder, centre_xy: Vec, yaw: float, half_xy: tuple[float, float], z: float) -> None:
    """Put 1-4 small things (boxes, jars, balls) on a surface of half size `half_xy` at height z.

    They sit inside the surface (local frame of the piece), may overlap one another, and are
    what makes real tables, cabinets and shelves cluttered.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    for _ in range(int(b.rng.integers(*_ITEMS_PER_SURFACE))):
        size = b.rng.uniform(*_ITEM_HALF_M)
        local = (
            b.rng.uniform(-1.0, 1.0) * max(half_xy[0] - size, 0.0),
            b.rng.uniform(-1.0, 1.0) * max(half_xy[1] - size, 0.0),
        )
        xy = centre_xy + np.array([c * local[0] - s * local[1], s * local[0] + c * local[1]])
        mat = b.material(("noise", "stripes", "poster", "plain"))
        kind = b.rng.uniform()
        height = size * b.rng.uniform(0.8, 3.0)
        if kind < 0.45:
            item_yaw = yaw + b.rng.uniform(-math.pi / 4, math.pi / 4)
            b.box(xy, item_yaw, (0.0, 0.0), z, (size, size * b.rng.uniform(0.5, 1.0), height), mat)
        elif kind < 0.8:
            b.primitives.append(Cylinder(xy, z, z + 2 * height, size, (mat, mat, mat), b.offset()))
        else:
            b.primitives.append(Sphere(np.array([xy[0], xy[1], z + size]), size, mat, b.offset()))


def _cabinet(b: _Builder) -> None:
    w, d = b.rng.uniform(0.3, 1.0), b.rng.uniform(0.18, 0.35)
    h = b.rng.uniform(0.5, 2.1)
    spot = b.place_wall(np.array([w, d]))
    if spot is None:
        return
    body = b.material(("wood", "noise", "fabric"))
    front = b.material(("tiles", "wood", "stripes"))
    # The front (+y, facing the room) carries drawer-like tiles.
    b.box(spot[0], spot[1], (0.0, 0.0), 0.0, (w, d, h / 2), (body, body, body, front, body, body))
    if h < _ITEMS_MAX_HEIGHT_M:
        _items(b, spot[0], spot[1], (w, d), h)


def _sofa(b: _Builder) -> None:
    w, d = b.rng.uniform(0.7, 1.1), b.rng.uniform(0.4, 0.5)
    spot = b.place_wall(np.array([w, d]))
    if spot is None:
        return
    cloth = b.material(("fabric", "noise", "stripes"))
    seat_h = b.rng.uniform(0.38, 0.5)
    back_t = b.rng.uniform(0.08, 0.14)
    b.box(spot[0], spot[1], (0.0, back_t), 0.0, (w, d - back_t, seat_h / 2), cloth)
    b.box(spot[0], spot[1], (0.0, back_t - d), 0.0, (w, back_t, b.rng.uniform(0.4, 0.5)), cloth)


def _shelf(b: _Builder) -> None:
    w, d = b.rng.uniform(0.35, 0.7), b.rng.uniform(0.14, 0.2)
    h = b.rng.uniform(1.2, 2.0)
    spot = b.place_wall(np.array([w, d]))
    if spot is None:
        return
    wood = b.material(("wood", "noise"))
    board = 0.012
    for side in (-1.0, 1.0):
        b.box(spot[0], spot[1], (side * (w - board), 0.0), 0.0, (board, d, h / 2), wood)
    n_boards = int(b.rng.integers(3, 6))
    gap = h / n_boards
    for k in range(n_boards):
        z = k * gap
        b.box(spot[0], spot[1], (0.0, 0.0), z, (w - 2 * board, d, board), wood)
        # Books: blocks of spines (stripes) of random height and depth on each board.
        x = -w + 2 * board
        while x < w - 0.1:
            width = min(b.rng.uniform(0.1, 0.4), w - 2 * board - x)
            if b.rng.uniform() < 0.75:
                book_h = min(b.rng.uniform(0.15, 0.3), gap - 0.03)
                depth = b.rng.uniform(0.6, 0.95) * d
                spines = b.material(("stripes", "poster", "noise"))
                b.box(
                    spot[0],
                    spot[1],
                    (x + width / 2, d - depth),
                    z + 2 * board,
                    (width / 2, depth, book_h / 2),
                    spines,
                )
            x += width + 0.01


def _table(b: _Builder) -> None:
    w, d = b.rng.uniform(0.35, 0.9), b.rng.uniform(0.3, 0.5)
    spot = b.place_free(np.array([w, d]))
    if spot is None:
        return
    wood = b.material(("wood", "noise", "plain"))
    h, top = b.rng.uniform(0.7, 0.78), b.rng.uniform(0.015, 0.025)
    leg = b.rng.uniform(0.018, 0.035)
    b.box(spot[0], spot[1], (0.0, 0.0), h - 2 * top, (w, d, top), wood)
    inset = leg + 0.04
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            b.box(
                spot[0],
                spot[1],
                (sx * (w - inset), sy * (d - inset)),
                0.0,
                (leg, leg, (h - 2 * top) / 2),
                wood,
            )
    _items(b, spot[0], spot[1], (w, d), h)


def _chair(b: _Builder) -> None:
    half = b.rng.uniform(0.2, 0.25)
    spot = b.place_free(np.array([half, half]))
    if spot is None:
        return
    mat = b.material(("wood", "fabric", "plain"))
    seat_z, t, leg = b.rng.uniform(0.42, 0.48), 0.02, b.rng.uniform(0.012, 0.02)
    b.box(spot[0], spot[1], (0.0, 0.0), seat_z, (half, half, t), mat)
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            b.box(
                spot[0],
                spot[1],
                (sx * (half - leg), sy * (half - leg)),
                0.0,
                (leg, leg, seat_z / 2),
                mat,
            )
    b.box(
        spot[0],
        spot[1],
        (0.0, -half + t),
        seat_z + 2 * t,
        (half, t, b.rng.uniform(0.18, 0.25)),
        mat,
    )


def _crates(b: _Builder) -> None:
    half = b.rng.uniform(0.12, 0.35, size=2)
    # Upper crates turn on the lower ones: claim the circle any of them can sweep.
    spot = b.place_free(np.full(2, float(np.hypot(*half))))
    if spot is None:
        return
    z = 0.0
    for k in range(int(b.rng.integers(1, 4))):
        shrink = 1.0 - 0.2 * k
        h = b.rng.uniform(0.1, 0.3)
        mat = b.material(("noise", "stripes", "poster", "wood"))
        b.box(
            spot[0],
            spot[1] + b.rng.uniform(-0.3, 0.3) * k,
            (0.0, 0.0),
            z,
            (half[0] * shrink, half[1] * shrink, h),
            mat,
        )
        z += 2 * h


def _lamp(b: _Builder) -> None:
    r = b.rng.uniform(0.14, 0.22)  # the shade, the widest part
    spot = b.place_free(np.array([r, r]))
    if spot is None:
        return
    metal = b.material(("plain", "noise"))
    shade = b.material(("fabric", "plain"))
    height = b.rng.uniform(1.3, 1.7)
    b.primitives.append(Cylinder(spot[0], 0.0, 0.03, 0.14, (metal, metal, metal)))
    b.primitives.append(
        Cylinder(spot[0], 0.03, height, b.rng.uniform(0.008, 0.015), (metal, metal, metal))
    )
    b.primitives.append(
        Cylinder(
            spot[0], height, height + b.rng.uniform(0.2, 0.3), r, (shade, shade, shade), b.offset()
        )
    )


def _bin(b: _Builder) -> None:
    r = b.rng.uniform(0.1, 0.3)
    spot = b.place_free(np.array([r, r]))
    if spot is None:
        return
    mat = b.material(("noise", "stripes", "fabric"))
    b.primitives.append(
        Cylinder(spot[0], 0.0, b.rng.uniform(0.3, 1.0), r, (mat, mat, mat), b.offset())
    )


def _plant(b: _Builder) -> None:
    r = b.rng.uniform(0.12, 0.2)
    spot = b.place_free(np.array([r * 1.6, r * 1.6]))
    if spot is None:
        return
    pot = b.material(("noise", "plain"))
    leaves = b.material(("noise",))
    pot_h = b.rng.uniform(0.25, 0.45)
    b.primitives.append(Cylinder(spot[0], 0.0, pot_h, r, (pot, pot, pot), b.offset()))
    radius = r * b.rng.uniform(1.2, 1.6)
    centre = np.array([spot[0][0], spot[0][1], pot_h + radius * 0.8])
    b.primitives.append(Sphere(centre, radius, leaves, b.offset()))


def _ball(b: _Builder) -> None:
    r = b.rng.uniform(0.1, 0.3)
    spot = b.place_free(np.array([r, r]))
    if spot is None:
        return
    mat = b.material(("poster", "stripes", "noise"))
    b.primitives.append(Sphere(np.array([spot[0][0], spot[0][1], r]), r, mat, b.offset()))


def _clutter(b: _Builder) -> None:
    """Add a pile of small things on the floor (bags, boxes, toys), often against a wall."""
    half = b.rng.uniform(0.15, 0.35, size=2)
    spot = b.place_free(half)
    if spot is None:
        return
    _items(b, spot[0], spot[1], (float(half[0]), float(half[1])), 0.0)


def _pillar(b: _Builder) -> None:
    r = b.rng.uniform(0.12, 0.25)
    spot = b.place_free(np.array([r, r]))
    if spot is None:
        return
    mat = b.material(("plain", "noise", "bricks"))
    b.primitives.append(
        Cylinder(spot[0], 0.0, float(b.room_size[2]), r, (mat, mat, mat), b.offset())
    )


_FURNITURE: tuple[tuple[Callable[[_Builder], None], float], ...] = (
    (_cabinet, 3.0),
    (_sofa, 1.0),
    (_shelf, 1.5),
    (_table, 2.0),
    (_chair, 2.0),
    (_crates, 2.5),
    (_lamp, 1.0),
    (_bin, 1.5),
    (_plant, 1.0),
    (_ball, 1.0),
    (_clutter, 2.0),
    (_pillar, 0.4),
)


def _wall_decor(b: _Builder) -> None:
    """Add a poster, door or window pane flat on a wall (a few cm proud of it)."""
    kind = str(b.rng.choice(["poster", "door", "window"], p=[0.55, 0.25, 0.2]))
    wall = int(b.rng.integers(4))
    lx, ly, height = b.room_size
    along = lx if wall in (2, 3) else ly
    if kind == "door":
        w, h, z0, mat = 0.45, 1.0, 0.0, b.material(("wood", "plain"))
    elif kind == "window":
        w, h = b.rng.uniform(0.4, 0.8), b.rng.uniform(0.4, 0.7)
        z0, mat = b.rng.uniform(0.8, 1.0), b.material(("plain",))
    else:
        w, h = b.rng.uniform(0.2, 0.6), b.rng.uniform(0.2, 0.5)
        z0, mat = b.rng.uniform(1.0, 1.7), b.material(("poster",))
    if along < 2 * w + 0.2 or z0 + 2 * h > height - 0.1:
        return
    t = b.rng.uniform(w + 0.05, along - w - 0.05)
    depth = b.rng.uniform(0.005, 0.03)
    if wall == 0:
        centre, half = np.array([depth, t]), (depth, w, h)
    elif wall == 1:
        centre, half = np.array([lx - depth, t]), (depth, w, h)
    elif wall == 2:
        centre, half = np.array([t, depth]), (w, depth, h)
    else:
        centre, half = np.array([t, ly - depth]), (w, depth, h)
    b.box(centre, 0.0, (0.0, 0.0), z0, half, mat)


def make_room(cfg: SceneConfig, rng: np.random.Generator) -> Vec:
    """Draw the room's size (Lx, Ly, H) in metres."""
    lx, ly = rng.uniform(*cfg.room_size_m, size=2)
    return np.array([lx, ly, rng.uniform(*cfg.room_height_m)])


def _partitions(b: _Builder, rng: np.random.Generator, walls: list[int]) -> None:
    """Add floor-to-ceiling blocks in corners (L-shaped rooms) or along walls (alcoves)."""
    low, high = b.cfg.partitions
    lx, ly, height = (float(v) for v in b.room_size)
    for _ in range(int(rng.integers(low, high + 1))):
        for _ in range(_PLACE_TRIES):
            if rng.uniform() < 0.5:  # a corner block
                half = rng.uniform(*_CORNER_HALF_M, size=2)
                corner = rng.integers(2, size=2)
                centre = np.where(corner == 1, [lx, ly] - half, half)
                faces = (walls[int(corner[0])], walls[2 + int(corner[1])])
            else:  # a pier or a chimney breast along one wall
                along_half = rng.uniform(*_PIER_HALF_M[0])
                depth_half = rng.uniform(*_PIER_HALF_M[1])
                wall = int(rng.integers(4))
                axis = wall // 2  # the wall's normal axis
                half = np.array([depth_half, along_half] if axis == 0 else [along_half, depth_half])
                centre = rng.uniform(half, [lx, ly] - half)
                centre[axis] = b.room_size[axis] - half[axis] if wall % 2 else half[axis]
                faces = (walls[wall], walls[wall])
            if b.fits(centre, half, 0.0):
                b.claim(centre, half, 0.0)
                # Faces: -x, +x, -y, +y take the walls' paint; the cap meets the ceiling.
                mats = (faces[0], faces[0], faces[1], faces[1], walls[0], walls[0])
                b.box(centre, 0.0, (0.0, 0.0), 0.0, (half[0], half[1], height / 2), mats)
                break


def furnish(cfg: SceneConfig, rng: np.random.Generator, room_size: Vec, path_xy: Vec) -> Scene:
    """Build a furnished scene in a room of `room_size`, keeping clear of `path_xy` (N, 2)."""
    streams = dict(
        zip(
            _STREAMS,
            (np.random.default_rng(s) for s in rng.integers(0, 2**63, size=len(_STREAMS))),
            strict=True,
        )
    )
    b = _Builder(
        cfg,
        streams["room"],
        np.asarray(room_size, dtype=np.float64),
        np.asarray(path_xy, dtype=np.float64),
        streams["finish"],
    )
    walls = [b.material(("noise", "stripes", "bricks", "tiles"), room=True) for _ in range(4)]
    floor = b.material(("wood", "tiles", "noise", "fabric"), room=True)
    ceiling = b.material(("noise",), room=True)
    room = Room(b.room_size, (walls[0], walls[1], walls[2], walls[3], floor, ceiling))
    _partitions(b, streams["partitions"], walls)
    b.rng = streams["furniture"]
    builders = [f for f, _ in _FURNITURE]
    weights = np.array([w for _, w in _FURNITURE])
    low, high = cfg.furniture_count
    for _ in range(int(b.rng.integers(low, high + 1))):
        builders[int(b.rng.choice(len(builders), p=weights / weights.sum()))](b)
    b.rng = streams["decor"]
    low, high = cfg.wall_decor_count
    for _ in range(int(b.rng.integers(low, high + 1))):
        _wall_decor(b)
    light_rng = streams["lights"]
    n_lights = int(light_rng.integers(cfg.lights[0], cfg.lights[1] + 1))
    lights = tuple(
        Light(
            np.array(
                [
                    light_rng.uniform(0.2, 0.8) * room_size[0],
                    light_rng.uniform(0.2, 0.8) * room_size[1],
                    room_size[2] - _LIGHT_DROP_M,
                ]
            ),
            1.0 / n_lights,
        )
        for _ in range(n_lights)
    )
    return Scene(
        room=room,
        primitives=tuple(b.primitives),
        materials=tuple(b.materials),
        lights=lights,
        ambient=cfg.ambient,
    )
