"""How good are the poses `pose_source=aligned` gives a fine-tune? Against a session's true poses.

For each session dataset (simulated, so it has true camera poses and depth): align every
training triplet's two relative poses as `selftof train --init MODEL --set pose_source=aligned`
does (`selftof.train.pose_alignment.align_triplets`, on the model's MMS-scaled depth), and again
on the session's **true depth** instead, which separates what the model's depth costs from what
the photometric alignment itself cannot resolve. Prints, per session, the mean rotation error
and translation-direction error (degrees; `selftof.evaluation.pose`) of both, the mean length
of the true translations, the median motion ambiguity of the triplets on the model's depth
(`selftof.train.pose_alignment.motion_ambiguity`, the larger of each triplet's two), how many
triplets a fine-tune trains on at `--max-ambiguity` (the `align_max_ambiguity` default), and
the pose errors of those triplets' pairs. The photometric error medians (on the true depth, at
the aligned and at the true poses) tell an alignment stuck away from the truth (the true pose
explains the images better) from one the images cannot resolve.

`--compare-retry` adds a second table: the same alignment without the retry of far-off pairs
(`align_triplets(retry=False)`), per split, the triplets pinned down (ambiguity under the bar)
without and with it, how many of those pinned without it moved, the mean error, and the
retry's cost.

    .venv/bin/python benchmarks/alignment.py --model default --session held-91 --session simple-1
    .venv/bin/python benchmarks/alignment.py --model default --session held-83 --compare-retry
    .venv/bin/python benchmarks/alignment.py --model default --session held-91 --steps 30 \
        --pose-from default --no-true-depth      # started at the bundled PoseNet's motions
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from selftof.data.dataset import TripletDataset
from selftof.evaluation.pose import pose_errors, source_relative_poses
from selftof.models.loading import load_depth_model, load_pose_net
from selftof.train.config import TrainConfig
from selftof.train.pose_alignment import ALIGN_STEPS, align_relative_poses, align_triplets


def session_errors(
    session: Path,
    model: str,
    steps: int,
    bar: float,
    pose_from: str | None = None,
    true_depth: bool = True,
) -> dict[str, Any]:
    """Return the pose errors of the alignment on the model's depth and (`true_depth`) on the
    true depth, and the motion ambiguities on the model's depth with the errors of the triplets
    under `bar`; `pose_from`: a checkpoint whose PoseNet starts each pair on the model's depth,
    as a fine-tune from an init with a trained PoseNet does (`align_from_posenet`)."""
    dataset = TripletDataset(session, "train", poses=True)
    if not dataset.has_gt:
        raise SystemExit(f"{session} has no ground-truth depth to align on")
    truth = source_relative_poses(
        dataset.frame_poses(dataset.frame_rows.reshape(-1)).reshape(-1, 3, 4, 4)
    )
    start = time.monotonic()
    net = load_depth_model(model).net.float()
    pose = load_pose_net(pose_from) if pose_from is not None else None
    if pose_from is not None and pose is None:
        raise SystemExit(f"{pose_from} holds no PoseNet")
    aligned = align_triplets(net, dataset, steps=steps, pose_net=pose.net if pose else None)
    model_s = time.monotonic() - start
    on_model = source_relative_poses(aligned.world_T_cam)
    model_errors = pose_errors(on_model, truth).summary() or {}
    per_triplet = aligned.ambiguity.max(axis=1)
    pinned = np.tile(per_triplet <= bar, 2)  # source_relative_poses: every t-k pair, then t+k
    pinned_errors = pose_errors(on_model[pinned], truth[pinned]).summary() if pinned.any() else None
    row = {
        "session": session.name,
        "pairs": len(truth),
        "true_translation_mm": float(np.linalg.norm(truth[:, :3, 3], axis=1).mean() * 1000),
        "model": model_errors,
        "ambiguity": float(np.median(per_triplet)),
        "pinned": int(pinned.sum() // 2),
        "triplets": len(per_triplet),
        "pinned_errors": pinned_errors,
        "model_s": model_s,
    }
    if not true_depth:
        return row
    items = [dataset[i] for i in range(len(dataset))]
    images = torch.stack([it["images"] for it in items])
    K = torch.stack([it["K"] for it in items])
    depth = torch.stack([it["gt_depth_m"] for it in items])
    on_true_depth = [
        align_relative_poses(images[:, 1], images[:, s], depth, K, steps=steps) for s in (0, 2)
    ]
    on_truth = np.concatenate([a.src_T_tgt.double().numpy() for a in on_true_depth])
    pairs = len(dataset)
    at_true_pose = [  # steps=0 from the true pose: the error there
        align_relative_poses(
            images[:, 1],
            images[:, s],
            depth,
            K,
            steps=0,
            init_src_T_tgt=torch.from_numpy(truth[i * pairs : (i + 1) * pairs]).float(),
        ).error
        for i, s in enumerate((0, 2))
    ]
    return {
        **row,
        "true_depth": pose_errors(on_truth, truth).summary() or {},
        "error_aligned_true_depth": float(torch.cat([a.error for a in on_true_depth]).median()),
        "error_true_pose": float(torch.cat(at_true_pose).median()),
    }


def retry_effect(session: Path, model: str, steps: int, bar: float) -> list[dict[str, Any]]:
    """Per split of `session`: the alignment on the model's depth without and with the retry of
    far-off pairs; triplets pinned down (ambiguity under `bar`) by each, how many of those
    pinned without it changed poses, the mean aligned error of each and the seconds each took."""
    net = load_depth_model(model).net.float()
    rows = []
    for split in ("train", "val"):
        dataset = TripletDataset(session, split)
        if len(dataset) == 0:
            continue
        began = time.monotonic()
        first = align_triplets(net, dataset, steps=steps, retry_ambiguity=bar, retry=False)
        middle = time.monotonic()
        both = align_triplets(net, dataset, steps=steps, retry_ambiguity=bar)
        end = time.monotonic()
        pinned_first = first.ambiguity.max(axis=1) <= bar
        moved = np.abs(first.world_T_cam - both.world_T_cam).max(axis=(1, 2, 3)) > 0
        rows.append(
            {
                "session": session.name,
                "split": split,
                "triplets": len(dataset),
                "pinned_without": int(pinned_first.sum()),
                "pinned_with": int((both.ambiguity.max(axis=1) <= bar).sum()),
                "pinned_moved": int((moved & pinned_first).sum()),
                "error_without": float(first.error.mean()),
                "error_with": float(both.error.mean()),
                "retry_s": max(0.0, (end - middle) - (middle - began)),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="default", help="the --init model whose depth is used")
    parser.add_argument("--session", type=Path, action="append", required=True)
    parser.add_argument("--steps", type=int, default=ALIGN_STEPS, help="Adam steps per level")
    parser.add_argument(
        "--max-ambiguity",
        type=float,
        default=TrainConfig.align_max_ambiguity,
        help="the align_max_ambiguity bar a fine-tune trains under",
    )
    parser.add_argument("--threads", type=int, default=int(os.environ.get("OMP_NUM_THREADS", 1)))
    parser.add_argument(
        "--compare-retry", action="store_true", help="also align without the retry and compare"
    )
    parser.add_argument(
        "--pose-from", help="a checkpoint whose PoseNet starts each alignment (align_from_posenet)"
    )
    parser.add_argument(
        "--no-true-depth", action="store_true", help="skip the alignment on the true depth"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(
        "| session | pairs | true translation mm | rot° (model depth) | tr° (model depth) "
        "| rot° (true depth) | tr° (true depth) | median ambiguity | triplets trained "
        "| rot° / tr° of those | align s | error aligned / at true pose (true depth) |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for session in args.session:
        r = session_errors(
            session,
            args.model,
            args.steps,
            args.max_ambiguity,
            args.pose_from,
            not args.no_true_depth,
        )
        m, p = r["model"], r["pinned_errors"]
        t = r.get("true_depth", {"rot_deg": float("nan"), "tr_deg": float("nan")})
        kept = f"{p['rot_deg']:.2f} / {p['tr_deg']:.1f}" if p else "none"
        photometric = (
            f"{r['error_aligned_true_depth']:.4f} / {r['error_true_pose']:.4f}"
            if "error_true_pose" in r
            else "not run"
        )
        print(
            f"| {r['session']} | {r['pairs']} | {r['true_translation_mm']:.0f} | "
            f"{m['rot_deg']:.2f} | {m['tr_deg']:.1f} | {t['rot_deg']:.2f} | {t['tr_deg']:.1f} | "
            f"{r['ambiguity']:.2f} | {r['pinned']}/{r['triplets']} | {kept} | "
            f"{r['model_s']:.0f} | {photometric} |",
            flush=True,
        )
    if not args.compare_retry:
        return 0
    print(
        "\n| session | split | triplets | pinned without retry -> with | pinned ones moved "
        "| mean error without -> with | retry s |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for session in args.session:
        for row in retry_effect(session, args.model, args.steps, args.max_ambiguity):
            print(
                f"| {row['session']} | {row['split']} | {row['triplets']} | "
                f"{row['pinned_without']} -> {row['pinned_with']} | {row['pinned_moved']} | "
                f"{row['error_without']:.4f} -> {row['error_with']:.4f} | {row['retry_s']:.0f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
