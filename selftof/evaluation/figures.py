"""Figures of an evaluation, drawn with OpenCV: per-frame error maps and error against depth.

Everything here returns RGB `uint8` images; `write_png` saves one atomically. Depth is coloured
with the turbo colour map over the frame's ground-truth range, relative error with inferno from
0 to `FigureConfig.max_abs_rel` (larger errors saturate).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from selftof.errors import UsageError
from selftof.evaluation.sparsity import zone_pixels
from selftof.io.outputs import OutputError, atomic_write

__all__ = [
    "Curve",
    "FigureConfig",
    "MethodPanel",
    "colorize",
    "error_map_figure",
    "error_vs_depth_figure",
    "write_png",
]

RGBImage = npt.NDArray[np.uint8]
FloatArray = npt.NDArray[np.float32] | npt.NDArray[np.float64]

_INK = (30, 30, 30)
_GRID = (225, 225, 225)
_MISSING = (70, 70, 70)
_DROPPED = (230, 40, 40)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
# A colour-blind-safe qualitative palette (Okabe & Ito 2008), RGB.
PALETTE: tuple[tuple[int, int, int], ...] = (
    (0, 114, 178),
    (230, 159, 0),
    (0, 158, 115),
    (213, 94, 0),
    (204, 121, 167),
    (86, 180, 233),
    (240, 228, 66),
    (0, 0, 0),
)
"""Line colours of the methods, in order."""


@dataclass(frozen=True)
class FigureConfig:
    """How the figures look."""

    tile_px: int = 192
    """Smallest side of an image tile: small model inputs are enlarged by whole factors."""
    max_abs_rel: float = 0.25
    """Relative error at the top of the error colour scale."""
    depth_percentiles: tuple[float, float] = (1.0, 99.0)
    """Ground-truth percentiles that span the depth colour scale (robust to outliers)."""
    font_scale: float = 0.45
    """OpenCV Hershey font scale of labels (about 10 px high)."""
    plot_size_px: tuple[int, int] = (560, 400)
    """(width, height) of one error-against-depth panel."""
    min_bin_fraction: float = 0.002
    """Depth bins with less than this part of a panel's pixels are left out of the plot (their
    mean is noise, and one such bin would set the y axis); the JSON keeps them."""


@dataclass(frozen=True)
class MethodPanel:
    """One method's prediction of the frame, for an error map."""

    label: str
    depth_m: FloatArray
    """(H, W) predicted depth, metres (after any median scaling)."""
    abs_rel: float | None
    """The frame's abs_rel over all pixels, for the title."""


@dataclass(frozen=True)
class Curve:
    """One line of the error-against-depth plot."""

    label: str
    values: FloatArray
    """(bins,) mean abs_rel per depth bin, NaN where the bin is empty."""


def colorize(
    values: npt.ArrayLike,
    lo: float,
    hi: float,
    colormap: int | str,
    valid: npt.ArrayLike | None = None,
) -> RGBImage:
    """Map values (...) linearly from [lo, hi] through an OpenCV colour map: (..., 3) RGB uint8.

    The one colouring of depth and error for figures and the viewer. `colormap` is an OpenCV
    code (`cv2.COLORMAP_TURBO`) or its name ("turbo", "inferno"); an unknown name is a
    UsageError. Non-finite values and those outside `valid` are drawn dark grey.
    """
    if isinstance(colormap, str):
        code = getattr(cv2, f"COLORMAP_{colormap.upper()}", None)
        if not isinstance(code, int):
            raise UsageError(f"unknown colour map {colormap!r}")
        colormap = code
    v = np.asarray(values, np.float64)
    ok = np.isfinite(v) if valid is None else np.isfinite(v) & np.asarray(valid, bool)
    span = hi - lo if hi > lo else 1.0
    scaled = np.clip((np.where(ok, v, lo) - lo) / span, 0.0, 1.0)
    codes = np.round(scaled * 255.0).astype(np.uint8).reshape(-1, 1)
    bgr = cv2.applyColorMap(codes, colormap).reshape(-1, 3)
    rgb: RGBImage = np.ascontiguousarray(bgr[:, ::-1], dtype=np.uint8)
    rgb[~ok.reshape(-1)] = _MISSING
    return rgb.reshape((*v.shape, 3))


def _enlarge(image: RGBImage, factor: int) -> RGBImage:
    """Enlarge by a whole factor with nearest sampling (pixels stay sharp squares)."""
    if factor == 1:
        return image
    return np.ascontiguousarray(np.repeat(np.repeat(image, factor, 0), factor, 1))


