"""NYU Depth v2 readers: the labelled `.mat` file and the raw video scene folders.

Labelled set (`nyu_depth_v2_labeled.mat`, https://cs.nyu.edu/~silberman/datasets/): MATLAB
v7.3, which is HDF5 with a 512-byte header. MATLAB stores arrays column-major and HDF5 row-major,
so h5py sees every array with its axes reversed: MATLAB's `images` (480 x 640 x 3 x 1449 uint8)
reads as (1449, 3, 640, 480) and `depths` (480 x 640 x 1449, metres, in-painted) as
(1449, 640, 480); image i is `images[i].transpose(2, 1, 0)`, depth i is `depths[i].T`.

Raw set: one folder per scene with `r-<seconds>-<n>.ppm` RGB frames (binary PPM, 640x480) and
`d-<seconds>-<n>.pgm` Kinect frames (binary 16-bit PGM whose two bytes per pixel are
little-endian, against the PGM rule: the toolbox's `swapbytes`), plus accelerometer dumps.
As the toolbox's `get_synched_frames.m`, each depth frame is paired with the RGB frame nearest in
time; the raw value becomes metres as its `depth_rel2depth_abs.m` says: 351.3 / (1092.5 - raw),
clipped to [0, 10]. The toolbox's projection of the depth onto the RGB camera is not applied (so
raw frames carry no ground truth; their zones are simulated from the unprojected depth).

Both go through the SelfToF code's steps (`datasets/nyu_dataset.py: NYUDataset`): a 16 px border
off the 640x480 image and depth (608x448), the image resized to the model input by PIL's
antialiasing (Lanczos) filter, the depth by PyTorch-style nearest sampling, and the 8x8 zones
simulated on that model-size depth (`MonoDataset.get_tof_depth`). Intrinsics: the toolbox's
`camera_params.m` RGB camera, as SelfToF's `NYUDataset.K`.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from selftof.data.config import IngestConfig
from selftof.data.imported import ImportConfig, ImportedFrame, ImportPlan
from selftof.data.sync import pair_nearest
from selftof.errors import InputError, UsageError
from selftof.geometry.sampling import nearest_index
from selftof.types import Intrinsics

__all__ = [
    "EDGE_CROP_PX",
    "NYU_INTRINSICS",
    "NYU_SIZE",
    "nyu_test_indices",
    "plan_labelled",
    "plan_raw",
    "raw_depth_m",
    "read_netpbm",
]

NYU_SIZE = (640, 480)
"""(width, height) of NYU's images."""
NYU_INTRINSICS = Intrinsics(
    5.1885790117450188e02,
    5.1946961112127485e02,
    3.2558244941119034e02,
    2.5373616633400465e02,
    640,
    480,
)
"""The RGB camera of the NYU toolbox's camera_params.m."""
LABELLED_FRAMES = 1449
"""Images of the labelled set, which the official split indexes."""
# depth_rel2depth_abs.m of the NYU toolbox.
_RAW_PARAM1 = 351.3
_RAW_PARAM2 = 1092.5
_RAW_MAX_DEPTH_M = 10.0
EDGE_CROP_PX = 16
"""Border taken off every side of the 640x480 images and depths (SelfToF's
`NYUDataset.edge_crop`; NYU's labelled images have a white undistortion border)."""
_RAW_NAME = re.compile(r"^([rd])-(\d+)\.(\d+)-(\d+)\.(ppm|pgm)$")


def nyu_test_indices() -> npt.NDArray[np.int64]:
    """Return the official test split, 0-based indices into the 1449 labelled images, in order."""
    text = resources.files("selftof.data").joinpath("nyu_test_split.txt").read_text()
    ones = [int(line) for line in text.splitlines() if line.strip() and not line.startswith("#")]
    return np.asarray(ones, np.int64) - 1


