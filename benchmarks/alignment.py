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
from selftof.models.loading import load_depth_model
from selftof.train.config import TrainConfig
from selftof.train.pose_alignment import ALIGN_STEPS, align_relative_poses, align_triplets


def session_errors(session: Path, model: str, steps: int, bar: float) -> dict[str, Any]:
    """Return the pose errors of the alignment on the model's depth and on the true depth, and
    the motion ambiguities on the model's depth with the errors of the triplets under `bar`."""
    dataset = TripletDataset(session, "train", poses=True)
    if not dataset.has_gt:
        raise SystemExit(f"{session} has no ground-truth depth to align on")
    truth = source_relative_poses(
        dataset.frame_poses(dataset.frame_rows.reshape(-1)).reshape(-1, 3, 4, 4)
    )
    start = time.monotonic()
    net = load_depth_model(model).net.float()
    aligned = align_triplets(net, dataset, steps=steps)
    model_s = time.monotonic() - start
    on_model = source_relative_poses(aligned.world_T_cam)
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
    model_errors = pose_errors(on_model, truth).summary() or {}
    truth_errors = pose_errors(on_truth, truth).summary() or {}
    per_triplet = aligned.ambiguity.max(axis=1)
    pinned = np.tile(per_triplet <= bar, 2)  # source_relative_poses: every t-k pair, then t+k
    pinned_errors = pose_errors(on_model[pinned], truth[pinned]).summary() if pinned.any() else None
    return {
        "session": session.name,
        "pairs": len(truth),
        "true_translation_mm": float(np.linalg.norm(truth[:, :3, 3], axis=1).mean() * 1000),
        "model": model_errors,
        "true_depth": truth_errors,
        "ambiguity": float(np.median(per_triplet)),
        "pinned": int(pinned.sum() // 2),
        "triplets": len(per_triplet),
        "pinned_errors": pinned_errors,
        "model_s": model_s,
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
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(
        "| session | pairs | true translation mm | rot° (model depth) | tr° (model depth) "
        "| rot° (true depth) | tr° (true depth) | median ambiguity | triplets trained "
        "| rot° / tr° of those | align s | error aligned / at true pose (true depth) |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for session in args.session:
        r = session_errors(session, args.model, args.steps, args.max_ambiguity)
        m, t, p = r["model"], r["true_depth"], r["pinned_errors"]
        kept = f"{p['rot_deg']:.2f} / {p['tr_deg']:.1f}" if p else "none"
        print(
            f"| {r['session']} | {r['pairs']} | {r['true_translation_mm']:.0f} | "
            f"{m['rot_deg']:.2f} | {m['tr_deg']:.1f} | {t['rot_deg']:.2f} | {t['tr_deg']:.1f} | "
            f"{r['ambiguity']:.2f} | {r['pinned']}/{r['triplets']} | {kept} | "
            f"{r['model_s']:.0f} | {r['error_aligned_true_depth']:.4f} / "
            f"{r['error_true_pose']:.4f} |",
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
