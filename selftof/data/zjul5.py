"""DELTAR's ZJU-L5 recordings (a real VL53L5CX beside an RGB camera, with ground truth).

As DELTAR's loader reads them (`src/dataloader/zjuL5.py: DataLoadPreprocess` of
github.com/zju3dv/deltar): a folder with `data.json`, `{"test": [{"filename": "<scene>/<n>.h5"},
...]}` (other lists, e.g. `train`, the same way), and one HDF5 file per frame holding

| key | shape, dtype | what |
| --- | --- | --- |
| `rgb` | (480, 640, 3) uint8 | the camera image |
| `depth` | (480, 640) float | ground-truth depth in metres (0 or less: none) |
| `hist_data` | (64, 2) float | per zone, the sensor's distribution: mean and sigma in metres |
| `fr` | (64, 4) float | per zone, its pixel rectangle [y0, x0, y1, x1] (the loader's `rect_data`) |
| `mask` | (64,) bool | zones that report a target |

The sensor itself picks each zone's histogram peak and reports its mean and sigma (the L5 exposes
no raw counts), so the zones are the recorded mean where `mask` is set: the same dominant-peak
statistics that `selftof.geometry.tof_histogram` simulates for NYU. The rectangles become the
`boxes` layout (`selftof.data.layout`), so the image is cropped to the zones' bounding box and
resized to the model input. Intrinsics: DELTAR's `K_list` (611.2, 609.6, 323.4, 244.9) at
640x480. The paper protocol is DELTAR's `evaluate.py` (`selftof.evaluation.protocol`), on the
full 640x480 ground truth, of which the model input covers the zones' box.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from selftof.data.config import IngestConfig, LayoutConfig
from selftof.data.imported import ZONE_GRID, ImportConfig, ImportedFrame, ImportPlan
from selftof.data.layout import ZoneLayout, make_layout
from selftof.errors import InputError, UsageError
from selftof.types import Intrinsics

__all__ = ["ZJUL5_INTRINSICS", "plan_zjul5", "read_split_file"]

ZJUL5_INTRINSICS = Intrinsics(611.2, 609.6, 323.4, 244.9, 640, 480)
"""DELTAR's ZJU-L5 camera (`K_list` of its loader)."""
_SIZE = (480, 640)
_ZONES = ZONE_GRID[0] * ZONE_GRID[1]


def read_split_file(folder: Path) -> dict[str, list[str]]:
    """Return the frame files of each list of `data.json` (e.g. `test`), in order."""
    path = folder / "data.json"
    form = '{"test": [{"filename": "scene/00000.h5"}, ...]}'
    try:
        data = json.loads(path.read_text())
    except OSError as err:
        raise InputError(f"cannot read {path}: {err.strerror or err}") from err
    except ValueError as err:
        raise InputError(f"{path} is not JSON ({err}); ZJU-L5's split file is {form}") from err
    if not isinstance(data, dict) or not data:
        raise InputError(f"{path}: ZJU-L5's split file is {form}")
    out: dict[str, list[str]] = {}
    for name, entries in data.items():
        if not isinstance(entries, list) or not all(
            isinstance(e, dict) and isinstance(e.get("filename"), str) for e in entries
        ):
            raise InputError(f'{path}: list {name!r} must hold {{"filename": ...}} entries')
        out[str(name)] = [e["filename"] for e in entries]
    return out


def _read(path: Path) -> dict[str, npt.NDArray[Any]]:
    """Read and check one frame file; a truncated or malformed one is an InputError."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            missing = [k for k in ("rgb", "depth", "hist_data", "fr", "mask") if k not in f]
            if missing:
                raise InputError(f"{path}: not a ZJU-L5 frame (no {', '.join(missing)})")
            data = {k: np.asarray(f[k][()]) for k in ("rgb", "depth", "hist_data", "fr", "mask")}
    except OSError as err:
        raise InputError(
            f"{path}: cannot read the ZJU-L5 frame: the file is truncated or malformed ({err})"
        ) from err
    expected = {
        "rgb": (*_SIZE, 3),
        "depth": _SIZE,
        "hist_data": (_ZONES, 2),
        "fr": (_ZONES, 4),
        "mask": (_ZONES,),
    }
    for key, shape in expected.items():
        if data[key].shape != shape:
            raise InputError(f"{path}: {key} is {data[key].shape}, a ZJU-L5 frame has {shape}")
    if data["rgb"].dtype != np.uint8:
        raise InputError(f"{path}: rgb must be uint8, got {data['rgb'].dtype}")
    if not all(np.isfinite(data[k]).all() for k in ("hist_data", "fr")):
        raise InputError(f"{path}: hist_data and fr must be finite numbers")
    return data


def _region_px(layout: ZoneLayout) -> list[int]:
    """Return the zones' box in whole ground-truth pixels (x0, y0, x1, y1), end exclusive."""
    r = layout.region
    return [
        round(r.x0),
        round(r.y0),
        round(r.x0) + max(1, round(r.width)),
        round(r.y0) + max(1, round(r.height)),
    ]


