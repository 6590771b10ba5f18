"""Miniature files in the published formats of NYU Depth v2 and ZJU-L5, written in tmp_path.

Each writer returns what it wrote (images, depths, zones) as the reader should see it, so tests
compare the ingested dataset against the source and not against the reader's own output.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

H, W = 480, 640


@dataclass
class Written:
    """What a writer put into its files, in image order (H, W)."""

    images: npt.NDArray[np.uint8]
    """(N, 480, 640, 3)."""
    depths_m: npt.NDArray[np.float32]
    """(N, 480, 640)."""
    extra: dict[str, npt.NDArray[np.generic]]


def scene_depth(index: int) -> npt.NDArray[np.float32]:
    """Return a (480, 640) depth: a slanted wall, a nearer box, and a few holes (0)."""
    yy, xx = np.mgrid[0:H, 0:W]
    depth = (1.5 + 0.003 * xx + 0.002 * yy + 0.25 * index).astype(np.float32)
    depth[100:220, 300:420] = 0.9 + 0.1 * index
    depth[::37, ::41] = 0.0
    return depth


def scene_image(index: int) -> npt.NDArray[np.uint8]:
    """Return a (480, 640, 3) image with texture (seeded by the index)."""
    rng = np.random.default_rng(index)
    yy, xx = np.mgrid[0:H, 0:W]
    base = np.stack([(xx * 255) // W, (yy * 255) // H, (xx + yy) % 256], axis=-1)
    return np.clip(base + rng.integers(-20, 20, (H, W, 3)), 0, 255).astype(np.uint8)


def write_nyu_mat(path: Path, n: int = 3, depth_m: float | None = None) -> Written:
    """Write a labelled-set .mat as MATLAB v7.3 does: HDF5 after a 512-byte header, arrays with
    MATLAB's axes reversed (images (N, 3, 640, 480) uint8, depths (N, 640, 480) float32).
    With `depth_m` every depth is that constant (a flat wall facing the camera)."""
    import h5py

    images = np.stack([scene_image(i) for i in range(n)])
    depths = np.stack([scene_depth(i) for i in range(n)])
    if depth_m is not None:
        depths[:] = depth_m
    with h5py.File(path, "w", userblock_size=512) as f:
        f["images"] = images.transpose(0, 3, 2, 1)
        f["depths"] = depths.transpose(0, 2, 1)
        f["labels"] = np.zeros((n, W, H), np.uint16)
    with path.open("r+b") as f:  # MATLAB's text header in the user block
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 .")
    return Written(images, depths, {})


def _netpbm(path: Path, pixels: npt.NDArray[np.generic], magic: bytes, maxval: int) -> None:
    height, width = pixels.shape[:2]
    path.write_bytes(
        magic + b"\n# kinect\n" + f"{width} {height}\n{maxval}\n".encode() + pixels.tobytes()
    )


def raw_value(depth_m: npt.NDArray[np.float32]) -> npt.NDArray[np.uint16]:
    """Return the Kinect raw values whose toolbox conversion is nearest `depth_m` (0: 2047)."""
    with np.errstate(divide="ignore"):
        raw = np.where(depth_m > 0, np.round(1092.5 - 351.3 / depth_m), 2047)
    return raw.astype(np.uint16)


def write_nyu_raw(folder: Path, n: int = 7, hz: float = 30.0) -> Written:
    """Write a raw scene folder: r-<s>-<n>.ppm RGB and d-<s>-<n>.pgm Kinect frames (16 bit,
    little-endian bytes as the Kinect driver wrote them), the depth 4 ms before each image."""
    folder.mkdir(parents=True)
    images, depths, stamps = [], [], []
    for i in range(n):
        t_rgb = 1294439283.0 + i / hz
        image, depth = scene_image(i), scene_depth(i)
        raw = raw_value(depth)
        _netpbm(folder / f"r-{t_rgb:.6f}-{1000 + i}.ppm", image, b"P6", 255)
        _netpbm(folder / f"d-{t_rgb - 0.004:.6f}-{2000 + i}.pgm", raw.astype("<u2"), b"P5", 65535)
        (folder / f"a-{t_rgb:.6f}-{3000 + i}.dump").write_bytes(b"\0" * 16)
        images.append(image)
        depths.append((351.3 / (1092.5 - raw.astype(np.float64))).clip(0, 10).astype(np.float32))
        stamps.append(round(t_rgb * 1e6) * 1000)
    (folder / "INDEX.txt").write_text("")
    return Written(np.stack(images), np.stack(depths), {"stamp_ns": np.asarray(stamps)})


def zjul5_boxes() -> npt.NDArray[np.float64]:
    """Return (64, 4) [y0, x0, y1, x1] rectangles: 8x8 zones of 40 px from (80, 160)."""
    rows, cols = np.mgrid[0:8, 0:8]
    y0, x0 = 80 + 40 * rows.reshape(-1), 160 + 40 * cols.reshape(-1)
    return np.stack([y0, x0, y0 + 40, x0 + 40], axis=1).astype(np.float64)


def write_zjul5(folder: Path, n: int = 2) -> Written:
    """Write a ZJU-L5 folder: data.json {"test": [...]} and one .h5 per frame (rgb, depth,
    hist_data (64, 2) mean and sigma, fr (64, 4), mask (64,))."""
    import h5py

    folder.mkdir(parents=True)
    entries, images, depths, means, masks = [], [], [], [], []
    for i in range(n):
        name = f"scene_{i % 2}/{i:05d}.h5"
        (folder / name).parent.mkdir(exist_ok=True)
        image, depth = scene_image(10 + i), scene_depth(i)
        mean = (1.0 + 0.01 * np.arange(64) + 0.5 * i).astype(np.float32)
        mask = np.ones(64, bool)
        mask[[3, 17 + i]] = False
        with h5py.File(folder / name, "w") as f:
            f["rgb"] = image
            f["depth"] = depth
            f["hist_data"] = np.stack([mean, np.full(64, 0.05, np.float32)], axis=1)
            f["fr"] = zjul5_boxes()
            f["mask"] = mask
        entries.append({"filename": name})
        images.append(image)
        depths.append(depth)
        means.append(mean)
        masks.append(mask)
    (folder / "data.json").write_text(json.dumps({"test": entries}))
    return Written(
        np.stack(images), np.stack(depths), {"mean": np.stack(means), "mask": np.stack(masks)}
    )


def truncate(path: Path, keep: float = 0.5) -> None:
    """Cut a file to `keep` of its length (a download that stopped)."""
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def tree(path: Path) -> list[str]:
    """Return every path under a folder (to see that a failed ingest left nothing)."""
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))
