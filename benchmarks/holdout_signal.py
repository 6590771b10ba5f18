"""Does the zone hold-out rank methods and checkpoints as the true abs_rel does?

On simulated sessions with ground truth, every method (the classic baselines over a guided-filter
sweep, and each given model checkpoint) is scored twice by `selftof evaluate`'s library call: the
true abs_rel against ground truth (SR 0, all pixels), the ground-truth-free zone hold-out
abs_rel (`selftof.evaluation.holdout`), and the true abs_rel of the hold-out's own predictions on
the hidden zones' pixels. The script prints, per room, the Spearman rank correlation of the
hold-out with each truth over the methods, and the means; and with `--plot` draws hold-out against
true abs_rel, one colour per room. Results are written to `--out` as JSON.

    .venv/bin/python benchmarks/holdout_signal.py --rooms /tmp/eval/held-9{1,2,3} \\
        --model default=default --model step500=/tmp/final-ckpts/step-500.pt \\
        --max-frames 40 --out /tmp/holdout.json --plot docs/images/holdout_signal.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import NamedMethod

GUIDED_SWEEP = ((2, 1.0), (5, 1.0), (8, 1e-4), (16, 1e-4), (4, 1e-2))
"""Guided-filter settings scored as methods of their own (a spread of classic accuracies)."""


def spearman(xs: list[float], ys: list[float]) -> float:
    """Return Spearman's rank correlation (average ranks for ties)."""
    import numpy as np

    def ranks(values: list[float]) -> Any:
        order = np.argsort(values, kind="stable")
        out = np.empty(len(values))
        out[order] = np.arange(len(values), dtype=float)
        arr = np.asarray(values)
        for value in np.unique(arr):
            tie = arr == value
            out[tie] = out[tie].mean()
        return out

    rx, ry = ranks(xs), ranks(ys)
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def score_room(room: Path, models: dict[str, str], max_frames: int, out_dir: Path) -> list[Any]:
    """Return [method, true abs_rel, hold-out abs_rel] for every method on one room."""
    from selftof.data.frames import GroundTruthFrames
    from selftof.inference.estimate import ModelEstimator
    from selftof.inference.evaluate import EvaluateConfig
    from selftof.inference.evaluate_run import run_evaluation
    from selftof.models.loading import load_depth_model

    grid = GroundTruthFrames(room).grid
    methods = [
        NamedMethod(name, ModelEstimator(load_depth_model(path, "cpu"), grid=grid), label=name)
        for name, path in models.items()
    ]
    cfg = EvaluateConfig(
        methods=("nearest", "bilinear", "guided"),
        guided_sweep=GUIDED_SWEEP,
        max_frames=max_frames,
        holdout_max_frames=max_frames,
        figure_frames=0,
    )
    summary = run_evaluation(
        room, cfg, out_dir=out_dir / f"{room.name}.eval", force=True, methods=methods
    )
    assert summary.evaluation is not None
    true = {
        row.method: row.metrics["abs_rel"]
        for row in summary.evaluation.rows
        if row.region == "all" and row.metrics is not None
    }
    held = {row.method: row.metrics for row in summary.holdout_rows if row.metrics}
    return [
        [m, true[m], held[m]["abs_rel"], held[m].get("true_abs_rel", float("nan"))]
        for m in true
        if m in held
    ]


TRUTHS = {
    1: "true abs_rel (SR 0, all pixels, against ground truth)",
    3: "true abs_rel of the same predictions on the hidden zones' pixels",
}
"""Result columns the plot can put on its x axis, and their axis titles."""


