"""The dataset on disk: a folder of .npy arrays and a manifest, written atomically.

Layout of a dataset folder (format `selftof-dataset`, version `FORMAT_VERSION`); N frames, M
triplets, G ground-truth frames, H x W model input, R x C zones:

| file | shape, dtype | what |
| --- | --- | --- |
| `images.npy` | (N, H, W, 3) uint8 | RGB frames at the model input size |
| `stamp_ns.npy` | (N,) int64 | the frame's time stamp (header stamp, or log time) |
| `sequence.npy` | (N,) int32 | which source log the frame comes from |
| `K.npy` | (N, 3, 3) float32 | intrinsics at the model input size |
| `tof_depth_m.npy` | (N, R, C) float32 | zone mean depth of the paired ToF frame, 0 if invalid |
| `tof_sigma_m.npy` | (N, R, C) float32 | zone sigma (0 where the sensor gives none) |
| `tof_valid.npy` | (N, R, C) bool | zone validity (all False for an unpaired frame) |
| `tof_offset_ns.npy` | (N,) int64 | paired ToF stamp minus frame stamp (0 if unpaired) |
| `gt_index.npy` | (N,) int64 | row of `gt_depth_m.npy` for the frame, -1 if none |
| `gt_depth_m.npy` | (G, H, W) float32 | ground-truth depth, 0 where invalid (only with GT) |
| `world_T_cam.npy` | (N, 4, 4) float64 | ground-truth camera pose, NaN if none (only with poses) |
| `eval_depth_m.npy` | (G, He, We) float32 | ground truth at a paper's resolution (published data) |
| `source_index.npy` | (N,) int64 | the frame's index in its published data set (only those) |
| `triplets.npy` | (M, 3) int64 | frame rows [earlier source, target, later source] |
| `split.npy` | (M,) uint8 | 0 train, 1 validation |
| `manifest.json` | | format, version, sources with hashes, topics, layout, counts |

Everything is written into a hidden `.<name>.<random>.partial` folder beside the output
(`selftof.io.outputs.staged_output`); `manifest.json` is written last, and the folder is renamed
into place only then, so an interrupted ingest leaves nothing that looks like a dataset. Readers
refuse a folder without a manifest of this format and version.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt

from selftof.errors import DatasetError
from selftof.io.outputs import (
    OutputKind,
    atomic_write_json,
    folder_recogniser,
    json_format,
    staged_output,
)

__all__ = [
    "DATASET_OUTPUT",
    "FORMAT",
    "FORMAT_VERSION",
    "MANIFEST",
    "DatasetWriter",
    "GrowingArray",
    "read_manifest",
]

FORMAT = "selftof-dataset"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
# Room reserved for an .npy header whose row count is only known at the end; 10 bytes of magic
# and length plus this make a multiple of 64, the alignment the .npy format asks for.
_NPY_HEADER_BYTES = 246


class GrowingArray:
    """An .npy file that grows one row block at a time; its header gets the row count at close."""

    def __init__(self, path: Path, row_shape: tuple[int, ...], dtype: npt.DTypeLike) -> None:
        self.path = path
        self.row_shape = tuple(row_shape)
        self.dtype = np.dtype(dtype)
        self.rows = 0
        self._file: BinaryIO = path.open("wb")
        self._file.write(self._header(0))

    def _header(self, rows: int) -> bytes:
        descr = np.lib.format.dtype_to_descr(self.dtype)
        shape = (rows, *self.row_shape)
        text = f"{{'descr': {descr!r}, 'fortran_order': False, 'shape': {shape}, }}"
        if len(text) + 1 > _NPY_HEADER_BYTES:
            raise ValueError(f"array header too long for {self.path.name}")
        body = text.ljust(_NPY_HEADER_BYTES - 1) + "\n"
        return b"\x93NUMPY\x01\x00" + len(body).to_bytes(2, "little") + body.encode("latin1")

    def append(self, block: npt.NDArray[Any]) -> int:
        """Append rows of shape (k, *row_shape) or one row of shape row_shape; return the first
        new row's index."""
        block = np.ascontiguousarray(block, self.dtype)
        if block.shape == self.row_shape:
            block = block[None]
        if block.shape[1:] != self.row_shape:
            raise ValueError(f"{self.path.name}: rows of {self.row_shape}, got {block.shape[1:]}")
        first = self.rows
        self._file.write(block.data)
        self.rows += block.shape[0]
        return first

    def view(self) -> npt.NDArray[Any]:
        """Return a read-only memory map of the rows written so far (before `close`)."""
        self._file.flush()
        if self.rows == 0:
            return np.zeros((0, *self.row_shape), self.dtype)
        return np.memmap(
            self.path,
            dtype=self.dtype,
            mode="r",
            offset=10 + _NPY_HEADER_BYTES,
            shape=(self.rows, *self.row_shape),
        )

    def close(self) -> None:
        """Write the final header and close the file."""
        if self._file.closed:
            return
        self._file.seek(0)
        self._file.write(self._header(self.rows))
        self._file.close()

    def abandon(self) -> None:
        """Close the file without finishing it (its folder is being discarded)."""
        self._file.close()


