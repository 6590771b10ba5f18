"""Procedural surface materials and a mip-mapped texture atlas.

Each material is a periodic (tileable) albedo image in linear RGB: band-limited noise at several
scales, floor tiles, bricks, stripes, wood grain, woven fabric, posters, and nearly uniform paint
(the low-texture patches real rooms have). Surfaces map them in metres, so the texture is fixed to
the surface and brightness constancy holds between views. Sampling is trilinear over a mip
pyramid, so distant surfaces do not alias and flicker from frame to frame.
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
import numpy.typing as npt

__all__ = ["MATERIAL_KINDS", "Material", "MaterialKind", "TextureAtlas", "make_material"]

MaterialKind = Literal["noise", "tiles", "bricks", "stripes", "wood", "fabric", "poster", "plain"]
MATERIAL_KINDS: tuple[str, ...] = get_args(MaterialKind)

FloatImage = npt.NDArray[np.float32]
FloatArray = npt.NDArray[np.float32]

# The finest noise period in texels: finer detail would alias at level 0 already.
_MIN_PERIOD_TEXELS = 3.0
# Pyramid levels stop at this size: coarser levels are a flat colour anyway.
_MIN_LEVEL_SIZE = 4
# Albedo limits: nothing real is perfectly black or white.
_ALBEDO_MIN, _ALBEDO_MAX = 0.03, 0.92
_SRGB_GAMMA = 2.2


@dataclass(frozen=True)
class Material:
    """A tileable albedo image and its scale on the surface."""

    kind: str
    tile: FloatImage
    """(S, S, 3) float32 linear albedo, S a power of two; periodic in both axes."""
    texel_m: float
    """Metres per texel on the surface."""
    specular: float = 0.0
    """Specular reflectance of a glossy finish (0: matte)."""
    ir_reflectance: float = 0.5
    """Diffuse reflectance at 940 nm (the ToF's wavelength)."""


def _noise(
    rng: np.random.Generator, size: int, slope: float, stretch: tuple[float, float] = (1.0, 1.0)
) -> npt.NDArray[np.float64]:
    """Return periodic zero-mean unit-variance noise with amplitude spectrum 1 / k**slope.

    `stretch` weights the frequency axes (y, x): a large y weight gives streaks along x.
    """
    # A real field: the half spectrum of rfft2 is all there is to shape.
    ky, kx = np.meshgrid(
        np.fft.fftfreq(size) * size * stretch[0],  # cycles per tile
        np.fft.rfftfreq(size) * size * stretch[1],
        indexing="ij",
    )
    k = np.hypot(ky, kx)
    limit = size / _MIN_PERIOD_TEXELS
    amplitude = np.where((k > 0) & (k <= limit), np.power(np.maximum(k, 1e-9), -slope), 0.0)
    spectrum = np.fft.rfft2(rng.standard_normal((size, size))) * amplitude
    field = np.fft.irfft2(spectrum, s=(size, size))
    std = field.std()
    out: npt.NDArray[np.float64] = field / std if std > 0 else field
    return out


def _colour(
    rng: np.random.Generator, saturation: tuple[float, float], value: tuple[float, float]
) -> npt.NDArray[np.float64]:
    """Return a random colour in linear RGB."""
    hue = rng.uniform(0.0, 1.0)
    rgb = colorsys.hsv_to_rgb(hue, rng.uniform(*saturation), rng.uniform(*value))
    return np.power(np.asarray(rgb, dtype=np.float64), _SRGB_GAMMA)


def _mix(
    a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], weight: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Blend two colours (3,) by a (S, S) weight into an (S, S, 3) image."""
    w = weight[..., None]
    return a * (1.0 - w) + b * w


def _sigmoid(x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    out: npt.NDArray[np.float64] = 0.5 * (1.0 + np.tanh(0.5 * x))
    return out


def make_material(
    kind: str, rng: np.random.Generator, size: int = 256, texel_m: float = 0.006
) -> Material:
    """Draw a material of `kind` (one of MATERIAL_KINDS) as a `size` x `size` tile."""
    if size & (size - 1) or size < 2 * _MIN_LEVEL_SIZE:
        raise ValueError(f"tile size must be a power of two of at least 8, got {size}")
    s = size
    yy, xx = np.meshgrid(
        np.arange(s, dtype=np.float64), np.arange(s, dtype=np.float64), indexing="ij"
    )
    fine = _noise(rng, s, slope=0.3) if kind in ("tiles", "bricks", "stripes") else None
    if kind == "noise":
        c1 = _colour(rng, (0.05, 0.6), (0.25, 0.9))
        c2 = _colour(rng, (0.05, 0.6), (0.25, 0.9))
        img = _mix(c1, c2, _sigmoid(rng.uniform(1.0, 3.0) * _noise(rng, s, rng.uniform(0.8, 1.5))))
    elif kind in ("tiles", "bricks"):
        period = s // int(rng.choice([4, 8]))
        grout = int(rng.integers(2, 5))
        base = _colour(rng, (0.0, 0.4), (0.4, 0.9))
        joint = _colour(rng, (0.0, 0.2), (0.2, 0.7))
        row = (yy // (period // 2 if kind == "bricks" else period)).astype(np.int64)
        shift = (row % 2) * (period // 2) if kind == "bricks" else 0
        col = ((xx + shift) // period).astype(np.int64)
        n_cols = s // period
        n_rows = int(row.max()) + 1
        # Tiles differ mostly in brightness, a little in hue, as real tiles and bricks do.
        shade = rng.uniform(0.08, 0.25) * rng.standard_normal((n_rows, n_cols, 1))
        jitter = (1.0 + shade) * (1.0 + 0.04 * rng.standard_normal((n_rows, n_cols, 3)))
        assert fine is not None
        img = base * jitter[row, col % n_cols] * (1.0 + 0.05 * fine[..., None])
        row_h = period // 2 if kind == "bricks" else period
        in_joint = (yy % row_h < grout) | ((xx + shift) % period < grout)
        img = np.where(in_joint[..., None], joint * (1.0 + 0.1 * fine[..., None]), img)
    elif kind == "stripes":
        a, b = int(rng.integers(2, 14)), int(rng.integers(-3, 4))
        phase = 2.0 * np.pi * (a * xx + b * yy) / s + rng.uniform(0, 2 * np.pi)
        profile = _sigmoid(rng.uniform(1.5, 8.0) * np.sin(phase))
        c1 = _colour(rng, (0.1, 0.7), (0.3, 0.9))
        c2 = _colour(rng, (0.1, 0.7), (0.15, 0.8))
        assert fine is not None
        img = _mix(c1, c2, profile) * (1.0 + 0.06 * fine[..., None])
    elif kind == "wood":
        rings = int(rng.integers(3, 12))
        warp = _noise(rng, s, slope=1.8)
        grain = _noise(rng, s, slope=0.6, stretch=(1.0, 10.0))
        ring = np.mod((yy + rng.uniform(4.0, 14.0) * warp) * rings / s, 1.0) ** 3
        light = _colour(rng, (0.3, 0.6), (0.5, 0.85)) * np.array([1.0, 0.75, 0.5])
        img = _mix(light, light * rng.uniform(0.35, 0.6), ring) * (1.0 + 0.1 * grain[..., None])
    elif kind == "fabric":
        weave = ((xx // 2 + yy // 2) % 2) * 2.0 - 1.0
        c1 = _colour(rng, (0.2, 0.7), (0.2, 0.7))
        img = c1 * (1.0 + 0.08 * weave[..., None] + 0.15 * _noise(rng, s, 0.5)[..., None])
    elif kind == "poster":
        channels = np.stack([_noise(rng, s, rng.uniform(1.5, 2.5)) for _ in range(3)], axis=-1)
        img = _sigmoid(rng.uniform(2.0, 4.0) * channels) ** _SRGB_GAMMA
    elif kind == "plain":
        c1 = _colour(rng, (0.0, 0.3), (0.45, 0.9))
        img = c1 * (1.0 + 0.015 * _noise(rng, s, 2.0)[..., None])
    else:
        raise ValueError(f"unknown material kind {kind!r}; known: {', '.join(MATERIAL_KINDS)}")
    tile = np.clip(img, _ALBEDO_MIN, _ALBEDO_MAX).astype(np.float32)
    return Material(kind=kind, tile=tile, texel_m=float(texel_m))


def _pyramid(tile: FloatImage) -> list[FloatImage]:
    """Return [tile, tile at 1/2, ...] by 2x2 averaging (a periodic tile stays periodic)."""
    levels = [tile]
    while levels[-1].shape[0] > _MIN_LEVEL_SIZE:
        t = levels[-1]
        s = t.shape[0] // 2
        levels.append(t.reshape(s, 2, s, 2, 3).mean(axis=(1, 3), dtype=np.float32))
    return levels


class TextureAtlas:
    """All materials' mip pyramids in one texel table, sampled per pixel in one pass."""

    def __init__(self, materials: Sequence[Material]) -> None:
        if not materials:
            raise ValueError("an atlas needs at least one material")
        pyramids = [_pyramid(m.tile) for m in materials]
        n_levels = max(len(p) for p in pyramids)
        # Per (material, level), flattened as material * n_levels + level: where the level
        # starts in the texel table, its size, and metres-to-texels at that level.
        base = np.zeros((len(materials), n_levels), dtype=np.int64)
        size = np.ones((len(materials), n_levels), dtype=np.int64)
        scale = np.ones((len(materials), n_levels), dtype=np.float32)
        chunks: list[FloatImage] = []
        offset = 0
        for i, (material, pyramid) in enumerate(zip(materials, pyramids, strict=True)):
            for level, image in enumerate(pyramid):
                base[i, level] = offset
                size[i, level] = image.shape[0]
                scale[i, level] = 0.5**level / material.texel_m
                chunks.append(image.reshape(-1, 3))
                offset += image.shape[0] * image.shape[1]
        if offset >= np.iinfo(np.int32).max:
            raise ValueError("the texture atlas is too large for 32-bit texel indices")
        self.texels: FloatImage = np.ascontiguousarray(np.concatenate(chunks, axis=0))
        """(N, 3) float32 linear albedo of every level of every material."""
        self.n_levels = n_levels
        self._base = base.reshape(-1).astype(np.int32)
        self._size = size.reshape(-1).astype(np.int32)
        self._shift = (size.reshape(-1) - 0.5).astype(np.float32)
        self._scale = scale.reshape(-1)
        self._inv_texel = scale[:, 0].copy()
        self._max_level = np.array([len(p) - 1 for p in pyramids], dtype=np.float32)

    def sample(
        self,
        material: npt.NDArray[np.int64],
        u_m: FloatArray,
        v_m: FloatArray,
        footprint_m: FloatArray,
    ) -> FloatImage:
        """Return (n, 3) albedo at surface coordinates (u, v) in metres, each (n,) float32.

        `material` is (n,) int64; `footprint_m` (n,) is the pixel's size on the surface, which
        picks the mip level (trilinear: two levels blended).
        """
        # log2(footprint in texels) from the float's exponent and a linear mantissa: exact
        # arithmetic only, so a frame's bytes never depend on the machine's vector units.
        mantissa, exponent = np.frexp(footprint_m * self._inv_texel.take(material))
        lod = exponent.astype(np.float32)
        mantissa *= 2.0
        lod += mantissa
        lod -= 2.0
        np.clip(lod, 0.0, self._max_level.take(material), out=lod)
        level0 = lod.astype(np.int32)
        frac = (lod - level0)[:, None]
        key0 = material.astype(np.int32) * np.int32(self.n_levels) + level0
        # The next level, or the same one at the coarsest (where frac is 0 anyway).
        key1 = key0 + (level0 < self._max_level.take(material))
        fine = self._bilinear(key0, u_m, v_m)
        coarse = self._bilinear(key1, u_m, v_m)
        coarse -= fine
        coarse *= frac
        coarse += fine
        return coarse

    def _bilinear(self, key: npt.NDArray[np.int32], u_m: FloatArray, v_m: FloatArray) -> FloatImage:
        """Return (n, 3) bilinear samples of level `key` at (u, v) metres, wrapping around."""
        scale = self._scale.take(key)
        size = self._size.take(key)
        # Texel centres sit at half-integers. Shifting by one whole tile (the texture wraps)
        # keeps coordinates of points a little below 0 positive, so truncation is floor.
        shift = self._shift.take(key)
        x = u_m * scale
        x += shift
        y = v_m * scale
        y += shift
        xi = x.astype(np.int32)
        yi = y.astype(np.int32)
        x -= xi
        y -= yi
        wx = x[:, None]
        wy = y[:, None]
        mask = size - 1  # sizes are powers of two: wrapping is a bitwise and
        ix0 = xi & mask
        xi += 1
        xi &= mask
        base = self._base.take(key)
        row0 = yi & mask
        row0 *= size
        row0 += base
        yi += 1
        yi &= mask
        yi *= size
        yi += base
        t = self.texels
        t00 = t.take(row0 + ix0, axis=0)
        t01 = t.take(row0 + xi, axis=0)
        t10 = t.take(yi + ix0, axis=0)
        t11 = t.take(yi + xi, axis=0)
        t01 -= t00
        t01 *= wx
        t01 += t00  # along the top edge
        t11 -= t10
        t11 *= wx
        t11 += t10  # along the bottom edge
        t11 -= t01
        t11 *= wy
        t11 += t01
        return t11