def plot(results: dict[str, list[Any]], path: Path, column: int = 3) -> None:
    """Scatter the hold-out abs_rel against a true abs_rel (`TRUTHS`), a colour per room."""
    import cv2
    import numpy as np

    from selftof.evaluation.figures import PALETTE, write_png

    width, height, margin = 760, 560, 70
    out = np.full((height, width, 3), 255, np.uint8)
    points = [(r[column], r[2]) for rows in results.values() for r in rows]
    tx = [p[0] for p in points]
    hy = [p[1] for p in points]
    x_lo, x_hi = min(tx) * 0.95, max(tx) * 1.05
    y_lo, y_hi = min(hy) * 0.95, max(hy) * 1.05
    font = cv2.FONT_HERSHEY_SIMPLEX

    def px(v: float) -> int:
        return round(margin + (v - x_lo) / (x_hi - x_lo) * (width - 2 * margin))

    def py(v: float) -> int:
        return round(height - margin - (v - y_lo) / (y_hi - y_lo) * (height - 2 * margin))

    cv2.rectangle(out, (margin, margin), (width - margin, height - margin), (0, 0, 0), 1)
    for i, (room, rows) in enumerate(results.items()):
        colour = PALETTE[i % len(PALETTE)]
        for row in rows:
            cv2.circle(out, (px(row[column]), py(row[2])), 5, colour, -1, cv2.LINE_AA)
        rho = spearman([r[column] for r in rows], [r[2] for r in rows])
        cv2.putText(
            out,
            f"{room}: Spearman {rho:.2f}",
            (margin + 10, margin + 20 + 18 * i),
            font,
            0.45,
            colour,
            1,
            cv2.LINE_AA,
        )
    for value in np.linspace(x_lo, x_hi, 5):
        cv2.putText(
            out,
            f"{value:.3f}",
            (px(value) - 20, height - margin + 18),
            font,
            0.4,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    for value in np.linspace(y_lo, y_hi, 5):
        cv2.putText(out, f"{value:.3f}", (8, py(value) + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(
        out,
        TRUTHS[column],
        (margin, height - 20),
        font,
        0.5,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    cv2.putText(
        out,
        "zone hold-out abs_rel (no ground truth)",
        (margin, margin - 20),
        font,
        0.5,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    write_png(path, out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rooms", type=Path, nargs="+", required=True, help="dataset folders")
    parser.add_argument("--model", action="append", default=[], help="name=checkpoint")
    parser.add_argument("--max-frames", type=int, default=40)
    parser.add_argument("--out", type=Path, required=True, help="results JSON")
    parser.add_argument("--plot", type=Path, help="PNG of hold-out against true abs_rel")
    args = parser.parse_args(argv)
    models = dict(item.split("=", 1) for item in args.model)
    work = args.out.with_suffix(".evals")
    work.mkdir(parents=True, exist_ok=True)
    results: dict[str, list[Any]] = {}
    for room in args.rooms:
        print(
            f"scoring {len(models) + 3 + len(GUIDED_SWEEP) - 1} methods on {room.name} ...",
            flush=True,
        )
        results[room.name] = score_room(room, models, args.max_frames, work)
    rhos, rhos_hidden = {}, {}
    for room, rows in results.items():
        rhos[room] = spearman([r[1] for r in rows], [r[2] for r in rows])
        rhos_hidden[room] = spearman([r[3] for r in rows], [r[2] for r in rows])
        print(
            f"\n{room}: Spearman of the hold-out with the true abs_rel {rhos[room]:.3f}, with the "
            f"true abs_rel on the hidden zones {rhos_hidden[room]:.3f} ({len(rows)} methods)"
        )
        print(f"{'method':<22} {'true abs_rel':>12} {'hold-out':>9} {'true, hidden zones':>18}")
        for name, true, held, hidden in sorted(rows, key=lambda r: r[1]):
            print(f"{name:<22} {true:>12.4f} {held:>9.4f} {hidden:>18.4f}")
    mean = sum(rhos.values()) / len(rhos)
    mean_hidden = sum(rhos_hidden.values()) / len(rhos_hidden)
    print(
        f"\nmean Spearman over {len(rhos)} rooms: {mean:.3f} (true abs_rel), "
        f"{mean_hidden:.3f} (true abs_rel on the hidden zones)"
    )
    args.out.write_text(
        json.dumps(
            {
                "rooms": results,
                "spearman": rhos,
                "mean": mean,
                "spearman_hidden": rhos_hidden,
                "mean_hidden": mean_hidden,
            },
            indent=2,
        )
    )
    if args.plot:
        plot(results, args.plot, column=3)
        overall = args.plot.with_name(args.plot.stem + "_all" + args.plot.suffix)
        plot(results, overall, column=1)
        print(f"wrote {args.plot} (against the truth on the hidden zones) and {overall}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