def plan_zjul5(path: Path, cfg: IngestConfig, imports: ImportConfig) -> ImportPlan:
    """Open a ZJU-L5 folder: its split file, the zone boxes of its first frame, its camera."""
    try:
        import h5py  # noqa: F401  (checked here, used by _read)
    except ImportError as err:
        raise UsageError("reading ZJU-L5 needs h5py: pip install 'selftof[datasets]'") from err
    if cfg.layout.kind != "fov" or cfg.layout.transpose or cfg.layout.flip_x or cfg.layout.flip_y:
        raise UsageError("ZJU-L5 frames carry their zone boxes: leave --layout and the flips out")
    lists = read_split_file(path)
    if imports.test_split:
        if "test" not in lists:
            raise InputError(f"{path / 'data.json'} has no test list")
        lists = {"test": lists["test"]}
    entries = [(name, file) for name, files in lists.items() for file in files]
    if not entries:
        raise InputError(f"{path / 'data.json'} lists no frame")
    first = _read(path / entries[0][1])
    boxes = first["fr"].astype(np.float64).reshape(*ZONE_GRID, 4)
    layout_cfg = LayoutConfig(kind="boxes", width=cfg.layout.width, height=cfg.layout.height)
    layout = make_layout(layout_cfg, ZJUL5_INTRINSICS, ZONE_GRID, boxes=boxes)
    k_model = layout.intrinsics(ZJUL5_INTRINSICS)
    region = _region_px(layout)
    scenes = sorted({file.rsplit("/", 1)[0] if "/" in file else "" for _, file in entries})
    scene_id = {s: i for i, s in enumerate(scenes)}
    r = layout.region
    layout_record = {
        "region_px": [r.x0, r.y0, r.width, r.height],
        "valid_box_px": list(layout.valid_box(_SIZE[1], _SIZE[0])),
        "tof_fov_deg": None,
        "tof_grid": list(ZONE_GRID),
        "kind": "boxes (the frames' fr)",
    }

    def frames() -> Iterator[ImportedFrame]:
        for index, (_, file) in enumerate(entries):
            frame_path = path / file
            data = first if index == 0 else _read(frame_path)
            if not np.allclose(data["fr"], first["fr"], atol=0.5):
                raise InputError(
                    f"{frame_path}: its zone rectangles differ from {entries[0][1]}'s; a dataset "
                    "holds one zone layout"
                )
            raw = np.asarray(data["depth"], np.float64)
            depth = np.where(np.isfinite(raw) & (raw > 0), raw, 0.0).astype(np.float32)
            mean = data["hist_data"][:, 0].astype(np.float32)
            sigma = data["hist_data"][:, 1].astype(np.float32)
            valid = data["mask"].astype(bool) & (mean > 0)
            zones = (
                layout.arrange(np.where(valid, mean, 0.0).astype(np.float32).reshape(ZONE_GRID)),
                layout.arrange(np.where(valid, sigma, 0.0).astype(np.float32).reshape(ZONE_GRID)),
                layout.arrange(valid.reshape(ZONE_GRID)),
            )
            scene = file.rsplit("/", 1)[0] if "/" in file else ""
            yield ImportedFrame(
                image_rgb=layout.image(np.ascontiguousarray(data["rgb"])),
                source_index=index,
                sequence=scene_id[scene],
                stamp_ns=index,
                gt_depth_m=layout.depth(depth),
                eval_depth_m=depth,
                zones=zones,
            )

    counts = {name: len(files) for name, files in lists.items()}
    protocol = {
        "name": "zjul5",
        "eval_size": list(_SIZE),
        "region_px": region,
        "offset_px": [0, 0],
    }
    if not math.isclose(r.width / r.height, cfg.layout.width / cfg.layout.height, rel_tol=0.2):
        # The model input stretches the zones' box: fine for the zones, said so for the user.
        layout_record["note"] = "the model input's aspect differs from the zones' box by > 20 %"
    return ImportPlan(
        path,
        "zju-l5",
        ZJUL5_INTRINSICS,
        k_model,
        layout_record,
        len(entries),
        frames,
        protocol=protocol,
        info={"lists": counts, "scenes": scenes},
    )