def read_manifest(root: str | os.PathLike[str]) -> dict[str, Any]:
    """Return a dataset's manifest; raise DatasetError for anything but a complete dataset of
    this format version."""
    root = Path(root)
    path = root / MANIFEST
    if not root.is_dir():
        raise DatasetError(f"{root} is not a dataset folder")
    if not path.is_file():
        raise DatasetError(
            f"{root} has no {MANIFEST}: not a selftof dataset, or an ingest that did not finish"
        )
    try:
        manifest: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise DatasetError(f"{path} is not readable JSON: {err}") from err
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise DatasetError(f"{root} is not a selftof dataset ({MANIFEST} has another format)")
    if manifest.get("version") != FORMAT_VERSION:
        raise DatasetError(
            f"{root} has dataset format version {manifest.get('version')}; this selftof reads "
            f"version {FORMAT_VERSION}: ingest the logs again"
        )
    return manifest


def _is_dataset(folder: Path) -> bool:
    """Return whether a folder's manifest says it is a selftof dataset (any version)."""
    return json_format(folder / MANIFEST) == FORMAT


DATASET_OUTPUT = OutputKind(
    "a dataset",
    "selftof ingest",
    folder=True,
    recognise=folder_recogniser(
        _is_dataset, (MANIFEST, "*.npy"), f"no {MANIFEST} of a selftof dataset"
    ),
)
"""A dataset folder, for `selftof.io.outputs`: `--force` replaces only a folder holding a
dataset's manifest and arrays, nothing else."""


class DatasetWriter:
    """Write a dataset folder atomically; use as `with DatasetWriter(out, force) as w: ...`.

    The output rule of `selftof.io.outputs` applies (`DATASET_OUTPUT`, with `inputs`); the folder
    is built beside `out_dir` and moved into place by `commit`, else removed.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        force: bool = False,
        inputs: Sequence[str | os.PathLike[str] | None] = (),
    ) -> None:
        self.out_dir = Path(out_dir)
        self.force = force
        self.inputs = tuple(inputs)
        self._tmp: Path | None = None
        self._stage: contextlib.ExitStack | None = None
        self._growing: list[GrowingArray] = []
        self._committed = False

    @property
    def folder(self) -> Path:
        """Return the folder being written (the temporary one until commit)."""
        if self._tmp is None:
            raise RuntimeError("the dataset writer is not open")
        return self._tmp

    def __enter__(self) -> DatasetWriter:
        stage = contextlib.ExitStack()
        target = stage.enter_context(
            staged_output(self.out_dir, DATASET_OUTPUT, inputs=self.inputs, force=self.force)
        )
        try:
            target.mkdir()
        except BaseException as err:
            if not stage.__exit__(type(err), err, err.__traceback__):
                raise
        self._stage, self._tmp = stage, target
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._committed:
            self._discard(exc_type, exc, tb)

    def growing(self, name: str, row_shape: tuple[int, ...], dtype: npt.DTypeLike) -> GrowingArray:
        """Return a new growing array `<name>.npy`."""
        array = GrowingArray(self.folder / f"{name}.npy", row_shape, dtype)
        self._growing.append(array)
        return array

    def save(self, name: str, array: npt.NDArray[Any]) -> None:
        """Write a whole array as `<name>.npy`."""
        np.save(self.folder / f"{name}.npy", np.ascontiguousarray(array), allow_pickle=False)

    def commit(self, manifest: dict[str, Any]) -> None:
        """Write the manifest last and move the finished folder into place."""
        folder = self.folder
        for array in self._growing:
            array.close()
        arrays = {}
        for path in sorted(folder.glob("*.npy")):
            view = np.load(path, mmap_mode="r")
            arrays[path.stem] = {"shape": list(view.shape), "dtype": view.dtype.str}
            del view
        full = {"format": FORMAT, "version": FORMAT_VERSION, **manifest, "arrays": arrays}
        atomic_write_json(folder / MANIFEST, full)
        stage, self._stage = self._stage, None
        self._tmp = None
        assert stage is not None
        stage.close()  # moves the finished folder into place
        self._committed = True

    def _discard(
        self,
        exc_type: type[BaseException] | None = None,
        exc: BaseException | None = None,
        tb: TracebackType | None = None,
    ) -> None:
        for array in self._growing:
            array.abandon()
        stage, self._stage = self._stage, None
        self._tmp = None
        if stage is not None:
            stage.__exit__(exc_type or RuntimeError, exc or RuntimeError("discarded"), tb)
