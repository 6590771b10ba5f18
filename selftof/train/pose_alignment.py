"""Camera motion without a PoseNet: direct photometric alignment on the init model's depth.

`pose_source="aligned"`: before a fine-tune trains, the relative pose src_T_tgt of each source
frame of each triplet is found by direct image alignment, as visual odometry does it: the target's
metric depth comes from the `--init` model (MMS-scaled by the zones), and the 6 parameters of the
motion (axis-angle, translation in metres) minimise the masked mean photometric error the
self-supervised loss uses (0.85 DSSIM + 0.15 L1) between the target and the source warped into
it. They start at the identity (or, given a trained PoseNet, at its motion where that fits
better) and are refined coarse to fine over an image pyramid (1/4, 1/2,
full size) with Adam; a pair that ends with an error over twice the median of its split's, or
with a motion the images do not pin down, is aligned again from the best fitting motion of the
other pairs (a robot's motion changes little between triplets, and a turn of a few degrees can
leave the identity outside the basin of convergence). The poses then stay fixed while the
DepthNet trains, as recorded poses do (`pose_source="dataset"`); the PoseNet is not trained.

How well the images pin each motion down is measured too (`motion_ambiguity`): the curvature
of the photometric error around the aligned pose, along its flattest direction, as a length
relative to the translation. Texture-poor or dark images, or a camera standing still, leave the
error nearly flat in some direction of motion (the aperture problem), and a depth trained on such
a motion learns the guess: a fine-tune leaves such triplets out (`TrainConfig.align_max_ambiguity`).

Why: a PoseNet that starts untrained predicts nearly the same motion for every pair and drags
the depth away (docs/model-card.md, "Fine-tuning on a session"), while the bundled model's depth
is good enough (abs_rel ~0.05) for an alignment of a fraction of a degree (docs/training.md).

The poses are stored triplet-locally as `world_T_cam` (3, 4, 4) of the frames [t-k, t, t+k]
with the target at the identity, so the whole recorded-pose path (flip augmentation, the warp)
takes them unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from selftof.geometry.camera import scale_intrinsics
from selftof.geometry.errors import ShapeError
from selftof.geometry.pose import invert_se3, rotation_to_axis_angle, se3_from_axis_angle
from selftof.geometry.warp import inverse_warp
from selftof.losses.photometric import photometric_error
from selftof.models.depth_net import DepthNet
from selftof.models.pose_net import PoseNet
from selftof.models.predict import metric_depth
from selftof.train.system import SOURCE_USED

__all__ = [
    "ALIGN_LEVELS",
    "ALIGN_STEPS",
    "AMBIGUITY_ERROR_RISE",
    "AlignedPoses",
    "AlignedTriplets",
    "PoseAlignment",
    "align_relative_poses",
    "align_triplets",
    "motion_ambiguity",
]

ALIGN_LEVELS: tuple[int, ...] = (4, 2, 1)
"""The pyramid's downsampling factors, coarse to fine: a coarse level widens the basin of
convergence (a motion of several pixels at full size is about one at 1/4)."""
ALIGN_STEPS = 100
"""Adam steps per pyramid level."""
ALIGN_LR: tuple[float, ...] = (3e-3, 3e-3, 1e-3)
"""Adam's step per level, in radians and metres (the parameters' units)."""
ALIGN_BATCH = 32
"""Triplets aligned at once (each contributes two pairs)."""
RETRY_ERROR_RATIO = 2.0
"""A pair whose aligned error is over this many times the median of its split's pairs, or whose
motion the images do not pin down (`align_triplets`' `retry_ambiguity`), is aligned again,
started at the motion of the other pairs that fits it best: a large motion (a turn of 3-5
degrees, 10-17 cm) can leave the identity outside the basin of convergence, and a robot's
motion changes little from one triplet to the next."""
RETRY_AMBIGUITY = 0.3
"""The motion ambiguity above which a pair is retried (the fine-tune's default bar,
`TrainConfig.align_max_ambiguity`)."""
RETRY_STARTS = 32
"""At most this many of the other pairs (the lowest errors), each also reversed, are tried as
starts for a retried pair."""
AMBIGUITY_ERROR_RISE = 0.01
"""motion_ambiguity's yardstick: the motion that raises the photometric error by 1 %."""
AMBIGUITY_ERROR_FLOOR = 0.005
"""The least error the 1 % is taken of: two captures of one view differ by about this much
(sensor noise), so a perfect synthetic match (error 0) is not taken for a certain one."""
AMBIGUITY_STEP_M = 0.003
"""The finite-difference step of the error's Hessian (metres; rotations at the scene's depth)."""


@dataclass(frozen=True)
class PoseAlignment:
    """Relative poses found by alignment, and how well they explain the images."""

    src_T_tgt: torch.Tensor
    """(B, 4, 4) target-camera points in the source camera (metres)."""
    error: torch.Tensor
    """(B,) the final masked mean photometric error of the warped source."""
    identity_error: torch.Tensor
    """(B,) the same error with no motion: alignment helped where error < identity_error."""
    ambiguity: torch.Tensor
    """(B,) `motion_ambiguity` at the aligned pose: how loosely the images pin the motion down,
    relative to the translation (inf where they do not at all)."""


def _level(x: torch.Tensor, factor: int) -> torch.Tensor:
    if factor == 1:
        return x
    height, width = x.shape[-2:]
    return F.interpolate(x, size=(max(height // factor, 1), max(width // factor, 1)), mode="area")


def _masked_error(
    source: torch.Tensor,
    target: torch.Tensor,
    depth_m: torch.Tensor,
    K: torch.Tensor,
    T: torch.Tensor,
) -> torch.Tensor:
    """(B,) mean photometric error over the pixels whose reprojection lands in the source."""
    warp = inverse_warp(source, depth_m, K, T)
    err = photometric_error(warp.image, target)
    mask = (warp.valid & (depth_m > 0)).float()
    return (err * mask).sum(dim=(1, 2, 3)) / mask.sum(dim=(1, 2, 3)).clamp(min=1.0)


def align_relative_poses(
    target: torch.Tensor,
    source: torch.Tensor,
    depth_m: torch.Tensor,
    K: torch.Tensor,
    steps: int = ALIGN_STEPS,
    levels: Sequence[int] = ALIGN_LEVELS,
    lrs: Sequence[float] = ALIGN_LR,
    init_src_T_tgt: torch.Tensor | None = None,
) -> PoseAlignment:
    """Return src_T_tgt of each pair (target, source) (B, 3, H, W) in [0, 1] by direct alignment
    on the target's metric z-depth `depth_m` (B, 1, H, W; 0: unknown, left out) with intrinsics
    `K` (B, 3, 3) of both images, started at the identity or at `init_src_T_tgt` (B, 4, 4).
    Pairs are independent (Adam is per parameter)."""
    if target.dim() != 4 or source.shape != target.shape:
        raise ShapeError(
            f"target and source must be the same (B, 3, H, W), got {tuple(target.shape)} and "
            f"{tuple(source.shape)}"
        )
    batch, _, height, width = target.shape
    if depth_m.shape != (batch, 1, height, width) or K.shape != (batch, 3, 3):
        raise ShapeError(
            f"depth_m must be ({batch}, 1, {height}, {width}) and K ({batch}, 3, 3), got "
            f"{tuple(depth_m.shape)} and {tuple(K.shape)}"
        )
    if len(lrs) != len(levels) or steps < 0:
        raise ValueError("align_relative_poses needs one learning rate per level and steps >= 0")
    target, source = target.detach().float(), source.detach().float()
    depth_m, K = depth_m.detach().float(), K.detach().float()
    if init_src_T_tgt is None:
        axis_angle = torch.zeros(batch, 3, device=target.device, requires_grad=True)
        translation = torch.zeros(batch, 3, device=target.device, requires_grad=True)
    else:
        if init_src_T_tgt.shape != (batch, 4, 4):
            raise ShapeError(
                f"init_src_T_tgt must be ({batch}, 4, 4), got {tuple(init_src_T_tgt.shape)}"
            )
        init = init_src_T_tgt.detach().float().to(target.device)
        axis_angle = rotation_to_axis_angle(init[:, :3, :3]).requires_grad_(True)
        translation = init[:, :3, 3].clone().requires_grad_(True)
    with torch.enable_grad():
        for factor, lr in zip(levels, lrs, strict=True):
            tgt, src = _level(target, factor), _level(source, factor)
            depth = _level(depth_m, factor)
            scale_x, scale_y = tgt.shape[-1] / width, tgt.shape[-2] / height
            K_level = scale_intrinsics(K, scale_x, scale_y)
            optimizer = torch.optim.Adam([axis_angle, translation], lr=lr)
            for _ in range(steps):
                motion = se3_from_axis_angle(axis_angle, translation)
                err = _masked_error(src, tgt, depth, K_level, motion)
                optimizer.zero_grad(set_to_none=True)
                err.sum().backward()
                optimizer.step()
    ambiguity = motion_ambiguity(
        target, source, depth_m, K, axis_angle.detach(), translation.detach()
    )
    with torch.no_grad():
        src_T_tgt = se3_from_axis_angle(axis_angle, translation)
        error = _masked_error(source, target, depth_m, K, src_T_tgt)
        eye = torch.eye(4, device=target.device).expand(batch, 4, 4)
        identity_error = _masked_error(source, target, depth_m, K, eye)
    return PoseAlignment(src_T_tgt.detach(), error, identity_error, ambiguity)


def motion_ambiguity(
    target: torch.Tensor,
    source: torch.Tensor,
    depth_m: torch.Tensor,
    K: torch.Tensor,
    axis_angle: torch.Tensor,
    translation_m: torch.Tensor,
) -> torch.Tensor:
    """Return (B,) how loosely the images pin down each pair's motion (axis-angle, translation
    (B, 3), src_T_tgt), relative to the translation's length.

    The masked photometric error E of the pair is a function of the 6 motion parameters, with
    rotations counted in metres at the target's median depth (a rotation of w rad moves the
    image about as much as a sideways translation of w x depth). Its Hessian H at the aligned
    motion (central differences of the gradient) gives, along its flattest direction (smallest
    eigenvalue l), the motion sqrt(2 x AMBIGUITY_ERROR_RISE x E / l) that raises E by 1 % (E at
    least AMBIGUITY_ERROR_FLOOR); the ambiguity is that length over the translation's. 0.1: the
    motion is known to about a tenth of its length; inf: the error does not rise that way
    (l <= 0: no minimum, or no texture) or there is no translation. A measure
    of the image information, as visual odometry's pose covariance is; it is not an error.
    """
    batch = target.shape[0]
    target, source = target.detach().float(), source.detach().float()
    depth_m, K = depth_m.detach().float(), K.detach().float()
    valid_depth = torch.where(depth_m > 0, depth_m, torch.nan).flatten(1)
    median_m = torch.nanmedian(valid_depth, dim=1).values.nan_to_num(1.0).clamp(min=1e-3)
    metres = torch.cat(
        [median_m[:, None].expand(batch, 3), torch.ones_like(median_m)[:, None].expand(batch, 3)], 1
    )
    # Parameters in metres: y = (axis_angle x median depth, translation).
    y0 = torch.cat([axis_angle.float() * median_m[:, None], translation_m.float()], 1)

    def gradient(y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        y = y.detach().requires_grad_(True)
        with torch.enable_grad():
            x = y / metres
            err = _masked_error(source, target, depth_m, K, se3_from_axis_angle(x[:, :3], x[:, 3:]))
            (grad,) = torch.autograd.grad(err.sum(), y)
        return grad, err.detach()

    _, err0 = gradient(y0)
    hessian = torch.zeros(batch, 6, 6, device=target.device)
    for axis in range(6):
        step = torch.zeros_like(y0)
        step[:, axis] = AMBIGUITY_STEP_M
        plus, _ = gradient(y0 + step)
        minus, _ = gradient(y0 - step)
        hessian[:, :, axis] = (plus - minus) / (2 * AMBIGUITY_STEP_M)
    hessian = (hessian + hessian.transpose(1, 2)) / 2
    flattest = torch.linalg.eigvalsh(hessian.double().cpu())[:, 0].float().to(target.device)
    yardstick = AMBIGUITY_ERROR_RISE * err0.clamp(min=AMBIGUITY_ERROR_FLOOR)
    rise_m = torch.sqrt(2 * yardstick / flattest.clamp(min=1e-12))
    length_m = translation_m.float().norm(dim=1)
    ambiguity = rise_m / length_m.clamp(min=1e-12)
    return torch.where((flattest > 0) & (length_m > 0), ambiguity, torch.inf)


@dataclass(frozen=True)
class AlignedTriplets:
    """The aligned poses of a split's triplets, and the photometric errors they reach."""

    world_T_cam: npt.NDArray[np.float64]
    """(N, 3, 4, 4) triplet-local camera poses of [t-k, t, t+k], the target at the identity."""
    error: npt.NDArray[np.float64]
    """(N, 2) the masked mean photometric error of each source warped with its aligned pose."""
    identity_error: npt.NDArray[np.float64]
    """(N, 2) the same with no motion."""
    ambiguity: npt.NDArray[np.float64]
    """(N, 2) each source's `motion_ambiguity` (inf: the images do not pin the motion down)."""


def align_triplets(
    depth_net: DepthNet,
    triplets: Dataset[dict[str, Any]],
    device: torch.device | str = "cpu",
    batch_size: int = ALIGN_BATCH,
    steps: int = ALIGN_STEPS,
    progress: Callable[[int, int], None] | None = None,
    retry_ambiguity: float = RETRY_AMBIGUITY,
    retry: bool = True,
    pose_net: PoseNet | None = None,
) -> AlignedTriplets:
    """Align every triplet of `triplets` (items as `selftof.data.dataset.TripletDataset`'s): each
    source's src_T_tgt on the depth `depth_net` predicts for the target, returned as
    triplet-local poses (the target at the identity, each source at the inverse of its
    src_T_tgt). `progress(done, total)` is called after each batch of triplets. Pairs that end
    far worse than the others (`RETRY_ERROR_RATIO`) or with a motion ambiguity over
    `retry_ambiguity` (inf: never) are aligned again from the other pairs' motions
    (`_retry_far_pairs`); a retry is kept where its error is lower. `retry=False`: the first
    pass alone (benchmarks/alignment.py compares the two). With a trained `pose_net`, each
    pair's first alignment starts at the PoseNet's motion where that explains the images better
    than no motion (`_posenet_starts`), else at the identity."""
    nets = [depth_net] if pose_net is None else [depth_net, pose_net]
    modes = [net.training for net in nets]
    for net in nets:
        net.eval()
    try:
        aligned = _align_first_pass(
            depth_net, triplets, device, batch_size, steps, progress, pose_net
        )
        if retry:
            _retry_far_pairs(
                depth_net, triplets, aligned, device, batch_size, steps, retry_ambiguity
            )
    finally:
        for net, mode in zip(nets, modes, strict=True):
            net.train(mode)
    return aligned


def _target_depth(
    depth_net: DepthNet, items: list[dict[str, Any]], device: torch.device | str
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The triplets' images (B, 3, 3, H, W), intrinsics and their targets' metric depth."""
    images = torch.stack([it["images"] for it in items]).to(device)
    if images.shape[1] != 3:
        raise ShapeError(f"aligning poses needs triplets, got {images.shape[1]} frames")
    tof = torch.stack([it["tof_depth_m"][1] for it in items]).unsqueeze(1).to(device)
    valid = torch.stack([it["tof_valid"][1] for it in items]).unsqueeze(1).to(device)
    K = torch.stack([it["K"] for it in items]).to(device)
    with torch.no_grad():
        depth_m = metric_depth(depth_net, images[:, 1], tof, valid).depth_m.float()
    return images, K, depth_m


def _posenet_starts(
    pose_net: PoseNet,
    items: list[dict[str, Any]],
    images: torch.Tensor,
    depth_m: torch.Tensor,
    K: torch.Tensor,
    device: torch.device | str,
) -> list[torch.Tensor]:
    """Each source's start (B, 4, 4), in slot order (t-k, t+k): the PoseNet's src_T_tgt where
    its photometric error at the pyramid's coarsest level is below the identity's, else the
    identity (a PoseNet off on an unfamiliar session then costs nothing)."""
    zones = torch.stack([it["tof_depth_m"] for it in items]).unsqueeze(2).to(device)
    valid = torch.stack([it["tof_valid"] for it in items]).unsqueeze(2).to(device)
    eye = torch.eye(4, device=images.device).expand(len(items), 4, 4)
    starts = []
    with torch.no_grad():
        for slot in (0, 2):
            offset = slot - 1
            predicted = pose_net.src_T_tgt(
                images[:, 1],
                images[:, slot],
                offset,
                zones[:, 1],
                zones[:, slot],
                valid[:, 1],
                valid[:, slot],
            ).float()
            errors = [
                _coarse_error(images[:, 1], images[:, slot], depth_m, K, T)
                for T in (eye, predicted)
            ]
            better = (errors[1] < errors[0])[:, None, None]
            starts.append(torch.where(better, predicted, eye))
    return starts


def _coarse_error(
    target: torch.Tensor,
    source: torch.Tensor,
    depth_m: torch.Tensor,
    K: torch.Tensor,
    src_T_tgt: torch.Tensor,
) -> torch.Tensor:
    """(B,) the masked photometric error of the motions at the pyramid's coarsest level."""
    factor = ALIGN_LEVELS[0]
    tgt, src, depth = _level(target, factor), _level(source, factor), _level(depth_m, factor)
    K_level = scale_intrinsics(
        K, tgt.shape[-1] / target.shape[-1], tgt.shape[-2] / target.shape[-2]
    )
    return _masked_error(src, tgt, depth, K_level, src_T_tgt)


def _align_first_pass(
    depth_net: DepthNet,
    triplets: Dataset[dict[str, Any]],
    device: torch.device | str,
    batch_size: int,
    steps: int,
    progress: Callable[[int, int], None] | None,
    pose_net: PoseNet | None,
) -> AlignedTriplets:
    total = len(triplets)  # type: ignore[arg-type]
    out = np.zeros((total, 3, 4, 4), np.float64)
    error = np.zeros((total, 2), np.float64)
    identity_error = np.zeros((total, 2), np.float64)
    ambiguity = np.zeros((total, 2), np.float64)
    for start in range(0, total, batch_size):
        items = [triplets[i] for i in range(start, min(start + batch_size, total))]
        images, K, depth_m = _target_depth(depth_net, items, device)
        rows = slice(start, start + len(items))
        world_T_cam = torch.eye(4, dtype=torch.float64).repeat(len(items), 3, 1, 1)
        starts: list[torch.Tensor | None] = [None, None]
        if pose_net is not None:
            starts = list(_posenet_starts(pose_net, items, images, depth_m, K, device))
        for pair, slot in enumerate((0, 2)):
            pairs = align_relative_poses(
                images[:, 1], images[:, slot], depth_m, K, steps=steps, init_src_T_tgt=starts[pair]
            )
            world_T_cam[:, slot] = invert_se3(pairs.src_T_tgt.double().cpu())
            error[rows, pair] = pairs.error.double().cpu().numpy()
            identity_error[rows, pair] = pairs.identity_error.double().cpu().numpy()
            ambiguity[rows, pair] = pairs.ambiguity.double().cpu().numpy()
        out[rows] = world_T_cam.numpy()
        if progress is not None:
            progress(start + len(items), total)
    return AlignedTriplets(out, error, identity_error, ambiguity)


def _best_starts(
    target: torch.Tensor,
    source: torch.Tensor,
    depth_m: torch.Tensor,
    K: torch.Tensor,
    starts: torch.Tensor,
) -> torch.Tensor:
    """For each pair (B), the motion of `starts` (S, 4, 4) with the lowest photometric error at
    the pyramid's coarsest level, (B, 4, 4)."""
    count = len(starts)
    best = []
    with torch.no_grad():
        for b in range(len(target)):
            errors = _coarse_error(
                target[b : b + 1].expand(count, -1, -1, -1),
                source[b : b + 1].expand(count, -1, -1, -1),
                depth_m[b : b + 1].expand(count, -1, -1, -1),
                K[b : b + 1].expand(count, -1, -1),
                starts,
            )
            best.append(starts[int(torch.argmin(errors))])
    return torch.stack(best)


def _retry_far_pairs(
    depth_net: DepthNet,
    triplets: Dataset[dict[str, Any]],
    aligned: AlignedTriplets,
    device: torch.device | str,
    batch_size: int,
    steps: int,
    retry_ambiguity: float,
) -> None:
    """Align again, in place, the pairs whose error is over `RETRY_ERROR_RATIO` times the median
    or whose ambiguity is over `retry_ambiguity`, started at the best fitting motion of the
    other pairs (or its reverse); a retry is kept where it ends with a lower error."""
    error = aligned.error
    far = (error > RETRY_ERROR_RATIO * np.median(error)) | (aligned.ambiguity > retry_ambiguity)
    if not far.any() or far.all():
        return
    src_T_tgt = np.linalg.inv(aligned.world_T_cam[:, [0, 2]])  # (N, 2, 4, 4)
    converged = src_T_tgt[~far][np.argsort(error[~far])[:RETRY_STARTS]]
    starts = torch.from_numpy(np.concatenate([converged, np.linalg.inv(converged)])).float()
    starts = starts.to(device)
    pairs = [(int(row), pair) for row, pair in zip(*np.nonzero(far), strict=True)]
    for first in range(0, len(pairs), batch_size):
        chunk = pairs[first : first + batch_size]
        rows = sorted({row for row, _ in chunk})
        images, K, depth_m = _target_depth(depth_net, [triplets[r] for r in rows], device)
        at = [rows.index(row) for row, _ in chunk]
        target = images[at, 1]
        source = torch.stack([images[i, 2 * pair] for i, (_, pair) in zip(at, chunk, strict=True)])
        depth, K_pairs = depth_m[at], K[at]
        start = _best_starts(target, source, depth, K_pairs, starts)
        again = align_relative_poses(
            target, source, depth, K_pairs, steps=steps, init_src_T_tgt=start
        )
        for j, (row, pair) in enumerate(chunk):
            if float(again.error[j]) < error[row, pair]:
                aligned.world_T_cam[row, 2 * pair] = np.linalg.inv(
                    again.src_T_tgt[j].double().cpu().numpy()
                )
                error[row, pair] = float(again.error[j])
                aligned.ambiguity[row, pair] = float(again.ambiguity[j])


class AlignedPoses(Dataset[dict[str, Any]]):
    """A triplet dataset whose items carry aligned poses as `world_T_cam` (3, 4, 4) and, given
    `source_used` (N, 2) bool, which of the two sources the photometric term warps
    (`selftof.train.system.SOURCE_USED`)."""

    def __init__(
        self,
        base: Dataset[dict[str, Any]],
        world_T_cam: npt.NDArray[np.float64],
        source_used: npt.NDArray[np.bool_] | None = None,
    ) -> None:
        if world_T_cam.shape != (len(base), 3, 4, 4):  # type: ignore[arg-type]
            raise ShapeError(
                f"{len(base)} triplets need ({len(base)}, 3, 4, 4) poses, got "  # type: ignore[arg-type]
                f"{world_T_cam.shape}"
            )
        if source_used is not None and source_used.shape != (len(world_T_cam), 2):
            raise ShapeError(
                f"{len(world_T_cam)} triplets need ({len(world_T_cam)}, 2) source flags, got "
                f"{source_used.shape}"
            )
        self.base = base
        self.world_T_cam = world_T_cam
        self.source_used = source_used

    def __len__(self) -> int:
        return len(self.world_T_cam)

    def __getitem__(self, index: int) -> dict[str, Any]:
        item = dict(self.base[index])
        item["world_T_cam"] = torch.from_numpy(self.world_T_cam[index].copy())
        if self.source_used is not None:
            item[SOURCE_USED] = torch.from_numpy(self.source_used[index].copy())
        return item