def _model_frame(
    rgb: npt.NDArray[np.uint8], depth_m: npt.NDArray[np.float32], width: int, height: int
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Return (model image, model depth, cropped depth) of a 640x480 frame, as SelfToF does."""
    from PIL import Image

    c = EDGE_CROP_PX
    rgb_c = np.ascontiguousarray(rgb[c:-c, c:-c])
    depth_c = np.ascontiguousarray(depth_m[c:-c, c:-c], np.float32)
    image = np.asarray(
        Image.fromarray(rgb_c).resize((width, height), Image.Resampling.LANCZOS), np.uint8
    )
    rows = nearest_index(height, depth_c.shape[0])
    cols = nearest_index(width, depth_c.shape[1])
    return image, np.ascontiguousarray(depth_c[rows[:, None], cols[None, :]]), depth_c


def _geometry(cfg: IngestConfig, kind: str) -> tuple[Intrinsics, Intrinsics, dict[str, Any]]:
    """Return source and model intrinsics and the layout record of NYU's full-image zones."""
    if cfg.layout.kind != "full":
        raise UsageError(
            f"NYU Depth v2 ({kind}): zones tile the whole image as in the paper; pass --layout full"
        )
    if cfg.layout.transpose or cfg.layout.flip_x or cfg.layout.flip_y:
        raise UsageError("NYU Depth v2: simulated zones are in image order; no zone flips")
    c = EDGE_CROP_PX
    width, height = NYU_SIZE[0] - 2 * c, NYU_SIZE[1] - 2 * c
    k_source = NYU_INTRINSICS.crop(c, c, width, height)
    k_model = k_source.resize(cfg.layout.width, cfg.layout.height)
    layout = {
        "region_px": [float(c), float(c), float(width), float(height)],
        "valid_box_px": [0, 0, cfg.layout.width, cfg.layout.height],
        "tof_fov_deg": None,
        "tof_grid": [8, 8],
        "kind": "full (simulated zones)",
    }
    return k_source, k_model, layout


def _require_extra() -> None:
    """Refuse, with the command that fixes it, when the datasets extra is not installed."""
    try:
        import h5py  # noqa: F401
        import PIL  # noqa: F401
    except ImportError as err:
        raise UsageError(
            f"reading NYU Depth v2 needs h5py and Pillow ({err.name} is missing): "
            "pip install 'selftof[datasets]'"
        ) from err


def _protocol(width: int, height: int) -> dict[str, Any]:
    """Return the manifest's protocol record: SelfToF's, on the 608x448 cropped ground truth."""
    return {
        "name": "nyu",
        "eval_size": [height, width],
        "region_px": [0, 0, width, height],
        "offset_px": [EDGE_CROP_PX, EDGE_CROP_PX],
    }


def _read_error(path: Path, what: str, err: Exception) -> InputError:
    return InputError(f"{path}: cannot read {what}: the file is truncated or malformed ({err})")


def plan_labelled(path: Path, cfg: IngestConfig, imports: ImportConfig) -> ImportPlan:
    """Open NYU's labelled `.mat` (HDF5) and check its `images` and `depths` arrays."""
    _require_extra()
    import h5py

    k_source, k_model, layout = _geometry(cfg, "labelled")
    try:
        with h5py.File(path, "r") as f:
            missing = [k for k in ("images", "depths") if k not in f]
            if missing:
                raise InputError(
                    f"{path}: not NYU Depth v2's labelled file (no {', '.join(missing)} array)"
                )
            images, depths = f["images"], f["depths"]
            shape_i, shape_d = tuple(images.shape), tuple(depths.shape)
            dtype_i = images.dtype
    except OSError as err:
        raise InputError(
            f"{path}: not a readable MATLAB v7.3 (HDF5) file, or truncated ({err})"
        ) from err
    n = shape_i[0] if shape_i else 0
    if (
        len(shape_i) != 4
        or shape_i[1:] != (3, NYU_SIZE[0], NYU_SIZE[1])
        or shape_d != (n, NYU_SIZE[0], NYU_SIZE[1])
        or dtype_i != np.uint8
    ):
        raise InputError(
            f"{path}: images must read (N, 3, 640, 480) uint8 and depths (N, 640, 480) (MATLAB's "
            f"480 x 640 x 3 x N reversed), got {shape_i} {dtype_i} and {shape_d}"
        )
    if imports.test_split:
        if n != LABELLED_FRAMES:
            raise InputError(
                f"{path}: the official test split indexes the {LABELLED_FRAMES} labelled images; "
                f"this file has {n}"
            )
        indices = nyu_test_indices()
    else:
        indices = np.arange(n, dtype=np.int64)
    width, height = cfg.layout.width, cfg.layout.height

    def frames() -> Iterator[ImportedFrame]:
        with h5py.File(path, "r") as f:
            images, depths = f["images"], f["depths"]
            for index in indices:
                i = int(index)
                try:
                    rgb = np.ascontiguousarray(np.asarray(images[i], np.uint8).transpose(2, 1, 0))
                    depth = np.ascontiguousarray(np.asarray(depths[i], np.float32).T)
                except (OSError, ValueError, KeyError) as err:
                    raise _read_error(path, f"image {i}", err) from err
                depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
                image, model_depth, eval_depth = _model_frame(rgb, depth, width, height)
                yield ImportedFrame(
                    image_rgb=image,
                    source_index=i,
                    sequence=0,
                    stamp_ns=i,
                    gt_depth_m=model_depth,
                    eval_depth_m=eval_depth,
                    sim_depth_m=model_depth,
                )

    info = {
        "split": "official test (nyu_test_split.txt, splits.mat testNdxs)"
        if imports.test_split
        else "all labelled images",
    }
    return ImportPlan(
        path,
        "nyu-labelled",
        k_source,
        k_model,
        layout,
        len(indices),
        frames,
        protocol=_protocol(k_source.width, k_source.height),
        info=info,
    )


def read_netpbm(path: Path) -> npt.NDArray[Any]:
    """Read a binary PPM (P6, 8 bit) as (H, W, 3) uint8 or PGM (P5, 8 or 16 bit) as (H, W).

    16-bit samples are returned as the file's bytes read big-endian (the Netpbm rule).
    """
    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputError(f"cannot read {path}: {err.strerror or err}") from err
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            end = data.find(b"\n", pos)
            pos = len(data) if end < 0 else end + 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise InputError(f"{path}: not a binary PPM/PGM file (header ends early)")
        tokens.append(data[start:pos])
    pos += 1  # the single whitespace byte after the maximum value
    magic = tokens[0]
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError as err:
        raise InputError(f"{path}: not a binary PPM/PGM file (bad header)") from err
    if magic not in (b"P5", b"P6") or width < 1 or height < 1 or not 0 < maxval < 65536:
        raise InputError(f"{path}: not a binary PPM (P6) or PGM (P5) file")
    channels = 3 if magic == b"P6" else 1
    dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
    size = width * height * channels * dtype.itemsize
    if len(data) - pos < size:
        raise InputError(
            f"{path}: truncated: {len(data) - pos} bytes of pixels, {width}x{height} needs {size}"
        )
    pixels = np.frombuffer(data, dtype, width * height * channels, pos)
    shape = (height, width, 3) if channels == 3 else (height, width)
    return pixels.reshape(shape).astype(dtype.newbyteorder("="))


def raw_depth_m(raw_pgm: npt.NDArray[np.uint16]) -> npt.NDArray[np.float32]:
    """Return metres of a raw Kinect frame as read by `read_netpbm` (bytes swapped, then the
    toolbox's 351.3 / (1092.5 - raw), clipped to [0, 10]; 0 is no reading)."""
    raw = raw_pgm.astype(np.uint16).byteswap().astype(np.float64)
    with np.errstate(divide="ignore"):
        depth = _RAW_PARAM1 / (_RAW_PARAM2 - raw)
    depth = np.where(np.isfinite(depth), depth, _RAW_MAX_DEPTH_M)
    return np.clip(depth, 0.0, _RAW_MAX_DEPTH_M).astype(np.float32)


def _raw_frames(folder: Path) -> list[tuple[Path, Path, int]]:
    """Return (rgb file, depth file, rgb stamp ns) of a scene folder, synchronised by time."""
    rgb: list[tuple[int, Path]] = []
    depth: list[tuple[int, Path]] = []
    for f in folder.iterdir():
        m = _RAW_NAME.match(f.name)
        if m is None:
            continue
        stamp = int(m.group(2)) * 1_000_000_000 + int(m.group(3).ljust(9, "0")[:9])
        (rgb if m.group(1) == "r" else depth).append((stamp, f))
    if not rgb or not depth:
        raise InputError(f"{folder}: an NYU raw scene folder needs r-*.ppm and d-*.pgm frames")
    rgb.sort()
    depth.sort()
    rgb_ns = np.asarray([s for s, _ in rgb], np.int64)
    depth_ns = np.asarray([s for s, _ in depth], np.int64)
    # get_synched_frames.m: every depth frame takes the RGB frame nearest in time.
    pair = pair_nearest(depth_ns, rgb_ns, np.iinfo(np.int64).max // 4)
    return [(rgb[int(j)][1], depth[i][1], int(rgb_ns[int(j)])) for i, j in enumerate(pair)]


def plan_raw(path: Path, cfg: IngestConfig, imports: ImportConfig) -> ImportPlan:
    """Open a raw scene folder (or a folder of scene folders) and synchronise its frames."""
    del imports  # the zones' settings apply when the writer simulates them
    _require_extra()
    k_source, k_model, layout = _geometry(cfg, "raw")
    if any(path.glob("r-*.ppm")):
        scenes = [path]
    else:
        scenes = sorted(q for q in path.iterdir() if q.is_dir() and any(q.glob("r-*.ppm")))
    synced = [_raw_frames(scene) for scene in scenes]
    width, height = cfg.layout.width, cfg.layout.height

    def frames() -> Iterator[ImportedFrame]:
        index = 0
        for seq, pairs in enumerate(synced):
            for rgb_file, depth_file, stamp in pairs:
                rgb = read_netpbm(rgb_file)
                raw = read_netpbm(depth_file)
                if rgb.shape != (NYU_SIZE[1], NYU_SIZE[0], 3) or raw.shape != (
                    NYU_SIZE[1],
                    NYU_SIZE[0],
                ):
                    raise InputError(
                        f"{rgb_file.parent}: NYU raw frames are 640x480, got {rgb.shape} and "
                        f"{raw.shape} ({rgb_file.name}, {depth_file.name})"
                    )
                if raw.dtype != np.uint16:
                    raise InputError(f"{depth_file}: a Kinect frame is a 16-bit PGM")
                image, model_depth, _ = _model_frame(
                    rgb.astype(np.uint8), raw_depth_m(raw), width, height
                )
                yield ImportedFrame(
                    image_rgb=image,
                    source_index=index,
                    sequence=seq,
                    stamp_ns=stamp,
                    sim_depth_m=model_depth,
                )
                index += 1

    info = {"scenes": [str(s.relative_to(path)) if s != path else "." for s in scenes]}
    return ImportPlan(
        path,
        "nyu-raw",
        k_source,
        k_model,
        layout,
        sum(len(s) for s in synced),
        frames,
        video=True,
        info=info,
    )
