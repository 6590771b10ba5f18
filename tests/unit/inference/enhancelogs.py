"""Test helper for enhance: simulated sessions, a tiny checkpoint, and readers of the output."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from mcap.reader import make_reader

from selftof.io.decode import decode_depth, decode_intrinsics
from selftof.io.reader import open_log
from selftof.sim.config import CameraConfig, SceneConfig, SimConfig, ToFConfig, sim_preset
from selftof.sim.session import simulate_session
from selftof.types import Intrinsics

WIDTH, HEIGHT, F = 160, 120, 131.0
CAMERA = "/camera/color/image_raw"
CAMERA_INFO = "/camera/color/camera_info"
GT = "/ground_truth/depth"
DEPTH = "/selftof/depth"
DEPTH_INFO = "/selftof/camera_info"


def simulate(
    path: Path,
    frames: int = 30,
    seed: int = 4,
    planar: bool = False,
    jitter_s: float | None = None,
    log_format: str = "mcap",
    grid: int = 8,
) -> Path:
    """Write a small simulated session (160x120 camera, 8x8 ToF at 15 Hz)."""
    tof = ToFConfig(grid=grid, rays_across=16 * grid)
    if jitter_s is not None:
        tof = dataclasses.replace(tof, jitter_std_s=jitter_s)
    camera = CameraConfig(width=WIDTH, height=HEIGHT, fx=F, fy=F)
    scene = SceneConfig()
    if planar:
        # A small bare room of the clean `simple` preset: walls, floor and ceiling all within the
        # ToF's 4 m range, the ToF at the camera, no partitions or furniture.
        simple = sim_preset("simple", seed, frames)
        camera = dataclasses.replace(simple.camera, width=WIDTH, height=HEIGHT, fx=F, fy=F)
        tof = dataclasses.replace(simple.tof, grid=grid, rays_across=tof.rays_across)
        if jitter_s is not None:
            tof = dataclasses.replace(tof, jitter_std_s=jitter_s)
        scene = dataclasses.replace(
            simple.scene, furniture_count=(0, 0), room_size_m=(2.5, 3.5), partitions=(0, 0)
        )
    cfg = SimConfig(
        seed=seed,
        frames=frames,
        camera=camera,
        tof=tof,
        scene=scene,
        motion=sim_preset("simple").motion if planar else SimConfig().motion,
        log_format=log_format,  # type: ignore[arg-type]
    )
    simulate_session(cfg, path)
    return path


@dataclass
class McapContent:
    """Everything an MCAP file holds, record by record."""

    profile: str
    schemas: dict[int, tuple[str, str, bytes]]
    channels: dict[int, tuple[str, str, int, dict[str, str]]]
    messages: dict[str, list[tuple[int, int, int, bytes]]]
    """topic -> (log time, publish time, sequence, data) in log-time order."""
    metadata: list[tuple[str, dict[str, str]]]
    attachments: list[tuple[str, str, bytes, int, int]]


def read_mcap(path: Path) -> McapContent:
    """Read every record of an MCAP file with the plain mcap reader."""
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        messages: dict[str, list[tuple[int, int, int, bytes]]] = {}
        for _, channel, message in reader.iter_messages(log_time_order=True):
            messages.setdefault(channel.topic, []).append(
                (message.log_time, message.publish_time, message.sequence, message.data)
            )
        return McapContent(
            profile=reader.get_header().profile,
            schemas={i: (s.name, s.encoding, s.data) for i, s in summary.schemas.items()},
            channels={
                i: (c.topic, c.message_encoding, c.schema_id, dict(c.metadata))
                for i, c in summary.channels.items()
            },
            messages=messages,
            metadata=[(m.name, dict(m.metadata)) for m in reader.iter_metadata()],
            attachments=[
                (a.name, a.media_type, a.data, a.log_time, a.create_time)
                for a in reader.iter_attachments()
            ],
        )


def small_config(method: str = "bilinear", size: int = 64, **changes: object) -> Any:
    """Return an EnhanceConfig working at `size` x `size` (fast), with changes."""
    from selftof.inference.enhance import EnhanceConfig

    cfg = EnhanceConfig(method=method)
    ingest = dataclasses.replace(
        cfg.ingest, layout=dataclasses.replace(cfg.ingest.layout, width=size, height=size)
    )
    return dataclasses.replace(cfg, ingest=ingest, **changes)  # type: ignore[arg-type]


def tiny_checkpoint(path: Path, variant: str = "selftof", size: int = 64) -> Path:
    """Write a checkpoint of a freshly initialised DepthNet as a training run saves it."""
    import torch

    from selftof.config import to_dict
    from selftof.io.checkpoint import save_checkpoint
    from selftof.models.config import model_preset
    from selftof.models.depth_net import build_depth_net

    torch.manual_seed(0)
    cfg = model_preset(variant)
    net = build_depth_net(cfg)
    state = {f"depth_net.{k}": v for k, v in net.state_dict().items()}
    payload = {"config": {"model": to_dict(cfg), "height": size, "width": size}, "model": state}
    return save_checkpoint(path, {**payload, "step": 1})


@dataclass(frozen=True)
class DepthFrames:
    """An enhanced log's depth images with their CameraInfo, and the log's ground truth."""

    camera_k: Intrinsics
    gt_m: dict[int, npt.NDArray[np.float32]]
    """stamp -> (H, W) ground truth at the camera's resolution, 0 where none."""
    depth: list[tuple[Any, Intrinsics]]
    """(DepthFrame, its CameraInfo) per depth image."""


def read_depth(path: Path) -> DepthFrames:
    """Read the enhanced depth, its CameraInfo and the ground truth of an enhanced log."""
    with open_log(path) as reader:
        camera_k = decode_intrinsics(next(reader.messages([CAMERA_INFO])))
        gt = {(d := decode_depth(m)).stamp_ns: d.depth_m for m in reader.messages([GT])}
        infos = {m.log_time_ns: decode_intrinsics(m) for m in reader.messages([DEPTH_INFO])}
        depth = [(decode_depth(m), infos[m.log_time_ns]) for m in reader.messages([DEPTH])]
    return DepthFrames(camera_k, gt, depth)


def backprojection_error(frames: DepthFrames, dx_px: float = 0.0, dy_px: float = 0.0) -> float:
    """Return the mean relative error of the depth back-projected with its CameraInfo (moved by
    dx, dy pixels) and projected into the camera, against the ground truth it lands on."""
    from selftof.inference.points import backproject

    k_cam = frames.camera_k
    errors = []
    for frame, k in frames.depth:
        k = dataclasses.replace(k, cx=k.cx + dx_px, cy=k.cy + dy_px)
        depth = np.where(frame.depth_m > 0, frame.depth_m, np.nan).astype(np.float32)
        points, _, _ = backproject(depth, k)
        if not len(points):
            continue
        u = np.round(k_cam.fx * points[:, 0] / points[:, 2] + k_cam.cx).astype(int)
        v = np.round(k_cam.fy * points[:, 1] / points[:, 2] + k_cam.cy).astype(int)
        inside = (u >= 0) & (u < k_cam.width) & (v >= 0) & (v < k_cam.height)
        gt = frames.gt_m[frame.stamp_ns][v[inside], u[inside]]
        z = points[inside, 2]
        has = gt > 0
        errors.append(np.abs(z[has] - gt[has]) / gt[has])
    return float(np.mean(np.concatenate(errors)))
