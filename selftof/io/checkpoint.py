"""Checkpoint files: one self-describing file per save, written atomically, loaded safely.

A checkpoint is a `torch.save`d dict of plain data (tensors, numbers, strings, lists, dicts) and is
always loaded with `torch.load(weights_only=True)`: it never unpickles code objects, so a file from
elsewhere cannot run code. It carries its own format name and version, the selftof version that
wrote it, the full resolved config, the step and epoch, and the state dicts.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from selftof._version import __version__
from selftof.errors import CheckpointError
from selftof.io.outputs import atomic_file

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_FORMAT_VERSION",
    "file_sha256",
    "load_checkpoint",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "selftof-checkpoint"
CHECKPOINT_FORMAT_VERSION = 1
_ZIP_MAGIC = b"PK\x03\x04"
"""The first bytes of what `torch.save` writes (a zip archive)."""


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Return the hex SHA-256 of a file, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_checkpoint(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    """Write `payload` plus the format header to `path` atomically (temp file, fsync, rename),
    with the user's umask mode."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "selftof_version": __version__,
        **payload,
    }
    with atomic_file(path, "wb", fsync=True) as f:
        torch.save(data, f)
    return path


def load_checkpoint(
    path: str | os.PathLike[str], map_location: Any = "cpu", mmap: bool = False
) -> dict[str, Any]:
    """Load and validate a checkpoint written by `save_checkpoint`.

    `mmap` maps the tensors from the file instead of reading them: cheap when only the config
    or a few tensors are wanted.
    """
    import pickle

    import torch

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        with path.open("rb") as f:
            head = f.read(len(_ZIP_MAGIC))
    except OSError as err:
        raise CheckpointError(f"cannot read {path}: {err.strerror or err}") from err
    if head != _ZIP_MAGIC:
        # torch.save writes a zip archive; anything else (a log, a text file) is not ours, and
        # torch's unpickler fails on it in arbitrary ways (KeyError, UnicodeDecodeError, ...).
        raise CheckpointError(f"{path} is not a readable selftof checkpoint (not a torch file)")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True, mmap=mmap)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(f"{path} is not a readable selftof checkpoint ({first})") from err
    except Exception as err:  # a damaged archive fails in the unpickler in many ways
        raise CheckpointError(
            f"{path} is not a readable selftof checkpoint ({type(err).__name__})"
        ) from err
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not a selftof checkpoint")
    version = data.get("format_version")
    if version != CHECKPOINT_FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format version {version}, this selftof "
            f"({__version__}) reads version {CHECKPOINT_FORMAT_VERSION}"
        )
    return data
