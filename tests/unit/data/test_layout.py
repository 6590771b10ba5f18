"""Zone layout: the zone region, the crop + resize, the intrinsics that go with it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from selftof.data.config import LayoutConfig
from selftof.data.layout import make_layout
from selftof.errors import InputError, UsageError
from selftof.types import Intrinsics

K = Intrinsics(fx=300.0, fy=280.0, cx=170.3, cy=118.7, width=320, height=240)


def _blob(width: int, height: int, u: float, v: float, sigma: float = 2.0) -> np.ndarray:
    """Return an RGB image with a bright Gaussian blob centred at pixel (u, v)."""
    x, y = np.meshgrid(np.arange(width), np.arange(height))
    g = np.exp(-((x - u) ** 2 + (y - v) ** 2) / (2 * sigma**2))
    return np.repeat((g * 255).round().astype(np.uint8)[..., None], 3, axis=2)


def _centroid(image: np.ndarray) -> tuple[float, float]:
    w = image[..., 0].astype(float)
    y, x = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    return float((w * x).sum() / w.sum()), float((w * y).sum() / w.sum())


def test_fov_region_is_the_field_of_view_around_the_principal_point() -> None:
    layout = make_layout(LayoutConfig(), K, (8, 8), (45.0, 45.0))
    r = layout.region
    half_x, half_y = 300 * math.tan(math.radians(22.5)), 280 * math.tan(math.radians(22.5))
    assert r.x0 + r.width / 2 == pytest.approx(K.cx + 0.5)
    assert r.y0 + r.height / 2 == pytest.approx(K.cy + 0.5)
    assert (r.width, r.height) == pytest.approx((2 * half_x, 2 * half_y))


@pytest.mark.parametrize("kind", ["fov", "full"])
@pytest.mark.parametrize("point", [(170.3, 118.7), (120.2, 90.6), (201.7, 150.1)])
def test_new_intrinsics_project_points_where_the_resized_image_shows_them(
    kind: str, point: tuple[float, float]
) -> None:
    layout = make_layout(LayoutConfig(kind=kind), K, (8, 8))  # type: ignore[arg-type]
    model_k = layout.intrinsics(K)
    u, v = point
    # The ray through source pixel (u, v) projects with the model intrinsics to (u2, v2) ...
    x, y = (u - K.cx) / K.fx, (v - K.cy) / K.fy
    u2, v2 = model_k.fx * x + model_k.cx, model_k.fy * y + model_k.cy
    # ... and that is where the resized image shows the blob drawn at (u, v).
    out = layout.image(_blob(K.width, K.height, u, v))
    assert out.shape == (256, 256, 3)
    cu, cv = _centroid(out)
    assert (cu, cv) == pytest.approx((u2, v2), abs=0.15)


def test_zones_tile_the_model_input_exactly() -> None:
    # Paint each zone's square in the source by the fov geometry; every 32x32 block of the
    # model input must then hold one zone's colour (up to its antialiased border).
    layout = make_layout(LayoutConfig(), K, (8, 8), (45.0, 45.0))
    r = layout.region
    x, y = np.meshgrid(np.arange(K.width) + 0.5, np.arange(K.height) + 0.5)
    col = np.floor((x - r.x0) / (r.width / 8)).astype(int)
    row = np.floor((y - r.y0) / (r.height / 8)).astype(int)
    inside = (col >= 0) & (col < 8) & (row >= 0) & (row < 8)
    zone = np.where(inside, row * 8 + col + 100, 0).astype(np.uint8)
    out = layout.image(np.repeat(zone[..., None], 3, axis=2))
    blocks = out[..., 0].reshape(8, 32, 8, 32)[:, 4:-4, :, 4:-4]
    expected = (np.arange(64).reshape(8, 8) + 100)[:, None, :, None]
    assert np.all(blocks == expected)


def test_crop_past_the_border_is_padded_and_reported() -> None:
    wide = Intrinsics(120.0, 120.0, 40.0, 60.0, 160, 120)  # principal point far left
    layout = make_layout(LayoutConfig(), wide, (8, 8), (60.0, 60.0))
    out = layout.image(np.full((120, 160, 3), 200, np.uint8))
    x0, y0, x1, y1 = layout.valid_box(160, 120)
    assert x0 > 0 and y0 > 0 and x1 <= 256 and y1 < 256
    assert (out[y0:y1, x0:x1] == 200).all()
    # Beyond one source pixel (here 2 model pixels) of blending, the padding is black.
    assert (out[:, : x0 - 2] == 0).all() and (out[y1 + 2 :] == 0).all()


def test_ground_truth_is_resampled_by_nearest_only() -> None:
    layout = make_layout(LayoutConfig(), K, (8, 8))
    depth = np.where(np.arange(K.width)[None, :] % 2 == 0, 1.0, 3.0).astype(np.float32)
    depth = np.broadcast_to(depth, (K.height, K.width)).copy()
    depth[:50] = 0.0
    out = layout.depth(depth)
    assert out.shape == (256, 256) and set(np.unique(out).tolist()) <= {0.0, 1.0, 3.0}


def test_zone_order_options() -> None:
    zones = np.arange(8 * 4).reshape(8, 4)
    k = Intrinsics(100.0, 100.0, 49.5, 49.5, 100, 100)
    layout = make_layout(LayoutConfig(transpose=True, flip_x=True, flip_y=True), k, (8, 4))
    assert layout.model_grid == (4, 8)
    np.testing.assert_array_equal(layout.arrange(zones), zones.T[::-1, ::-1])


def test_size_must_split_into_whole_zones() -> None:
    with pytest.raises(UsageError, match="equal zones"):
        make_layout(LayoutConfig(width=250), K, (8, 8))


def _box_file(tmp_path: Path, boxes: np.ndarray) -> str:
    path = tmp_path / "boxes.json"
    rows, cols = boxes.shape[:2]
    path.write_text(
        json.dumps({"rows": rows, "cols": cols, "boxes": boxes.reshape(-1, 4).tolist()})
    )
    return str(path)


def test_boxes_layout_places_each_zone_by_its_box(tmp_path: Path) -> None:
    # A 4x4 calibration whose message order is transposed against the image (as ST's is).
    boxes = np.zeros((4, 4, 4))
    for r in range(4):
        for c in range(4):
            y0, x0 = 20 + 40 * c, 60 + 50 * r  # zone (r, c) of the message sits at (c, r)
            boxes[r, c] = [y0, x0, y0 + 40, x0 + 50]
    cfg = LayoutConfig(kind="boxes", boxes_path=_box_file(tmp_path, boxes))
    layout = make_layout(cfg, K, (4, 4))
    assert (layout.region.x0, layout.region.y0) == (60.0, 20.0)
    assert (layout.region.width, layout.region.height) == (200.0, 160.0)
    zones = np.arange(16).reshape(4, 4)
    np.testing.assert_array_equal(layout.arrange(zones), zones.T)


def test_boxes_that_are_no_grid_or_no_file_are_refused(tmp_path: Path) -> None:
    same = np.tile(np.array([0.0, 0.0, 10.0, 10.0]), (2, 2, 1))
    cfg = LayoutConfig(kind="boxes", boxes_path=_box_file(tmp_path, same))
    with pytest.raises(InputError, match="do not form"):
        make_layout(cfg, K, (2, 2))
    with pytest.raises(InputError, match="holds 2x2 boxes"):
        make_layout(cfg, K, (8, 8))
    with pytest.raises(InputError, match="cannot read"):
        make_layout(LayoutConfig(kind="boxes", boxes_path=str(tmp_path / "none.json")), K, (8, 8))