def _fit_scale(text: str, width: int, scale: float) -> float:
    """Return a font scale at most `scale` at which `text` fits in `width` pixels."""
    (w, _), _ = cv2.getTextSize(text, _FONT, scale, 1)
    return scale if w <= width else scale * width / w


def _put(
    canvas: RGBImage,
    text: str,
    org: tuple[int, int],
    scale: float,
    color: tuple[int, int, int] = _INK,
    thickness: int = 1,
) -> None:
    cv2.putText(canvas, text, org, _FONT, scale, color, thickness, cv2.LINE_AA)


def _titled(tile: RGBImage, title: str, cfg: FigureConfig) -> RGBImage:
    """Return the tile with its title on a white strip above it."""
    h, w = tile.shape[:2]
    strip = round(40 * cfg.font_scale) + 6
    out = np.full((h + strip, w, 3), 255, np.uint8)
    out[strip:] = tile
    scale = _fit_scale(title, w - 4, cfg.font_scale)
    (tw, th), _ = cv2.getTextSize(title, _FONT, scale, 1)
    _put(out, title, ((w - tw) // 2, strip - (strip - th) // 2 - 1), scale)
    return out


def _zone_overlay(
    image: RGBImage,
    valid: npt.NDArray[np.bool_],
    dropped: npt.NDArray[np.bool_],
    factor: int,
    cross: bool = True,
) -> RGBImage:
    """Draw the zone grid on an enlarged image: zones neither valid nor dropped darkened, and
    dropped ones crossed (when `cross`)."""
    rows, cols = valid.shape
    h, w = image.shape[:2]
    out = image.copy()
    dark = zone_pixels(~valid & ~dropped, h, w)
    out[dark] = (out[dark] * 0.35).astype(np.uint8)
    ys = [(r * h) // rows for r in range(rows + 1)]
    xs = [(c * w) // cols for c in range(cols + 1)]
    for y in ys[1:-1]:
        out[y, :] = (out[y, :] * 0.4 + 153).astype(np.uint8)
    for x in xs[1:-1]:
        out[:, x] = (out[:, x] * 0.4 + 153).astype(np.uint8)
    thickness = max(1, factor // 2)
    for r, c in zip(*np.nonzero(dropped if cross else np.zeros_like(dropped)), strict=True):
        p0, p1 = (xs[c] + 2, ys[r] + 2), (xs[c + 1] - 3, ys[r + 1] - 3)
        cv2.line(out, p0, p1, _DROPPED, thickness, cv2.LINE_AA)
        cv2.line(out, (p0[0], p1[1]), (p1[0], p0[1]), _DROPPED, thickness, cv2.LINE_AA)
    return out


def _colorbar(
    height: int,
    width: int,
    lo: float,
    hi: float,
    colormap: int,
    label: str,
    cfg: FigureConfig,
    top_label: str | None = None,
) -> RGBImage:
    """Return a vertical colour bar with ticks at lo, the middle and hi, labelled below."""
    out = np.full((height, width, 3), 255, np.uint8)
    scale = cfg.font_scale * 0.9
    (_, th), _ = cv2.getTextSize("0", _FONT, scale, 1)
    y0, y1 = th + 4, height - 2 * th - 10
    bar_w = max(10, width // 5)
    ramp = np.linspace(1.0, 0.0, max(y1 - y0, 2))[:, None].repeat(bar_w, 1)
    out[y0:y1, 4 : 4 + bar_w] = colorize(ramp, 0.0, 1.0, colormap)
    for frac, value in ((0.0, hi), (0.5, (lo + hi) / 2), (1.0, lo)):
        y = round(y0 + frac * (y1 - y0 - 1))
        cv2.line(out, (4 + bar_w, y), (8 + bar_w, y), _INK, 1)
        text = top_label if (frac == 0.0 and top_label) else f"{value:.2f}"
        _put(out, text, (11 + bar_w, y + th // 2), scale)
    _put(out, label, (4, height - 6), _fit_scale(label, width - 6, scale))
    return out


def _scales_tile(
    side: tuple[int, int], depth_range: tuple[float, float], cfg: FigureConfig
) -> RGBImage:
    """Return a tile holding the depth and the error colour bars side by side."""
    h, w = side
    half = w // 2
    depth_bar = _colorbar(h, half, *depth_range, cv2.COLORMAP_TURBO, "depth (m)", cfg)
    error_bar = _colorbar(
        h,
        w - half,
        0.0,
        cfg.max_abs_rel,
        cv2.COLORMAP_INFERNO,
        "abs rel error",
        cfg,
        top_label=f">={cfg.max_abs_rel:.2f}",
    )
    return np.concatenate([depth_bar, error_bar], axis=1)


def _grid(tiles: Sequence[Sequence[RGBImage]], gap: int) -> RGBImage:
    """Lay out rows of equal-size tiles with white gaps."""
    th, tw = tiles[0][0].shape[:2]
    n_rows, n_cols = len(tiles), max(len(r) for r in tiles)
    out = np.full((n_rows * th + (n_rows + 1) * gap, n_cols * tw + (n_cols + 1) * gap, 3), 255)
    for i, row in enumerate(tiles):
        for j, tile in enumerate(row):
            y, x = gap + i * (th + gap), gap + j * (tw + gap)
            out[y : y + th, x : x + tw] = tile
    return out.astype(np.uint8)


def _with_heading(body: RGBImage, heading: str, cfg: FigureConfig) -> RGBImage:
    """Return the figure with a heading line above it."""
    strip = round(50 * cfg.font_scale) + 8
    out = np.full((body.shape[0] + strip, body.shape[1], 3), 255, np.uint8)
    out[strip:] = body
    scale = _fit_scale(heading, body.shape[1] - 16, cfg.font_scale * 1.15)
    _put(out, heading, (8, strip - 8), scale, thickness=1)
    return out


def error_map_figure(
    image_rgb: RGBImage,
    gt_depth_m: FloatArray,
    tof_depth_m: FloatArray,
    tof_valid: npt.NDArray[np.bool_],
    dropped: npt.NDArray[np.bool_],
    panels: Sequence[MethodPanel],
    heading: str,
    cfg: FigureConfig | None = None,
) -> RGBImage:
    """Draw one frame: RGB with zones, ground truth, the zones fed in, each method's depth and
    its relative-error map, with colour scales.

    `image_rgb` (H, W, 3); `gt_depth_m` (H, W), 0 where invalid; `tof_depth_m`, `tof_valid`
    (R, C) the zones the methods saw (after the drop); `dropped` (R, C) the zones the drop took.
    Top row: RGB, ground truth, then each method's depth; bottom row: zones, colour scales, then
    each method's |g - p| / g. Returns an RGB image.
    """
    cfg = cfg or FigureConfig()
    h, w = gt_depth_m.shape
    factor = max(1, math.ceil(cfg.tile_px / max(h, w)))
    gt = np.asarray(gt_depth_m, np.float64)
    has_gt = np.isfinite(gt) & (gt > 0)
    if has_gt.any():
        lo, hi = (float(v) for v in np.percentile(gt[has_gt], cfg.depth_percentiles))
    else:
        lo, hi = 0.0, 1.0
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5

    def depth_tile(depth: npt.ArrayLike, valid: npt.ArrayLike | None = None) -> RGBImage:
        return _enlarge(colorize(depth, lo, hi, cv2.COLORMAP_TURBO, valid), factor)

    seen = np.asarray(tof_valid, bool)
    zones_px = zone_pixels(np.ones_like(seen), h, w)
    zone_img = np.asarray(tof_depth_m, np.float64)[
        (np.arange(h) * seen.shape[0] // h)[:, None], (np.arange(w) * seen.shape[1] // w)[None, :]
    ]
    zone_tile = depth_tile(zone_img, zones_px & zone_pixels(seen, h, w))
    zone_tile = _zone_overlay(zone_tile, np.ones_like(seen), np.asarray(dropped, bool), factor)
    top = [
        _titled(
            _zone_overlay(_enlarge(image_rgb, factor), seen | dropped, dropped, factor, False),
            "RGB (zone grid)",
            cfg,
        ),
        _titled(depth_tile(gt, has_gt), "ground truth", cfg),
    ]
    bottom = [_titled(zone_tile, "ToF zones (input)", cfg)]
    bottom.append(_titled(_scales_tile((h * factor, w * factor), (lo, hi), cfg), "scales", cfg))
    for panel in panels:
        pred = np.asarray(panel.depth_m, np.float64)
        top.append(_titled(depth_tile(pred), panel.label, cfg))
        with np.errstate(invalid="ignore", divide="ignore"):
            err = np.abs(gt - pred) / gt
        err_tile = colorize(err, 0.0, cfg.max_abs_rel, cv2.COLORMAP_INFERNO, has_gt)
        value = "-" if panel.abs_rel is None else f"{panel.abs_rel:.3f}"
        bottom.append(_titled(_enlarge(err_tile, factor), f"abs rel error, mean {value}", cfg))
    return _with_heading(_grid([top, bottom], gap=6), heading, cfg)


def _nice_step(span: float, ticks: int) -> float:
    """Return a 1-2-5 step that cuts `span` into about `ticks` intervals."""
    raw = span / max(ticks, 1)
    power = 10.0 ** math.floor(math.log10(raw)) if raw > 0 else 1.0
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * power >= raw:
            return m * power
    return 10.0 * power


def _vertical_text(text: str, scale: float) -> RGBImage:
    """Return `text` rendered on white and turned 90 degrees anticlockwise."""
    (tw, th), base = cv2.getTextSize(text, _FONT, scale, 1)
    img = np.full((th + base + 4, tw + 4, 3), 255, np.uint8)
    _put(img, text, (2, th + 2), scale)
    return np.ascontiguousarray(np.rot90(img))


def _plot_panel(
    edges_m: npt.NDArray[np.float64],
    curves: Sequence[Curve],
    pixels: npt.NDArray[np.int64],
    title: str,
    y_max: float,
    x_range: tuple[float, float],
    cfg: FigureConfig,
) -> RGBImage:
    """Draw one panel: a line per curve over depth bins, pixel counts as grey bars behind."""
    width, height = cfg.plot_size_px
    s = cfg.font_scale
    out = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 68, 16, 34, 52
    x0, x1, y0, y1 = left, width - right, top, height - bottom
    lo, hi = x_range

    def px(x: float) -> int:
        return round(x0 + (x - lo) / (hi - lo) * (x1 - x0))

    def py(y: float) -> int:
        return round(y1 - y / y_max * (y1 - y0))

    # Pixel counts: grey bars up to a third of the height, so the lines stay readable.
    if pixels.max() > 0:
        for i, n in enumerate(pixels):
            if n > 0 and edges_m[i] >= lo and edges_m[i + 1] <= hi:
                bar_top = round(y1 - n / pixels.max() * (y1 - y0) / 3)
                cv2.rectangle(
                    out, (px(edges_m[i]) + 1, bar_top), (px(edges_m[i + 1]) - 1, y1), _GRID, -1
                )
    step_x = _nice_step(hi - lo, 6)
    step_y = _nice_step(y_max, 5)
    for k in range(math.ceil(lo / step_x - 1e-9), math.floor(hi / step_x + 1e-9) + 1):
        x = k * step_x
        cv2.line(out, (px(x), y1), (px(x), y1 + 5), _INK, 1)
        text = f"{x:g}"
        (tw, th), _ = cv2.getTextSize(text, _FONT, s, 1)
        _put(out, text, (px(x) - tw // 2, y1 + 10 + th), s)
    for k in range(0, math.floor(y_max / step_y + 1e-9) + 1):
        y = k * step_y
        cv2.line(out, (x0 - 5, py(y)), (x0, py(y)), _INK, 1)
        if k:
            cv2.line(out, (x0 + 1, py(y)), (x1, py(y)), (242, 242, 242), 1)
        text = f"{y:.3g}"
        (tw, th), _ = cv2.getTextSize(text, _FONT, s, 1)
        _put(out, text, (x0 - 8 - tw, py(y) + th // 2), s)
    cv2.rectangle(out, (x0, y0), (x1, y1), _INK, 1)
    centres = (edges_m[:-1] + edges_m[1:]) / 2
    for index, curve in enumerate(curves):
        colour = PALETTE[index % len(PALETTE)]
        points = [
            (px(c), py(min(v, y_max)))
            for c, v in zip(centres, curve.values, strict=True)
            if np.isfinite(v) and lo <= c <= hi
        ]
        finite = np.isfinite(curve.values)
        # Join only neighbouring bins: an empty bin breaks the line.
        for i in range(len(centres) - 1):
            if finite[i] and finite[i + 1] and lo <= centres[i] and centres[i + 1] <= hi:
                a = (px(centres[i]), py(min(curve.values[i], y_max)))
                b = (px(centres[i + 1]), py(min(curve.values[i + 1], y_max)))
                cv2.line(out, a, b, colour, 2, cv2.LINE_AA)
        for p in points:
            cv2.circle(out, p, 3, colour, -1, cv2.LINE_AA)
    (tw, _), _ = cv2.getTextSize(title, _FONT, s * 1.1, 1)
    _put(out, title, ((x0 + x1 - tw) // 2, y0 - 12), s * 1.1)
    xlabel = "ground-truth depth (m)"
    (tw, _), _ = cv2.getTextSize(xlabel, _FONT, s, 1)
    _put(out, xlabel, ((x0 + x1 - tw) // 2, height - 8), s)
    ylabel = _vertical_text("abs rel error (pixel mean)", s)
    yh, yw = ylabel.shape[:2]
    ys = max(0, (y0 + y1 - yh) // 2)
    out[ys : ys + yh, 2 : 2 + yw] = ylabel[: height - ys]
    return out


def error_vs_depth_figure(
    edges_m: npt.ArrayLike,
    panels: Sequence[tuple[str, Sequence[Curve], npt.NDArray[np.int64]]],
    cfg: FigureConfig | None = None,
) -> RGBImage:
    """Draw abs_rel against ground-truth depth: one panel per (title, curves, pixel counts),
    side by side with shared axes. `edges_m` (bins + 1,) are the depth bin edges."""
    cfg = cfg or FigureConfig()
    edges = np.asarray(edges_m, np.float64)
    shown = []
    for title, curves, pixels in panels:
        keep = pixels >= max(1.0, cfg.min_bin_fraction * float(pixels.sum()))
        thinned = [Curve(c.label, np.where(keep, c.values, np.nan)) for c in curves]
        shown.append((title, thinned, np.where(keep, pixels, 0)))
    panels = shown
    counts = np.sum([p[2] for p in panels], axis=0) if panels else np.zeros(len(edges) - 1)
    used = np.flatnonzero(counts > 0)
    if used.size:
        x_range = (float(edges[used[0]]), float(edges[used[-1] + 1]))
    else:
        x_range = (float(edges[0]), float(edges[-1]))
    values = [v for _, curves, _ in panels for c in curves for v in c.values if np.isfinite(v)]
    top = max(values) * 1.1 if values and max(values) > 0 else 1.0
    step = _nice_step(top, 5)
    y_max = math.ceil(top / step - 1e-9) * step
    tiles = [
        _plot_panel(edges, curves, pixels, title, y_max, x_range, cfg)
        for title, curves, pixels in panels
    ]
    if not tiles:
        return np.full((10, 10, 3), 255, np.uint8)
    body = np.concatenate(tiles, axis=1)
    labels = [c.label for c in panels[0][1]]
    return np.concatenate([body, _legend(labels, body.shape[1], cfg)], axis=0)


def _legend(labels: Sequence[str], width: int, cfg: FigureConfig) -> RGBImage:
    """Return a one-line legend strip: a swatch per method, then the pixel-count bars."""
    s = cfg.font_scale
    (_, th), _ = cv2.getTextSize("Mg", _FONT, s, 1)
    out = np.full((th + 18, width, 3), 255, np.uint8)
    entries = [*labels, "pixels per depth bin (grey bars)"]
    sizes = [cv2.getTextSize(e, _FONT, s, 1)[0][0] + 52 for e in entries]
    x = max(8, (width - sum(sizes)) // 2)
    y = out.shape[0] // 2
    for i, (entry, size) in enumerate(zip(entries, sizes, strict=True)):
        if i < len(labels):
            colour = PALETTE[i % len(PALETTE)]
            cv2.line(out, (x, y), (x + 22, y), colour, 2, cv2.LINE_AA)
            cv2.circle(out, (x + 11, y), 3, colour, -1, cv2.LINE_AA)
        else:
            cv2.rectangle(out, (x, y - 6), (x + 22, y + 6), _GRID, -1)
        _put(out, entry, (x + 30, y + th // 2), s)
        x += size
    return out


def write_png(path: str | os.PathLike[str], image_rgb: RGBImage) -> Path:
    """Write an RGB image as PNG atomically (temporary file beside it, then rename)."""
    path = Path(path)
    try:
        ok, data = cv2.imencode(".png", np.ascontiguousarray(image_rgb[..., ::-1]))
    except cv2.error:  # an empty image, or more channels than PNG holds
        ok = False
    if not ok:
        raise OutputError(f"cannot encode {path.name} as PNG")
    return atomic_write(path, data.tobytes())
