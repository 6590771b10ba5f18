"""Scaling study of supervised pretraining: what moves held-out accuracy against the best classic.

Each point trains SelfToF* with the residual head on the tuned guided filter, supervised on the
simulated ground truth of every frame (`objective=supervised`, `samples` auto = frames), from a
corpus made by `scripts/room_corpus.py` (shards of rooms), then scores it on held-out rooms
against nearest, bilinear and the guided filter (the published setting and the setting tuned on
a validation room), per room, at SR 0 and 0.4. A point is `name:key=value,...` with keys
`rooms` (how many of the corpus's rooms, whole shards), `steps`, `size` (model input: 128 uses
`--corpus`'s shards, any other size `--corpus-<size>`), `aug` (photometric augmentation
probability) and `drop` (training drop rate); runs and results are cached in `--work`.

    .venv/bin/python benchmarks/scaling.py --work /tmp/scaling \\
        --corpus /tmp/corpus/ds --held /tmp/eval/held-9{1,2,3,4,5,6} \\
        --point rooms24:rooms=24,steps=400 --point rooms96:rooms=96,steps=400 \\
        --point rooms384:rooms=384,steps=400 --point aug:rooms=384,steps=400,aug=0.5 \\
        --run final=/tmp/final-run --plot docs/images/scaling.png

`--run name=DIR` scores an existing run (e.g. the default model's, and its periodic checkpoints
with `DIR/checkpoints/step-N.pt`) beside the points. The PNG plots abs_rel / best classic against
training steps, one line per room count, and marks the other points.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import NamedMethod, machine, train_cached, write_json

GUIDED_TUNED = (8, 1e-4)
"""(radius px at 128 px, eps) of the guided filter chosen on validation room 81 (model card):
the best of radius 2-12 x eps 1e-5..1 at SR 0, all pixels."""
RATES = (0.0, 0.4)
"""Drop rates scored."""


@dataclasses.dataclass(frozen=True)
class Point:
    name: str
    rooms: int
    steps: int
    size: int = 128
    aug: float = 0.0
    drop: float = 0.2


def parse_point(text: str) -> Point:
    name, _, spec = text.partition(":")
    values: dict[str, Any] = {}
    for item in filter(None, spec.split(",")):
        key, _, value = item.partition("=")
        kinds = {"rooms": int, "steps": int, "size": int, "aug": float, "drop": float}
        if key not in kinds:
            raise SystemExit(f"--point {text}: unknown key {key!r}")
        values[key] = kinds[key](value)
    if not name or "rooms" not in values or "steps" not in values:
        raise SystemExit(f"--point {text}: need name:rooms=N,steps=N[,size,aug,drop]")
    return Point(name, **values)


def train_config(point: Point, guided: tuple[int, float], seed: int = 0) -> Any:
    """The training config of a point: cpu preset, SelfToF*, residual head on the guided
    filter at the tuned setting (radius given at 128 px, so doubled for the 256 px reference)."""
    from selftof.models.config import model_preset
    from selftof.train.config import train_preset

    model = model_preset(
        "selftof-star",
        head="residual",
        residual_base="guided",
        residual_guided_radius_px=guided[0] * 2,
        residual_guided_eps=guided[1],
        residual_guide_range=1.0,
    )
    base = train_preset("cpu", "selftof-star")
    return dataclasses.replace(
        base,
        model=model,
        objective="supervised",
        height=point.size,
        width=point.size,
        drop_rate=point.drop,
        photometric_aug=point.aug,
        max_steps=point.steps,
        epochs=10_000,
        save_every_steps=500,
        seed=seed,
    )


def shards_for(corpus: Path, rooms: int) -> list[Path]:
    shards = sorted(p for p in corpus.glob("shard-*") if (p / "manifest.json").is_file())
    chosen, total = [], 0
    for shard in shards:
        if total >= rooms:
            break
        chosen.append(shard)
        total += len(json.loads((shard / "manifest.json").read_text())["sources"])
    if total < rooms:
        raise SystemExit(f"{corpus} holds {total} ingested rooms, fewer than {rooms}")
    return chosen


def score(
    held: list[Path],
    models: dict[str, Path],
    guided: tuple[int, float],
    max_frames: int,
    cache: Path | None = None,
) -> dict[str, Any]:
    """Score every model and the classic methods on each held-out room; return per-room and
    mean abs_rel per (method, rate, region). With `cache`, each (room, method group) result
    is kept there as JSON (keyed by the model file, its size and time, and the frame count),
    so a later call with more models scores only the new ones."""
    import hashlib

    from selftof.data.frames import GroundTruthFrames
    from selftof.evaluation.baselines import BaselineConfig
    from selftof.inference.estimate import ModelEstimator
    from selftof.inference.evaluate import EvaluateConfig
    from selftof.inference.evaluate_run import run_evaluation
    from selftof.models.loading import load_depth_model

    def rows_of(room: Path, classic: bool, name: str | None, path: Path | None) -> list[Any]:
        ident = f"{room.resolve()}|{max_frames}|{guided}|{classic}|{name}"
        if path is not None:
            stat = path.stat()
            ident += f"|{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}"
        key = hashlib.sha256(ident.encode()).hexdigest()[:16]
        hit = cache / f"{room.name}-{name or 'classic'}-{key}.json" if cache else None
        if hit is not None and hit.is_file():
            return list(json.loads(hit.read_text()))
        methods = []
        if name is not None and path is not None:
            grid = GroundTruthFrames(room, "all").grid
            inner = ModelEstimator(load_depth_model(path, "cpu"), grid=grid)
            methods.append(NamedMethod(name, inner, label=name))
        cfg = EvaluateConfig(
            methods=("nearest", "bilinear", "guided") if classic else ("nearest",),
            drop_rates=RATES,
            max_frames=max_frames,
            figure_frames=0,
            guided_sweep=((5, 1.0), guided),
            baselines=BaselineConfig(),
        )
        summary = run_evaluation(
            room,
            cfg,
            out_dir=room.with_name(room.name + ".scaling-eval"),
            force=True,
            methods=methods,  # type: ignore[arg-type]
        )
        rows = [
            [row.method, row.drop_rate, row.region, float(row.metrics["abs_rel"])]
            for row in summary.evaluation.rows
            if row.metrics is not None
            and row.region != "in_zone"
            and (classic or row.method == name)
        ]
        if hit is not None:
            hit.parent.mkdir(parents=True, exist_ok=True)
            hit.write_text(json.dumps(rows))
        return rows

    per_room: dict[str, dict[str, float]] = {}
    for room in held:
        rows = rows_of(room, True, None, None)
        for name, path in models.items():
            print(f"scoring {name} on {room.name} ...", flush=True)
            rows += rows_of(room, False, name, path)
        for method, rate, region, value in rows:
            key = f"{method}|{rate:g}|{region}"
            per_room.setdefault(key, {})[room.name] = value
    classic = ["nearest", "bilinear", "guided@r5,eps1", f"guided@r{guided[0]},eps{guided[1]:g}"]
    out: dict[str, Any] = {"per_room": per_room, "mean": {}, "ratio": {}, "rooms_won": {}}
    for key, rooms in per_room.items():
        out["mean"][key] = sum(rooms.values()) / len(rooms)
    for rate in RATES:
        for region in ("all", "out_of_zone"):
            suffix = f"|{rate:g}|{region}"
            best_keys = [c + suffix for c in classic if c + suffix in out["mean"]]
            if not best_keys:
                continue
            best = min(best_keys, key=lambda k: out["mean"][k])
            out["best_classic" + suffix] = best.split("|")[0]
            for name in models:
                key = name + suffix
                if key in out["mean"]:
                    out["ratio"][key] = out["mean"][key] / out["mean"][best]
                    won = 0
                    for room, value in per_room[key].items():
                        best_room = min(per_room[k][room] for k in best_keys)
                        won += int(value < best_room)
                    out["rooms_won"][key] = won
    return out


def per_room_markdown(results: dict[str, Any], models: list[str], guided: tuple[int, float]) -> str:
    """Return a Markdown table per (rate, region): abs_rel per room of every method, the best
    classic per room, and each model's ratio to it."""
    tuned = f"guided@r{guided[0]},eps{guided[1]:g}"
    classic = ["nearest", "bilinear", "guided@r5,eps1", tuned]
    out = []
    for rate in RATES:
        for region in ("all", "out_of_zone"):
            suffix = f"|{rate:g}|{region}"
            if "nearest" + suffix not in results["per_room"]:
                continue
            rooms = sorted(results["per_room"]["nearest" + suffix])
            what = "all pixels" if region == "all" else "pixels of the dropped zones"
            out.append(
                f"**SR {rate:g}, {what}** (abs_rel per room; ratio to that room's best "
                "classic method)\n"
            )
            out.append("| method | " + " | ".join(rooms) + " | mean |")
            out.append("| --- |" + " ---: |" * (len(rooms) + 1))
            per = results["per_room"]
            best_room = {
                r: min(per[c + suffix][r] for c in classic if c + suffix in per) for r in rooms
            }
            for name in [*classic, *models]:
                if name + suffix not in per:
                    continue
                cells = []
                for r in rooms:
                    v = per[name + suffix][r]
                    cells.append(
                        f"{v:.4f}" + (f" ({v / best_room[r]:.2f}x)" if name in models else "")
                    )
                mean = results["mean"][name + suffix]
                ratio = results["ratio"].get(name + suffix)
                tail = f"{mean:.4f}" + (f" ({ratio:.3f}x)" if ratio is not None else "")
                label = {
                    "guided@r5,eps1": "guided (published: 5 px, eps 1)",
                    tuned: f"guided (tuned: {guided[0]} px, eps {guided[1]:g})",
                }.get(name, name)
                out.append(f"| {label} | " + " | ".join(cells) + f" | {tail} |")
            out.append("")
    return "\n".join(out) + "\n"


