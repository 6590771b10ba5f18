"""Shared by the evaluation tests: a simulated dataset with ground truth, a tiny trained model,
and methods that know the answer."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from trainkit import tiny_train_config

from selftof.inference.estimate import FrameInput

EVAL_SIZE = 128
"""Side of the evaluation dataset: its 16 px zones suit the guided filter's paper radius (10 px);
at 64 px (8 px zones) that radius spans more than a zone and the guided filter loses to nearest."""


def simulated_log(folder: Path, frames: int = 20) -> Path:
    """Write a short simulated session: a 160x120 camera with ground-truth depth."""
    from selftof.sim.config import CameraConfig, SimConfig
    from selftof.sim.session import simulate_session

    log = folder / "session.mcap"
    sim = SimConfig(
        seed=3, frames=frames, camera=CameraConfig(width=160, height=120, fx=131.0, fy=131.0)
    )
    simulate_session(sim, log)
    return log


def ingest_config(size: int) -> object:
    """Return the IngestConfig the tests ingest with: `size` x `size`, every frame kept."""
    from selftof.data.config import IngestConfig

    base = IngestConfig()
    return dataclasses.replace(
        base,
        layout=dataclasses.replace(base.layout, width=size, height=size),
        triplets=dataclasses.replace(base.triplets, stride=2, min_motion=0.0),
    )


def eval_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Return a 128x128 dataset of `simulated_log` (made once per test session; the log is
    `<dataset>/../session.mcap`)."""
    from selftof.data.ingest import ingest_logs

    folder = tmp_path_factory.getbasetemp() / "evaluate-sim"
    dataset = folder / "ds"
    if not (dataset / "manifest.json").is_file():
        folder.mkdir(exist_ok=True)
        ingest_logs([simulated_log(folder)], dataset, ingest_config(EVAL_SIZE))  # type: ignore[arg-type]
    return dataset


def tiny_model(tmp_path_factory: pytest.TempPathFactory, dataset: Path) -> Path:
    """Return the run directory of a SelfToF model trained one step at 64x64 on `dataset`.

    Trained once per test session: the run is kept under the session's base temp folder, so the
    unit and CLI tests share it.
    """
    from selftof.train.trainer import train

    run = tmp_path_factory.getbasetemp() / "evaluate-tiny-model"
    if (run / "model.pt").is_file():
        return run
    cfg = tiny_train_config("selftof", max_steps=1, val_max_frames=2)
    train([dataset], run, cfg)
    return run


def _by_image(dataset: Path) -> dict[bytes, tuple[int, npt.NDArray[np.float32]]]:
    """Return each frame's (row, ground truth) by its image's bytes: what a test method that
    knows the answer looks a frame up by (estimators see images and zones only)."""
    from selftof.data.frames import GroundTruthFrames

    frames = GroundTruthFrames(dataset)
    batch = frames.batch(frames.rows)
    table = {
        image.tobytes(): (int(row), gt.astype(np.float32))
        for image, row, gt in zip(batch.images, batch.rows, batch.gt_depth_m, strict=True)
    }
    assert len(table) == len(batch), "the frames' images must differ for the lookup"
    return table


class Oracle:
    """A method that returns the ground truth (times `scale`): a perfect prediction, or a
    perfect one up to scale when `scale_aware` is False."""

    def __init__(
        self, dataset: Path, name: str = "oracle", scale: float = 1.0, scale_aware: bool = True
    ):
        self.name = name
        self.label = name
        self.scale = scale
        self.scale_aware = scale_aware
        self.truth = _by_image(dataset)

    def estimate(self, frames: Sequence[FrameInput]) -> list[npt.NDArray[np.float32]]:
        out = []
        for frame in frames:
            gt = self.truth[frame.image_rgb.tobytes()][1]
            out.append(np.where(gt > 0, gt * np.float32(self.scale), np.nan).astype(np.float32))
        return out


class Recorder:
    """A method that upsamples like `nearest` and records the zones it was given per frame."""

    def __init__(self, name: str, dataset: Path) -> None:
        self.name = name
        self.label = name
        self.scale_aware = True
        self.rows = {key: row for key, (row, _) in _by_image(dataset).items()}
        self.seen: list[tuple[int, npt.NDArray[np.bool_], npt.NDArray[np.float32]]] = []

    def estimate(self, frames: Sequence[FrameInput]) -> list[npt.NDArray[np.float32]]:
        from selftof.evaluation.baselines import upsample_zones

        out = []
        for frame in frames:
            self.seen.append((self.rows[frame.image_rgb.tobytes()], frame.valid, frame.zones_m))
            out.append(upsample_zones("nearest", frame.zones_m, frame.valid, frame.image_rgb))
        return out
