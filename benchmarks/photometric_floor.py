"""How much can the photometric loss still teach a model on a session? Measured at the true depth.

A self-supervised fine-tune lowers the photometric error of the source frames warped into the
target. How far that can improve the depth depends on how far the start's error is above the
error the **true** depth gives (the floor the images allow: noise, occlusion, lighting). For each
session that `benchmarks/finetune_study.py` fine-tuned (its `--work` folder, the session's
`run/` in it; one that trained no step shows the start alone), on every triplet of the session
(train and val splits) and with the session's **true** relative poses (a simulated session has
them), this measures the mean photometric error (0.85 DSSIM + 0.15 L1 of each source warped
into its target, over the pixels that every depth's warp keeps in view and the true depth
covers, the mean over both sources) at the true depth, at
the `--init` model's MMS-scaled depth and at the fine-tune's last weights' (`checkpoints/
last.pt`), the gap of each over the true depth's, and each depth's abs_rel on those targets.

`--val-poses` adds the keep rule's signal measured three ways on the run's validation triplets:
the masked validation photometric fall of the last weights (`selftof.train.selection`) with the
poses the run aligned on the start's depth (what the rule reads), with the validation poses
aligned again on the last weights' depth (each depth with its own best poses), and with the true
poses. It tells a bias of the rule towards the start (its poses fit the start's depth) from a
photometric loss that cannot see the change.

    .venv/bin/python benchmarks/photometric_floor.py --work /tmp/ft-b2 \\
        --session /tmp/data/held-96-s1 --session /tmp/data/held-88-s1 [--val-poses]

Needs ground truth: sessions from `selftof simulate`, ingested with poses.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from _common import study_parser

from selftof.data.dataset import TripletDataset
from selftof.geometry.warp import inverse_warp
from selftof.losses.photometric import photometric_error
from selftof.models.depth_net import DepthNet
from selftof.models.loading import load_depth_model
from selftof.models.predict import metric_depth

BATCH = 16
"""Targets predicted at once."""
SOURCE_SLOTS = (0, 2)
"""The sources' places in a triplet's frames [t-k, t, t+k]."""


def session_triplets(session: Path) -> list[dict[str, Any]]:
    """Every triplet of the session's train and val splits, with true depth and poses."""
    items: list[dict[str, Any]] = []
    for split in ("train", "val"):
        dataset = TripletDataset(session, split, poses=True)
        if not dataset.has_gt:
            raise SystemExit(f"{session} has no ground-truth depth: simulate it")
        items += [dataset[i] for i in range(len(dataset))]
    if not items:
        raise SystemExit(f"{session} has no triplets")
    return items


def model_depth(net: DepthNet, items: list[dict[str, Any]]) -> torch.Tensor:
    """(N, 1, H, W) the net's MMS-scaled metric depth of each triplet's target."""
    out = []
    with torch.no_grad():
        for first in range(0, len(items), BATCH):
            chunk = items[first : first + BATCH]
            images = torch.stack([it["images"][1] for it in chunk])
            zones = torch.stack([it["tof_depth_m"][1] for it in chunk]).unsqueeze(1)
            valid = torch.stack([it["tof_valid"][1] for it in chunk]).unsqueeze(1)
            out.append(metric_depth(net, images, zones, valid).depth_m.float())
    return torch.cat(out)


def true_src_T_tgt(world_T_cam: torch.Tensor, slot: int) -> torch.Tensor:
    """(N, 4, 4) the true motion of source `slot` from triplets' poses (N, 3, 4, 4)."""
    poses = world_T_cam.double()
    return torch.linalg.solve(poses[:, slot], poses[:, 1]).float()


def photometric_errors(
    images: torch.Tensor,
    K: torch.Tensor,
    world_T_cam: torch.Tensor,
    true_depth_m: torch.Tensor,
    depths_m: dict[str, torch.Tensor],
) -> dict[str, torch.Tensor]:
    """Per target (N,), each depth's mean photometric error of the two sources warped with the
    true motion, over the pixels every depth (the true one too) keeps in view and the true depth
    covers; key "true" is the true depth's. `images` (N, 3, 3, H, W), `K` (N, 3, 3)."""
    every = {"true": true_depth_m, **depths_m}
    sums = {name: torch.zeros(len(images)) for name in every}
    for slot in SOURCE_SLOTS:
        motion = true_src_T_tgt(world_T_cam, slot)
        with torch.no_grad():
            warps = {n: inverse_warp(images[:, slot], d, K, motion) for n, d in every.items()}
        mask = true_depth_m > 0
        for warp in warps.values():
            mask = mask & warp.valid
        weight = mask.float()
        count = weight.sum(dim=(1, 2, 3)).clamp(min=1.0)
        for name, warp in warps.items():
            error = photometric_error(warp.image, images[:, 1])
            sums[name] += (error * weight).sum(dim=(1, 2, 3)) / count
    return {name: total / len(SOURCE_SLOTS) for name, total in sums.items()}


def abs_rel(depth_m: torch.Tensor, true_depth_m: torch.Tensor) -> float:
    """Mean absolute relative error over the pixels the true depth covers."""
    known = true_depth_m > 0
    return float(((depth_m - true_depth_m).abs()[known] / true_depth_m[known]).mean())