def plot(
    results: dict[str, Any],
    points: list[Point],
    steps_of: dict[str, int],
    path: Path,
    labels: dict[str, str] | None = None,
) -> None:
    """Draw abs_rel / best classic (SR 0 all, SR 0.4 all, SR 0.4 missing zones) per model."""
    import cv2
    import numpy as np

    from selftof.evaluation.figures import PALETTE, write_png

    series = [
        ("SR 0, all pixels", "|0|all"),
        ("SR 0.4, all", "|0.4|all"),
        ("SR 0.4, missing zones", "|0.4|out_of_zone"),
    ]
    names = [n for n in steps_of if any(n + s in results["ratio"] for _, s in series)]
    width, height = 1000, 420 * len(series) // 3 + 160
    panel_w = width // len(series)
    out = np.full((height, width, 3), 255, np.uint8)
    values = [
        results["ratio"][n + s] for n in names for _, s in series if n + s in results["ratio"]
    ]
    lo = min([*values, 0.8]) - 0.02
    hi = max([*values, 1.05]) + 0.02
    font = cv2.FONT_HERSHEY_SIMPLEX
    for p, (title, suffix) in enumerate(series):
        x0, x1, y0, y1 = p * panel_w + 50, (p + 1) * panel_w - 10, 40, height - 140
        cv2.rectangle(out, (x0, y0), (x1, y1), (0, 0, 0), 1)
        cv2.putText(out, title, (x0, y0 - 12), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)

        def py(v: float, y0: int = y0, y1: int = y1) -> int:
            return round(y1 - (v - lo) / (hi - lo) * (y1 - y0))

        for ref, colour in ((1.0, (120, 120, 120)), (0.85, (0, 150, 0))):
            cv2.line(out, (x0, py(ref)), (x1, py(ref)), colour, 1, cv2.LINE_AA)
            cv2.putText(out, f"{ref:g}x", (x0 - 42, py(ref) + 4), font, 0.4, colour, 1)
        for i, name in enumerate(names):
            if name + suffix not in results["ratio"]:
                continue
            v = results["ratio"][name + suffix]
            x = round(x0 + (i + 0.5) / len(names) * (x1 - x0))
            colour = PALETTE[i % len(PALETTE)]
            cv2.circle(out, (x, py(v)), 5, colour, -1, cv2.LINE_AA)
            cv2.putText(out, f"{v:.3f}", (x - 18, py(v) - 9), font, 0.35, colour, 1, cv2.LINE_AA)
    y = height - 120
    for i, name in enumerate(names):
        colour = PALETTE[i % len(PALETTE)]
        spec = next((pt for pt in points if pt.name == name), None)
        label = (
            f"{name}: {spec.rooms} rooms, {spec.steps} steps, {spec.size} px, aug {spec.aug:g}"
            if spec
            else f"{name}: {(labels or {}).get(name, 'a given run')}"
        )
        col, row = divmod(i, (len(names) + 1) // 2)
        cv2.circle(out, (20 + col * 500, y + row * 18), 5, colour, -1, cv2.LINE_AA)
        cv2.putText(out, label, (32 + col * 500, y + row * 18 + 4), font, 0.4, (0, 0, 0), 1)
    cv2.putText(
        out,
        "abs_rel / best classic method, mean of the held-out rooms (lower is better)",
        (20, height - 8),
        font,
        0.45,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    write_png(path, out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--corpus", type=Path, required=True, help="ds/ of room_corpus.py")
    parser.add_argument("--held", type=Path, nargs="+", required=True)
    parser.add_argument("--point", action="append", default=[], type=parse_point)
    parser.add_argument("--run", action="append", default=[], help="NAME=RUN_OR_CHECKPOINT")
    parser.add_argument("--label", action="append", default=[], help="NAME=TEXT for the plot.")
    parser.add_argument("--max-frames", type=int, default=50, help="Per held-out room.")
    parser.add_argument("--guided", default=f"{GUIDED_TUNED[0]},{GUIDED_TUNED[1]:g}")
    parser.add_argument("--train-only", action="store_true")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default).")
    parser.add_argument("--plot", type=Path)
    parser.add_argument("--markdown", type=Path, help="Write per-room tables (Markdown) here.")
    args = parser.parse_args(argv)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    r, e = args.guided.split(",")
    guided = (int(r), float(e))
    args.work.mkdir(parents=True, exist_ok=True)
    models: dict[str, Path] = {}
    steps_of: dict[str, int] = {}
    costs = {}
    for point in args.point:
        corpus = args.corpus if point.size == 128 else args.corpus.with_name(f"ds{point.size}")
        cfg = train_config(point, guided)
        run = args.work / point.name
        costs[point.name] = train_cached(run, shards_for(corpus, point.rooms), cfg)
        models[point.name] = run
        steps_of[point.name] = point.steps
    for item in args.run:
        name, _, path = item.partition("=")
        models[name] = Path(path)
        steps_of[name] = 0
    if args.train_only:
        return 0
    results = score(args.held, models, guided, args.max_frames, args.work / "eval-cache")
    results["machine"] = machine()
    results["costs"] = costs
    results["points"] = [dataclasses.asdict(p) for p in args.point]
    write_json(args.work / "results.json", results)
    for name in models:
        cells = []
        for rate in RATES:
            for region in ("all", "out_of_zone"):
                key = f"{name}|{rate:g}|{region}"
                if key in results["ratio"]:
                    cells.append(
                        f"SR {rate:g} {region}: {results['mean'][key]:.4f} "
                        f"({results['ratio'][key]:.3f}x, {results['rooms_won'][key]}/"
                        f"{len(args.held)} rooms)"
                    )
        print(f"{name}: " + "; ".join(cells))
    for rate in RATES:
        for region in ("all", "out_of_zone"):
            key = f"best_classic|{rate:g}|{region}"
            if key in results:
                mean = results["mean"][f"{results[key]}|{rate:g}|{region}"]
                print(f"best classic SR {rate:g} {region}: {results[key]} {mean:.4f}")
    if args.markdown:
        args.markdown.write_text(per_room_markdown(results, list(models), guided))
        print(f"wrote {args.markdown}")
    if args.plot:
        labels = dict(item.partition("=")[::2] for item in args.label)
        plot(results, args.point, steps_of, args.plot, labels)
        print(f"wrote {args.plot}")
    return 0 if all(math.isfinite(v) for v in results["ratio"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
