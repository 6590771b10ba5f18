"""A pretrained PoseNet on sessions it never saw: its pose errors before any fine-tune.

For every model (a supervised_pose run's checkpoint, or an export with a PoseNet such as the
bundled default) and every session dataset with ground-truth poses, the PoseNet predicts both
source pairs of each triplet (`selftof.inference.evaluate_pose`, as `selftof evaluate` scores
them) and the rotation and translation direction errors are averaged over the pairs. Beside
them: the true motion's mean rotation (what predicting no rotation scores) and, with
`--aligned WORK` (repeatable), the errors of the poses a `benchmarks/finetune_study.py` run
aligned on the same session (its result.json `aligned_pose`; the study's fine-tune of SESSION is in
WORK/SESSION). The paper's NYU figures are 1.5 deg and 30 deg.

    .venv/bin/python benchmarks/pose_pretraining.py --model /tmp/pose-fresh/model.pt \\
        --session /tmp/data/held-91-s1 --session /tmp/data/simple-1-s1 --aligned /tmp/ft-m1
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import _common  # noqa: F401  (OMP wait policy before torch loads)
import numpy as np

PAPER_ROT_DEG = 1.5
PAPER_TR_DEG = 30.0


def true_rotation_deg(session: Path) -> float:
    """Mean rotation angle of the session's true source-target motions (degrees)."""
    from selftof.data.dataset import TripletDataset
    from selftof.evaluation.pose import relative_pose, rotation_error_deg
    from selftof.inference.evaluate_pose import SOURCE_OFFSETS, pose_triplets

    dataset = TripletDataset(session, "all", poses=True)
    rows = dataset.frame_rows[pose_triplets(dataset)]
    world_T_cam = dataset.frame_poses(rows.reshape(-1)).reshape(len(rows), 3, 4, 4)
    truths = np.concatenate(
        [relative_pose(world_T_cam[:, 1], world_T_cam[:, 1 + off]) for off in SOURCE_OFFSETS]
    )
    identity = np.broadcast_to(np.eye(4), truths.shape)
    return float(np.mean(rotation_error_deg(identity, truths)))


def aligned_errors(works: list[Path], session: Path) -> dict[str, float] | None:
    """The aligned poses' errors a finetune_study run recorded for the session, if any (the
    first of the work folders that has the session)."""
    for work in works:
        result = work / session.name / "result.json"
        if result.is_file():
            aligned = json.loads(result.read_text()).get("aligned_pose")
            return dict(aligned) if aligned else None
    return None


def score(model: str, session: Path) -> dict[str, Any]:
    """The PoseNet's mean and median errors on every triplet of the session (no zones dropped)."""
    from selftof.errors import SelftofError
    from selftof.inference.evaluate_pose import evaluate_poses
    from selftof.models.loading import load_pose_net

    pose = load_pose_net(model)
    if pose is None:
        raise SelftofError(f"{model} holds no PoseNet")
    (row,) = evaluate_poses(session, pose, method="selftof", label=model)
    return {"pairs": row.pairs, **(row.metrics or {})}


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: one row per model and session, and each model's mean over the sessions."""
    lines = [
        "| model | session | pairs | true rotation° | rot° mean / median | tr° mean / median "
        "| aligned rot° / tr° |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        aligned = r.get("aligned")
        lines.append(
            f"| {r['model']} | {r['session']} | {r['pairs']} | {r['true_rot_deg']:.2f} "
            f"| {r['rot_deg']:.2f} / {r['rot_deg_median']:.2f} "
            f"| {r['tr_deg']:.1f} / {r['tr_deg_median']:.1f} "
            + (f"| {aligned['rot_deg']:.2f} / {aligned['tr_deg']:.1f} |" if aligned else "| |")
        )
    for model in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == model]
        rot = float(np.mean([r["rot_deg"] for r in mine]))
        tr = float(np.mean([r["tr_deg"] for r in mine]))
        lines.append(
            f"| **{model}** | **mean of {len(mine)}** | | | **{rot:.2f}** | **{tr:.1f}** | |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", action="append", required=True, help="a checkpoint or run")
    parser.add_argument("--session", type=Path, action="append", required=True)
    parser.add_argument(
        "--aligned", type=Path, action="append", default=[], help="finetune_study.py work folders"
    )
    parser.add_argument("--json", type=Path, help="write the rows here too")
    args = parser.parse_args(argv)
    rows = []
    for session in args.session:
        true_rot = true_rotation_deg(session)
        aligned = aligned_errors(args.aligned, session)
        for model in args.model:
            row = {"model": model, "session": session.name, "true_rot_deg": true_rot}
            row.update(score(model, session))
            row["aligned"] = aligned
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    print(table(rows))
    print(f"\nthe paper's NYU figures: rotation {PAPER_ROT_DEG}°, translation {PAPER_TR_DEG}°")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
