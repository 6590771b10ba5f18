"""The dataset folder: growing arrays, atomic commit, manifest checks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from selftof.data.store import FORMAT_VERSION, DatasetWriter, read_manifest
from selftof.errors import DatasetError, UsageError


def test_growing_array_is_a_plain_npy(tmp_path: Path) -> None:
    with DatasetWriter(tmp_path / "ds") as writer:
        images = writer.growing("images", (2, 3, 3), np.uint8)
        for i in range(5):
            images.append(np.full((2, 3, 3), i, np.uint8))
        images.append(np.zeros((2, 2, 3, 3), np.uint8))
        np.testing.assert_array_equal(images.view()[:5, 0, 0, 0], np.arange(5))
        writer.save("stamps", np.arange(7))
        writer.commit({"frames": 7})
    back = np.load(tmp_path / "ds" / "images.npy", mmap_mode="r")
    assert back.shape == (7, 2, 3, 3) and back[4].max() == 4
    manifest = read_manifest(tmp_path / "ds")
    assert manifest["arrays"]["images"] == {"shape": [7, 2, 3, 3], "dtype": "|u1"}
    assert manifest["version"] == FORMAT_VERSION


def test_nothing_is_left_without_commit(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), DatasetWriter(tmp_path / "ds") as writer:
        writer.growing("images", (1,), np.uint8).append(np.zeros(1, np.uint8))
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_replacing_needs_force(tmp_path: Path) -> None:
    with DatasetWriter(tmp_path / "ds") as writer:
        writer.commit({"n": 1})
    with pytest.raises(UsageError, match="--force"), DatasetWriter(tmp_path / "ds"):
        pass
    with DatasetWriter(tmp_path / "ds", force=True) as writer:
        writer.commit({"n": 2})
    assert read_manifest(tmp_path / "ds")["n"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_manifest_checks(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not a dataset folder"):
        read_manifest(tmp_path / "nothing")
    (tmp_path / "half").mkdir()
    with pytest.raises(DatasetError, match="did not finish"):
        read_manifest(tmp_path / "half")
    (tmp_path / "half" / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(DatasetError, match="another format"):
        read_manifest(tmp_path / "half")
    (tmp_path / "half" / "manifest.json").write_text(
        json.dumps({"format": "selftof-dataset", "version": FORMAT_VERSION + 1})
    )
    with pytest.raises(DatasetError, match="ingest the logs again"):
        read_manifest(tmp_path / "half")
