"""The evaluation figures: sizes, colours where they belong, atomic PNG writes."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from selftof.evaluation.figures import (
    PALETTE,
    Curve,
    FigureConfig,
    MethodPanel,
    colorize,
    error_map_figure,
    error_vs_depth_figure,
    write_png,
)
from selftof.io.outputs import OutputError


def _frame() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    gt = np.tile(np.linspace(1.0, 3.0, 64, dtype=np.float32), (64, 1))
    gt[:4] = 0.0  # no ground truth on top
    zones = np.tile(np.linspace(1.1, 2.9, 8, dtype=np.float32), (8, 1))
    valid = np.ones((8, 8), bool)
    return image, gt, zones, valid


def test_colorize_marks_missing_values() -> None:
    out = colorize(np.array([[0.0, 1.0, np.nan]]), 0.0, 1.0, cv2.COLORMAP_TURBO)
    assert out.shape == (1, 3, 3) and out.dtype == np.uint8
    assert (out[0, 2] == 70).all()
    assert not np.array_equal(out[0, 0], out[0, 1])


def test_the_viewer_colours_as_the_figures_do() -> None:
    # One colouring: the viewer's colorize is the figures' (a name or an OpenCV code).
    from selftof.viz.depth import colorize as viz_colorize

    values = np.array([[0.0, 0.5, np.inf]])
    by_code = colorize(values, 0.0, 1.0, cv2.COLORMAP_INFERNO)
    np.testing.assert_array_equal(viz_colorize(values, 0.0, 1.0, "inferno"), by_code)


def test_error_map_figure_has_a_column_per_method(tmp_path: Path) -> None:
    image, gt, zones, valid = _frame()
    dropped = np.zeros((8, 8), bool)
    dropped[2, 3] = True
    valid[2, 3] = False
    panels = [MethodPanel("perfect", gt, 0.0), MethodPanel("off", gt * 1.2, 0.2)]
    cfg = FigureConfig(tile_px=128)
    figure = error_map_figure(image, gt, zones, valid, dropped, panels, "frame 0", cfg)
    assert figure.dtype == np.uint8 and figure.ndim == 3
    assert figure.shape[1] == 4 * 128 + 5 * 6  # RGB, ground truth, two methods; gaps
    three = error_map_figure(image, gt, zones, valid, dropped, panels[:1], "frame 0", cfg)
    assert three.shape[1] == figure.shape[1] - (128 + 6)
    assert np.count_nonzero(np.all(figure == (230, 40, 40), axis=-1)) > 0  # the crossed zone
    path = write_png(tmp_path / "map.png", figure)
    back = cv2.imread(str(path))[..., ::-1]
    np.testing.assert_array_equal(back, figure)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.png"]


def test_an_image_png_cannot_hold_is_an_output_error(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match="cannot encode"):
        write_png(tmp_path / "empty.png", np.zeros((0, 0, 3), np.uint8))
    assert not list(tmp_path.iterdir())


def test_error_vs_depth_draws_each_curve_and_skips_empty_bins() -> None:
    edges = np.arange(0.0, 5.01, 0.5)
    values = np.array([np.nan, 0.1, 0.08, 0.05, np.nan, 0.07, 0.09, np.nan, np.nan, np.nan])
    pixels = np.array([0, 50, 80, 100, 0, 60, 40, 1, 0, 0])
    curves = [Curve("a", values), Curve("b", values * 1.5)]
    plot = error_vs_depth_figure(edges, [("SR 0.0", curves, pixels), ("SR 0.4", curves, pixels)])
    width, height = FigureConfig().plot_size_px
    assert plot.shape[1] == 2 * width and plot.shape[0] > height
    for colour in PALETTE[:2]:
        assert np.count_nonzero(np.all(plot == colour, axis=-1)) > 20
    assert np.count_nonzero(np.all(plot == PALETTE[2], axis=-1)) == 0
