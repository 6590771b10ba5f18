"""Checkpoint files."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from selftof import __version__
from selftof.errors import CheckpointError
from selftof.io.checkpoint import file_sha256, load_checkpoint, save_checkpoint


def test_round_trip(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "a.pt", {"step": 3, "state": {"w": torch.ones(2)}})
    data = load_checkpoint(path)
    assert data["step"] == 3 and data["selftof_version"] == __version__
    assert torch.equal(data["state"]["w"], torch.ones(2))
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert len(file_sha256(path)) == 64


class Evil:
    """A class a malicious checkpoint could carry; loading must not unpickle it."""


def test_code_objects_are_never_unpickled(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    torch.save({"format": "selftof-checkpoint", "format_version": 1, "x": Evil()}, path)
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(path)


def test_other_version_and_garbage_are_refused(tmp_path: Path) -> None:
    old = tmp_path / "old.pt"
    torch.save({"format": "selftof-checkpoint", "format_version": 99}, old)
    with pytest.raises(CheckpointError, match="format version 99"):
        load_checkpoint(old)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError):
        load_checkpoint(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(1)}, other)
    with pytest.raises(CheckpointError, match="not a selftof checkpoint"):
        load_checkpoint(other)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_mmap_reads_the_same_checkpoint(tmp_path: Path) -> None:
    path = save_checkpoint(
        tmp_path / "a.pt", {"config": {"x": 1}, "state": {"w": torch.arange(4.0)}}
    )
    data = load_checkpoint(path, mmap=True)
    assert data["config"] == {"x": 1} and torch.equal(data["state"]["w"], torch.arange(4.0))
    (tmp_path / "junk.pt").write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(tmp_path / "junk.pt", mmap=True)
