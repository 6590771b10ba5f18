"""Self-supervised fine-tuning on each session's own frames: does it pay, does the signal see it?

For every session dataset (simulated, so ground truth exists, but training never reads it): score
the starting model with `selftof evaluate` (abs_rel against ground truth at SR 0, the zone
hold-out, and the PoseNet's pose errors when the model has one), fine-tune it exactly as a user
would (`selftof train DS -o RUN --init MODEL --preset cpu --max-steps N`, self-supervised, with
the fine-tuning defaults it applies and says), and score the fine-tuned model the same way
(`--also-last`: the candidates it did not keep too, its last weights and the blend of its start
and last that `keep_blend` measures). Runs
`--jobs` sessions at once, each with `--threads` torch threads. Prints a Markdown table; results
and every run are kept in `--work` (a finished session is not run again).

    .venv/bin/python benchmarks/finetune_study.py --work /tmp/ft --model default \\
        --session /tmp/eval/held-91 --session /tmp/eval/simple-1 --steps 300 --jobs 2

`--set KEY=VALUE` is passed to every `selftof train` (e.g. to compare fine-tuning settings).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any


def _selftof(args: list[str], threads: int, log: Path) -> float:
    """Run one selftof command (output to `log`); return its wall time in seconds."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    start = time.monotonic()
    with log.open("a") as out:
        out.write(f"$ selftof {' '.join(args)}\n")
        out.flush()
        subprocess.run(
            [sys.executable, "-m", "selftof_cli", *args],
            check=True,
            stdout=out,
            stderr=out,
            env=env,
        )
    return time.monotonic() - start


def _scores(eval_dir: Path) -> dict[str, Any]:
    """abs_rel (SR 0, all pixels), the zone hold-out abs_rel and pose errors of the model."""
    data = json.loads((eval_dir / "metrics.json").read_text())
    out: dict[str, Any] = {}
    for row in data["results"]:
        if row["method"] == "selftof" and row["drop_rate"] == 0 and row["region"] == "all":
            out["abs_rel"] = row["abs_rel"]
    for row in data.get("zone_holdout", []):
        if row["method"] == "selftof":
            out["holdout_abs_rel"] = row.get("abs_rel")
    pose = (data.get("pose") or {}).get("results") or []
    if pose:
        out["rot_deg"], out["tr_deg"] = pose[0]["rot_deg"], pose[0]["tr_deg"]
    return out


def aligned_pose_errors(session: Path, run: Path) -> dict[str, float] | None:
    """Rotation and translation-direction errors (degrees, means) of the poses a
    `pose_source=aligned` run aligned, against the session's true poses (None when the run has
    no aligned poses or the session no poses): the poses that fine-tune trained with."""
    import numpy as np

    from selftof.data.dataset import TripletDataset
    from selftof.evaluation.pose import pose_errors, source_relative_poses
    from selftof.train.trainer import ALIGNED_POSES_FILE

    path = run / ALIGNED_POSES_FILE
    if not path.is_file():
        return None
    pred, true = [], []
    with np.load(path, allow_pickle=False) as data:
        for split in ("train", "val"):
            if split not in data:
                continue
            dataset = TripletDataset(session, split, poses=True)
            truth = dataset.frame_poses(dataset.frame_rows.reshape(-1)).reshape(-1, 3, 4, 4)
            pred.append(source_relative_poses(data[split]))
            true.append(source_relative_poses(truth))
    if not pred:
        return None
    summary = pose_errors(np.concatenate(pred), np.concatenate(true)).summary()
    return None if summary is None else {"rot_deg": summary["rot_deg"], "tr_deg": summary["tr_deg"]}


def study_session(
    session: Path,
    model: str,
    steps: int,
    work: Path,
    threads: int,
    sets: list[str],
    also_last: bool = False,
) -> dict[str, Any]:
    """Score, fine-tune and score again one session; return the figures. `also_last`: when the
    fine-tune kept other weights than its last, score the last ones too (`result["last"]`)."""
    from selftof.io.checkpoint import load_checkpoint
    from selftof.models.loading import LAST_CHECKPOINT

    folder = work / session.name
    done = folder / "result.json"
    if done.is_file():
        return dict(json.loads(done.read_text()))
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / "log.txt"
    before = _evaluate(session, model, folder, "before", threads, log)
    run = folder / "run"
    extra = [x for item in sets for x in ("--set", item)]
    seconds = _selftof(
        [
            "train",
            str(session),
            "-o",
            str(run),
            "--init",
            model,
            "--preset",
            "cpu",
            "--max-steps",
            str(steps),
            "--force",
            *extra,
        ],
        threads,
        log,
    )
    after = _evaluate(session, str(run), folder, "after", threads, log)
    selection = load_checkpoint(run / "model.pt").get("selection")
    result = {
        "session": session.name,
        "before": before,
        "after": after,
        "train_s": seconds,
        "selection": selection,
    }
    aligned = aligned_pose_errors(session, run)
    if aligned is not None:
        result["aligned_pose"] = aligned
    best = (selection or {}).get("best") or {}
    kept_weights = (selection or {}).get("kept_weights")
    trained = bool(selection) and (selection.get("last") or {}).get("step") != (
        selection.get("start") or {}
    ).get("step")
    if also_last and selection and selection.get("kept") and trained:
        if best.get("step") != steps or kept_weights == "blend":
            last = str(run / LAST_CHECKPOINT)
            result["last"] = _evaluate(session, last, folder, "last", threads, log)
        share = selection.get("blend_share")
        if share and kept_weights != "blend":
            blend_file = folder / "blend.pt"
            write_blend(run, model, float(share), blend_file)
            result["blend"] = _evaluate(session, str(blend_file), folder, "blend", threads, log)
            blend_file.unlink()
    done.write_text(json.dumps(result, indent=2))
    return result


