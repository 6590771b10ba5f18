"""Simulated logs in every form `selftof simulate` writes ingest to matching datasets."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from selftof.data.config import IngestConfig, TripletConfig
from selftof.data.ingest import ingest_logs
from selftof.sim import config as sim_config
from selftof.sim import session

WIDTH, HEIGHT, F = 128, 96, 110.0


def _simulate(tmp_path: Path, log_format: str, image: str, tof: str) -> Path:
    suffix = {"mcap": ".mcap", "ros1": ".bag", "sqlite3": ""}[log_format]
    cfg = sim_config.SimConfig(
        frames=40,
        camera=sim_config.CameraConfig(width=WIDTH, height=HEIGHT, fx=F, fy=F),
        tof=sim_config.ToFConfig(rays_across=128),
        image_format=image,
        tof_format=tof,
        log_format=log_format,
    )
    path = tmp_path / f"sim{suffix}"
    # Every format is written by selftof's own writers over hard dependencies (mcap, rosbags):
    # a failure here is a bug to see, not a reason to skip.
    session.simulate_session(cfg, path)
    return path


@pytest.mark.parametrize(
    ("log_format", "image", "tof"),
    [
        ("mcap", "raw", "zones"),
        ("mcap", "jpeg", "image"),
        ("sqlite3", "jpeg", "image"),
        ("ros1", "jpeg", "zones"),
        ("ros1", "raw", "image"),
    ],
)
def test_simulated_log_ingests(tmp_path: Path, log_format: str, image: str, tof: str) -> None:
    from selftof.io.decode import decode_tof
    from selftof.io.reader import open_log

    log = _simulate(tmp_path, log_format, image, tof)
    cfg = IngestConfig(triplets=TripletConfig(stride=2, val_fraction=0.2))
    summary = ingest_logs([log], tmp_path / "ds", cfg)
    ds = tmp_path / "ds"
    assert summary.frames == 40 and summary.triplets > 0
    assert summary.logs[0].topics["gt"] is not None

    # Zone means are the log's own ToF values, frame by frame.
    with open_log(log) as reader:
        (topic,) = [summary.logs[0].topics["tof"]]
        assert topic is not None
        source = {
            f.stamp_ns: f
            for f in (decode_tof(m, frozenset({5, 9}), 4.0) for m in reader.messages([topic]))
        }
    stamps = np.load(ds / "stamp_ns.npy")
    offsets = np.load(ds / "tof_offset_ns.npy")
    depth = np.load(ds / "tof_depth_m.npy")
    valid = np.load(ds / "tof_valid.npy")
    paired = 0
    for row in range(len(stamps)):
        frame = source.get(int(stamps[row] + offsets[row]))
        if frame is None:  # an unpaired frame: no ToF stamp at offset 0
            continue
        np.testing.assert_array_equal(valid[row], frame.valid)
        np.testing.assert_allclose(depth[row], frame.depth_m, atol=1e-6)
        paired += 1
    assert paired >= 35

    # Intrinsics of the crop: the 45-degree square centred on the image centre fills 256x256.
    f = 128 / math.tan(math.radians(22.5))
    np.testing.assert_allclose(
        np.load(ds / "K.npy")[0], [[f, 0, 127.5], [0, f, 127.5], [0, 0, 1]], atol=1e-3
    )
    gt = np.load(ds / "gt_depth_m.npy", mmap_mode="r")
    assert gt.shape == (40, 256, 256) and float(gt.max()) > 0