def floor_row(session: Path, run: Path, model: str) -> dict[str, Any]:
    """The photometric errors at the true, start and last depths and their abs_rel."""
    items = session_triplets(session)
    images = torch.stack([it["images"] for it in items])
    K = torch.stack([it["K"] for it in items])
    truth = torch.stack([it["gt_depth_m"] for it in items])
    poses = torch.stack([it["world_T_cam"] for it in items])
    last = load_depth_model(run / "checkpoints" / "last.pt")
    depths = {
        "start": model_depth(load_depth_model(model).net.float(), items),
        "last": model_depth(last.net.float(), items),
    }
    errors = photometric_errors(images, K, poses, truth, depths)
    row: dict[str, Any] = {"session": session.name, "triplets": len(items), "steps": last.step}
    for name, error in errors.items():
        row[f"photometric_{name}"] = float(error.mean())
    for name, depth in depths.items():
        row[f"abs_rel_{name}"] = abs_rel(depth, truth)
    return row


def val_falls(session: Path, run: Path, model: str) -> dict[str, tuple[float, float]]:
    """The last weights' masked validation photometric fall (share of the start's, standard
    error over triplets) with the run's poses, poses aligned again on the last depth, and the
    true poses."""
    from selftof.train.config import TrainConfig
    from selftof.train.pose_alignment import align_triplets
    from selftof.train.selection import masked_photometric
    from selftof.train.start import load_train_config
    from selftof.train.system import SelfToFSystem
    from selftof.train.trainer import ALIGNED_POSES_FILE

    cfg: TrainConfig = load_train_config(run)
    with np.load(run / ALIGNED_POSES_FILE) as saved:
        run_poses = np.asarray(saved["val"], np.float64)
    val = TripletDataset(session, "val", poses=True)
    items = [val[i] for i in range(len(run_poses))]
    loss_cfg = masked_photometric(cfg.loss)
    nets = {
        "start": load_depth_model(model).net.float(),
        "last": load_depth_model(run / "checkpoints" / "last.pt").net.float(),
    }

    def measure(net: DepthNet, poses: np.ndarray | None) -> list[float]:
        system = SelfToFSystem(cfg.model, cfg.loss, "self_supervised", "aligned")
        system.depth_net.load_state_dict(net.state_dict())
        system.eval()
        values = []
        with torch.no_grad():
            for i, item in enumerate(items):
                one = {k: v[None] if torch.is_tensor(v) else v for k, v in item.items()}
                if poses is not None:
                    one["world_T_cam"] = torch.from_numpy(poses[i][None].copy())
                values.append(float(system(one, loss_cfg)["photometric"]))
        return values

    own = align_triplets(nets["last"], items).world_T_cam  # type: ignore[arg-type]
    start_run, start_true = measure(nets["start"], run_poses), measure(nets["start"], None)
    return {
        "run_poses": fall(start_run, measure(nets["last"], run_poses)),
        "realigned": fall(start_run, measure(nets["last"], own)),
        "true_poses": fall(start_true, measure(nets["last"], None)),
    }


def fall(start: list[float], last: list[float]) -> tuple[float, float]:
    """The share by which the mean fell from `start` to `last`, and its standard error over the
    paired triplets (`selftof.train.selection.photometric_fall`)."""
    from selftof.train.selection import SignalPoint, photometric_fall

    def point(values: list[float]) -> SignalPoint:
        return SignalPoint(0, None, None, sum(values) / len(values), tuple(values))

    return photometric_fall(point(start), point(last))


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table: per session the photometric errors and gaps, and the abs_rel change."""
    falls = any("val_falls" in row for row in rows)
    head = (
        "| session | triplets | photometric at the true depth | start (gap) | last weights (gap) "
        "| abs_rel start | last (change) |"
    )
    rule = "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"
    if falls:
        head += " val fall, run's poses | poses aligned on the last depth | true poses |"
        rule += " ---: | ---: | ---: |"
    lines = [head, rule]
    for row in rows:
        true = row["photometric_true"]
        cells = [
            row["session"],
            str(row["triplets"]),
            f"{true:.5f}",
            f"{row['photometric_start']:.5f} ({row['photometric_start'] / true - 1:+.1%})",
            f"{row['photometric_last']:.5f} ({row['photometric_last'] / true - 1:+.1%})",
            f"{row['abs_rel_start']:.4f}",
            f"{row['abs_rel_last']:.4f} ({row['abs_rel_last'] / row['abs_rel_start'] - 1:+.1%})",
        ]
        if row.get("steps") == 0:  # a run that trained no step: its last weights are the start's
            cells[4] = cells[6] = "(no step)"
        if falls:
            measured = row.get("val_falls") or {}
            for key in ("run_poses", "realigned", "true_poses"):
                value = measured.get(key)
                cells.append("" if value is None else f"{value[0]:+.2%} ± {value[1]:.2%}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = study_parser(__doc__.split("\n\n")[0])
    parser.add_argument("--val-poses", action="store_true", help="also the keep rule's fall")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = []
    for session in args.session:
        run = args.work / session.name / "run"
        if not (run / "checkpoints" / "last.pt").is_file():
            print(f"{session.name}: no last weights in {run} (no step trained)", file=sys.stderr)
            continue
        row = floor_row(session, run, args.model)
        if args.val_poses:
            row["val_falls"] = val_falls(session, run, args.model)
        print(json.dumps(row), file=sys.stderr, flush=True)
        rows.append(row)
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