def _evaluate(
    session: Path, model: str, folder: Path, name: str, threads: int, log: Path
) -> dict[str, Any]:
    """`selftof evaluate` a model (a name, run folder or checkpoint) on the session, into
    folder/eval-NAME; its scores."""
    out = folder / f"eval-{name}"
    common = ["--methods", "selftof", "--figure-frames", "0"]
    _selftof(
        ["evaluate", str(session), "--model", model, "-o", str(out), "--force", *common],
        threads,
        log,
    )
    return _scores(out)


def write_blend(run: Path, model: str, share: float, out: Path) -> None:
    """Write the blend of the --init model's weights and the run's last weights (`share` of
    the last; selftof.train.selection.blend_states) as a checkpoint `selftof evaluate` reads:
    the candidate a start_or_last fine-tune measures besides its two ends."""
    from selftof.config import from_dict
    from selftof.io.checkpoint import load_checkpoint, save_checkpoint
    from selftof.models.loading import LAST_CHECKPOINT, load_init_weights
    from selftof.train.config import TrainConfig
    from selftof.train.selection import blend_states
    from selftof.train.system import SelfToFSystem

    cfg = from_dict(TrainConfig, json.loads((run / "config.json").read_text()))
    system = SelfToFSystem(cfg.model, cfg.loss, cfg.objective, cfg.pose_source)
    load_init_weights(system, model)
    last = load_checkpoint(run / LAST_CHECKPOINT)
    record = {k: v for k, v in last.items() if k not in ("optimizer", "scaler", "rng")}
    record["model"] = blend_states(system.state_dict(), last["model"], share)
    save_checkpoint(out, record)


def markdown(results: list[dict[str, Any]], steps: int) -> str:
    """One row per session: abs_rel before/after and change, hold-out, pose errors after (of
    the fine-tuned PoseNet, or of the aligned poses a pose_source=aligned run trained with), the
    step kept (a blend of the start and the last: `blend of 0 and N`), and the true abs_rel of
    the candidates it did not keep, when scored (`--also-last`: the last weights, the blend)."""
    lines = [
        f"| session | abs_rel before | after {steps} steps | change | hold-out before | after "
        "| rot° after | tr° after | kept step | candidates not kept |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    changes = []

    def fmt(value: Any, spec: str) -> str:
        return "-" if value is None else format(value, spec)

    for r in results:
        b, a = r["before"], r["after"]
        change = a["abs_rel"] / b["abs_rel"] - 1
        changes.append(change)
        selection = r.get("selection") or {}
        kept: Any = (selection.get("best") or {}).get("step") if selection.get("kept") else None
        if selection.get("kept_weights") == "blend":
            kept = f"blend of 0 and {kept}"
        last = (r.get("last") or {}).get("abs_rel")
        last_text = "-" if last is None else f"{last:.4f} ({last / b['abs_rel'] - 1:+.1%})"
        blend = (r.get("blend") or {}).get("abs_rel")
        if blend is not None:
            blend_text = f"blend {blend:.4f} ({blend / b['abs_rel'] - 1:+.1%})"
            last_text = blend_text if last is None else f"{last_text}; {blend_text}"
        pose = a if a.get("rot_deg") is not None else r.get("aligned_pose") or {}
        lines.append(
            f"| {r['session']} | {b['abs_rel']:.4f} | {a['abs_rel']:.4f} | {change:+.1%} | "
            f"{fmt(b.get('holdout_abs_rel'), '.4f')} | {fmt(a.get('holdout_abs_rel'), '.4f')} | "
            f"{fmt(pose.get('rot_deg'), '.2f')} | {fmt(pose.get('tr_deg'), '.1f')} | "
            f"{fmt(kept, '')} | {last_text} |"
        )
    if changes:
        mean = sum(changes) / len(changes)
        lines.append(f"| **mean** | | | **{mean:+.1%}** | | | | | | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--model", default="default", help="the --init model")
    parser.add_argument("--session", type=Path, action="append", required=True)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="torch threads per session")
    parser.add_argument("--set", dest="sets", action="append", default=[])
    parser.add_argument(
        "--also-last",
        action="store_true",
        help="also score the candidates a fine-tune did not keep: its last weights, and the "
        "blend of its start and last (keep_blend)",
    )
    args = parser.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    with concurrent.futures.ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = [
            pool.submit(
                study_session,
                s,
                args.model,
                args.steps,
                args.work,
                args.threads,
                args.sets,
                args.also_last,
            )
            for s in args.session
        ]
        results = [f.result() for f in futures]
    table = markdown(results, args.steps)
    (args.work / "table.md").write_text(table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
