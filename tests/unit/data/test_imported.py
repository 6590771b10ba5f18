"""NYU Depth v2 and ZJU-L5 importers: miniature files in the published formats, ingested."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("h5py")
from PIL import Image
from published import (
    tree,
    truncate,
    write_nyu_mat,
    write_nyu_raw,
    write_zjul5,
    zjul5_boxes,
)

from selftof.data.config import IngestConfig, LayoutConfig, TripletConfig
from selftof.data.dataset import TripletDataset
from selftof.data.frames import GroundTruthFrames
from selftof.data.imported import ImportConfig, source_kind
from selftof.data.ingest import ingest_logs
from selftof.data.nyu import nyu_test_indices, read_netpbm
from selftof.errors import InputError, UsageError
from selftof.geometry.tof_histogram import zone_peak_stats

FULL = IngestConfig(layout=LayoutConfig(kind="full"))


def _load(root: Path, name: str) -> np.ndarray:
    return np.load(root / f"{name}.npy")


def test_nyu_labelled_pixels_depths_zones(tmp_path: Path) -> None:
    mat = tmp_path / "nyu_depth_v2_labeled.mat"
    written = write_nyu_mat(mat, n=2)
    assert source_kind(mat) == "nyu-labelled"
    out = tmp_path / "ds"
    summary = ingest_logs([mat], out, FULL)
    assert summary.frames == 2
    images, gt, ev = _load(out, "images"), _load(out, "gt_depth_m"), _load(out, "eval_depth_m")
    for i in range(2):
        # SelfToF: 16 px off each side, the image by PIL's Lanczos, the depth by nearest.
        crop = written.images[i][16:-16, 16:-16]
        expected = np.asarray(Image.fromarray(crop).resize((256, 256), Image.LANCZOS))
        np.testing.assert_array_equal(images[i], expected)
        np.testing.assert_array_equal(ev[i], written.depths_m[i][16:-16, 16:-16])
        rows = np.floor(np.arange(256) * 1.75).astype(int)
        cols = np.floor(np.arange(256) * 2.375).astype(int)
        np.testing.assert_array_equal(gt[i], ev[i][rows[:, None], cols[None, :]])
    # Zones: DELTAR's peak over SelfToF's 100 m range on the model-size depth.
    stats = zone_peak_stats(torch.from_numpy(gt)[:, None], (8, 8), max_range_m=100.0)
    np.testing.assert_allclose(_load(out, "tof_depth_m"), stats.mean_m.numpy(), atol=1e-6)
    np.testing.assert_array_equal(_load(out, "tof_valid"), stats.valid.numpy())
    # Zone (row 2, col 4) is model rows 64:96, cols 128:160: rows 128:184, cols 320:396 of the
    # 640x480 frame, inside the 0.9 m box (rows 100:220, cols 300:420): its bin's centre.
    assert _load(out, "tof_depth_m")[0, 2, 4] == pytest.approx(0.90, abs=1e-5)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["protocol"] == {
        "name": "nyu",
        "eval_size": [448, 608],
        "region_px": [0, 0, 608, 448],
        "offset_px": [16, 16],
    }
    k = _load(out, "K")[0]
    assert k[0, 0] == pytest.approx(518.8579 * 256 / 608, rel=1e-5)
    frames = GroundTruthFrames(out)
    assert len(frames) == 2


def test_nyu_test_split_is_the_official_654(tmp_path: Path) -> None:
    idx = nyu_test_indices()
    assert len(idx) == 654 and len(set(idx.tolist())) == 654
    assert idx[:6].tolist() == [0, 1, 8, 13, 14, 15] and idx[-1] == 1448
    mat = tmp_path / "small.mat"
    write_nyu_mat(mat, n=2)
    with pytest.raises(InputError, match="1449 labelled images; this file has 2"):
        ingest_logs([mat], tmp_path / "ds", FULL, imports=ImportConfig(test_split=True))
    assert not (tmp_path / "ds").exists()


def test_nyu_zone_noise_is_seeded(tmp_path: Path) -> None:
    mat = tmp_path / "n.mat"
    write_nyu_mat(mat, n=1)
    noisy = ImportConfig(zone_noise_m=0.05, seed=3)
    for name in ("a", "b"):
        ingest_logs([mat], tmp_path / name, FULL, imports=noisy)
    ingest_logs([mat], tmp_path / "c", FULL)
    a, b, c = (_load(tmp_path / n, "tof_depth_m") for n in "abc")
    np.testing.assert_array_equal(a, b)
    assert 0.01 < np.abs(a - c).mean() < 0.1


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("truncate", "truncated"),
        ("no_depths", "no depths array"),
        ("not_hdf5", "not a readable MATLAB v7.3"),
        ("layout", "pass --layout full"),
    ],
)
def test_nyu_labelled_bad_input_writes_nothing(tmp_path: Path, damage: str, message: str) -> None:
    import h5py

    mat = tmp_path / "bad.mat"
    write_nyu_mat(mat, n=2)
    cfg = FULL
    if damage == "truncate":
        truncate(mat, 0.6)
    elif damage == "no_depths":
        with h5py.File(mat, "a") as f:
            del f["depths"]
    elif damage == "not_hdf5":
        mat.write_bytes(b"MATLAB 5.0 MAT-file" + b"\0" * 200)
    else:
        cfg = IngestConfig()
    before = tree(tmp_path)
    with pytest.raises((InputError, UsageError), match=message):
        ingest_logs([mat], tmp_path / "ds", cfg)
    assert tree(tmp_path) == before


def test_nyu_raw_scene_synchronised_triplets(tmp_path: Path) -> None:
    scene = tmp_path / "raw" / "bedroom_0001"
    written = write_nyu_raw(scene, n=7)
    assert source_kind(scene) == "nyu-raw" and source_kind(scene.parent) == "nyu-raw"
    rgb = read_netpbm(next(scene.glob("r-*.ppm")))
    assert rgb.shape == (480, 640, 3)
    cfg = IngestConfig(
        layout=LayoutConfig(kind="full"),
        triplets=TripletConfig(stride=1, offset_s=1 / 30, min_motion=0.0, val_fraction=0.0),
    )
    out = tmp_path / "ds"
    summary = ingest_logs([scene.parent], out, cfg)
    assert summary.frames == 7 and summary.triplets == 5
    stamps = _load(out, "stamp_ns")
    np.testing.assert_allclose(stamps, written.extra["stamp_ns"], atol=1000)
    images = _load(out, "images")
    crop = written.images[3][16:-16, 16:-16]
    np.testing.assert_array_equal(
        images[3], np.asarray(Image.fromarray(crop).resize((256, 256), Image.LANCZOS))
    )
    # Zones from the Kinect depth (byte-swapped raw, 351.3 / (1092.5 - raw)).
    depth = written.depths_m[3][16:-16, 16:-16]
    rows = np.floor(np.arange(256) * 1.75).astype(int)
    cols = np.floor(np.arange(256) * 2.375).astype(int)
    model = torch.from_numpy(np.ascontiguousarray(depth[rows[:, None], cols[None, :]]))
    stats = zone_peak_stats(model[None, None], (8, 8), max_range_m=100.0)
    np.testing.assert_allclose(_load(out, "tof_depth_m")[3], stats.mean_m[0].numpy(), atol=1e-6)
    assert not json.loads((out / "manifest.json").read_text())["has_gt"]
    triplets = TripletDataset(out, split="all")
    assert len(triplets) == 5 and triplets[0]["images"].shape == (3, 3, 256, 256)
    np.testing.assert_array_equal(triplets.frame_rows[0], [0, 1, 2])


def test_nyu_raw_truncated_frame_writes_nothing(tmp_path: Path) -> None:
    scene = tmp_path / "scene"
    write_nyu_raw(scene, n=3)
    truncate(sorted(scene.glob("d-*.pgm"))[1], 0.5)
    before = tree(tmp_path)
    with pytest.raises(InputError, match="truncated"):
        ingest_logs([scene], tmp_path / "ds", FULL)
    assert tree(tmp_path) == before


def test_zjul5_pixels_depths_zones_boxes(tmp_path: Path) -> None:
    folder = tmp_path / "ZJUL5"
    written = write_zjul5(folder, n=2)
    assert source_kind(folder) == "zju-l5"
    out = tmp_path / "ds"
    summary = ingest_logs([folder], out, IngestConfig())
    assert summary.frames == 2 and summary.gt_frames == 2
    manifest = json.loads((out / "manifest.json").read_text())
    # The boxes: 8x8 zones of 40 px from (y 80, x 160): a 320 px square, resized to 256.
    assert manifest["sources"][0]["layout"]["region_px"] == [160.0, 80.0, 320.0, 320.0]
    assert manifest["protocol"]["region_px"] == [160, 80, 480, 400]
    images = _load(out, "images")
    # 320 -> 256 px: the box's pixels averaged 5:4; compare with a box filter of the crop.
    crop = written.images[0][80:400, 160:480].astype(np.float64)
    assert np.abs(images[0].astype(np.float64).mean() - crop.mean()) < 1.0
    zones, valid = _load(out, "tof_depth_m"), _load(out, "tof_valid")
    for i in range(2):
        mask = written.extra["mask"][i].reshape(8, 8)
        np.testing.assert_array_equal(valid[i], mask)
        expected = np.where(mask, written.extra["mean"][i].reshape(8, 8), 0.0)
        np.testing.assert_allclose(zones[i], expected, rtol=1e-6)
    np.testing.assert_allclose(_load(out, "tof_sigma_m")[0][valid[0]], 0.05, rtol=1e-6)
    np.testing.assert_array_equal(_load(out, "eval_depth_m"), written.depths_m)
    k = _load(out, "K")[0]
    assert k[0, 0] == pytest.approx(611.2 * 256 / 320, rel=1e-5)
    assert _load(out, "sequence").tolist() == [0, 1]
    assert zjul5_boxes().shape == (64, 4)


@pytest.mark.parametrize("damage", ["truncate", "no_fr", "json", "boxes"])
def test_zjul5_bad_input_writes_nothing(tmp_path: Path, damage: str) -> None:
    import h5py

    folder = tmp_path / "ZJUL5"
    write_zjul5(folder, n=2)
    second = folder / "scene_1" / "00001.h5"
    if damage == "truncate":
        truncate(second, 0.4)
    elif damage == "no_fr":
        with h5py.File(second, "a") as f:
            del f["fr"]
    elif damage == "json":
        (folder / "data.json").write_text("{not json")
    else:
        with h5py.File(second, "a") as f:
            f["fr"][0, 0] = 5.0
    before = tree(tmp_path)
    with pytest.raises(InputError) as err:
        ingest_logs([folder], tmp_path / "ds", IngestConfig())
    assert "\n" not in str(err.value)
    assert tree(tmp_path) == before
