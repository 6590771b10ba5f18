"""The photometric signals a fine-tune's keep rule can confirm a change by, on finished studies.

For each session that `benchmarks/finetune_study.py` fine-tuned (its `--work` folder, with
`--also-last`), measure on the session's validation triplets, with the poses the run aligned,
the two validation photometric losses of the starting weights (the `--init` model) and of the
last weights (`checkpoints/last.pt`): the training loss's photometric term (`keep_photometric=
loss`) and the masked one (`keep_photometric=masked`: per-pixel minimum over the sources,
auto-masked; `selftof.train.selection.masked_photometric`). Training does not depend on the keep
rule, so this says what either rule keeps from the same run. Prints a Markdown table: per
session the validation triplets, the fall of each signal (mean, and the standard error over
triplets), the zone hold-out at both ends (the run's own measurements), the true abs_rel change
of the last weights, and which end each rule keeps with the 1 % bar: the loss's photometric with
the hold-out no worse (the rule until 2026-12-23), the masked one alone, and the masked one
alone with a fall of at least two standard errors too (`keep_photometric_sigmas=2`, the
default since 2026-12-24), and that rule with the blend of the start and last weights as a
third candidate (`--blend`, `keep_blend`: of the confirmed candidates the one with the larger
fall), with the blend's signals and true abs_rel (scored with `selftof evaluate` into the
session's `eval-blend` unless the study scored it) and the true change of what it keeps.

    .venv/bin/python benchmarks/keep_signals.py --work /tmp/ft --model default \\
        --session /tmp/eval/held-91 --session /tmp/eval/simple-1

Sessions that trained no step are listed without signals.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

BAR = 0.01
"""The keep rule's `keep_photometric_gain` default."""
SIGMAS = 2.0
"""The keep rule's `keep_photometric_sigmas` default."""
RULE_SIGNALS = ("loss", "masked")
"""`keep_photometric` settings, in the table's order."""


def triplet_signals(
    session: Path, run: Path, model: str, blend: float = 0.0
) -> dict[str, list[float]]:
    """Per validation triplet: the loss and masked photometric of the start and last weights,
    and with `blend` (the last's share) of their blend."""
    import numpy as np
    import torch
    from torch.utils.data import DataLoader

    from selftof.config import from_dict
    from selftof.io.checkpoint import load_checkpoint
    from selftof.models.loading import LAST_CHECKPOINT, load_init_weights
    from selftof.train.batches import open_training_data, to_device
    from selftof.train.config import TrainConfig
    from selftof.train.pose_alignment import AlignedPoses
    from selftof.train.selection import blend_states, masked_photometric
    from selftof.train.system import SelfToFSystem
    from selftof.train.trainer import ALIGNED_POSES_FILE, measured_val_triplets

    cfg = from_dict(TrainConfig, json.loads((run / "config.json").read_text()))
    _, val = open_training_data([session], cfg)
    if val is None:
        raise SystemExit(f"{session} has no validation triplets")
    val = measured_val_triplets(val, cfg, cfg.batch_size)  # those the run aligned and read
    with np.load(run / ALIGNED_POSES_FILE, allow_pickle=False) as data:
        val = AlignedPoses(val, np.asarray(data["val"], np.float64)[: len(val)])  # type: ignore[arg-type]
    system = SelfToFSystem(cfg.model, cfg.loss, cfg.objective, cfg.pose_source)
    losses = {"loss": cfg.loss, "masked": masked_photometric(cfg.loss)}
    out: dict[str, list[float]] = {}
    load_init_weights(system, model)
    start = {k: v.clone() for k, v in system.state_dict().items()}
    last = load_checkpoint(run / LAST_CHECKPOINT)["model"]
    weights = {"start": start, "last": last}
    if blend:
        weights["blend"] = blend_states(start, last, blend)
    for end, state in weights.items():
        system.load_state_dict(state)
        system.eval()
        for name, loss_cfg in losses.items():
            values = []
            with torch.no_grad():
                for batch in DataLoader(val, batch_size=1):
                    batch = to_device(batch, torch.device("cpu"), (cfg.height, cfg.width), False)
                    values.append(float(system(batch, loss_cfg)["photometric"]))
            out[f"{end}_{name}"] = values
    return out


def fall(signals: dict[str, list[float]], name: str, end: str = "last") -> tuple[float, float]:
    """The mean fall of a signal from the start to `end` (last, blend) as a share of its start,
    and its standard error over triplets (the keep rule's own
    `selftof.train.selection.photometric_fall`)."""
    from selftof.train.selection import SignalPoint, photometric_fall

    def point(end: str) -> SignalPoint:
        values = signals[f"{end}_{name}"]
        return SignalPoint(0, None, None, sum(values) / len(values), tuple(values))

    return photometric_fall(point("start"), point(end))


def keeps(falls: dict[str, tuple[float, float]]) -> str:
    """Which candidate the rule with `keep_blend` keeps from the masked falls of `last` and
    `blend`: of those confirmed (the bar and SIGMAS standard errors), the larger fall; none:
    `start` (selftof.train.selection.BestKeeper.measure_blend)."""
    confirmed = {
        end: mean for end, (mean, se) in falls.items() if mean >= BAR and mean >= SIGMAS * se
    }
    return max(confirmed, key=lambda end: confirmed[end]) if confirmed else "start"


def blend_truth(
    session: Path, folder: Path, result: dict[str, Any], model: str, share: float, threads: int
) -> float:
    """The true abs_rel change of the blend of the start and last weights of the study's
    session `folder` (its `result`): the study's when it scored it, else scored now into the
    session's eval-blend (kept for the next time)."""
    import finetune_study

    before = result["before"]["abs_rel"]
    if (result.get("selection") or {}).get("kept_weights") == "blend":
        return float(result["after"]["abs_rel"] / before - 1)
    if result.get("blend"):
        return float(result["blend"]["abs_rel"] / before - 1)
    scores = folder / "eval-blend" / "metrics.json"
    if not scores.is_file():
        blend_file = folder / "blend.pt"
        finetune_study.write_blend(folder / "run", model, share, blend_file)
        log = folder / "log.txt"
        finetune_study._evaluate(session, str(blend_file), folder, "blend", threads, log)
        blend_file.unlink()
    return float(finetune_study._scores(scores.parent)["abs_rel"] / before - 1)


def session_row(
    session: Path, work: Path, model: str, blend: float = 0.0, threads: int = 1
) -> dict[str, Any]:
    """The figures of one studied session (`signals` None when it trained no step)."""
    folder = work / session.name
    result = json.loads((folder / "result.json").read_text())
    selection = result.get("selection") or {}
    start, last = selection.get("start") or {}, selection.get("last") or {}
    before = result["before"]["abs_rel"]
    last_scores = result.get("last") or result["after"]
    if selection.get("kept_weights") == "blend" and not result.get("last"):
        raise SystemExit(f"{session.name}: the study kept the blend; rerun it with --also-last")
    row: dict[str, Any] = {
        "session": session.name,
        "holdout": (start.get("holdout_abs_rel"), last.get("holdout_abs_rel")),
        "truth": last_scores["abs_rel"] / before - 1,
        "signals": None,
    }
    if last.get("step") == start.get("step"):
        return row
    signals = triplet_signals(session, folder / "run", model, blend)
    row["signals"] = signals
    row["triplets"] = len(signals["start_loss"])
    row["falls"] = {name: fall(signals, name) for name in ("loss", "masked")}
    if blend:
        row["blend_fall"] = fall(signals, "masked", "blend")
        row["blend_truth"] = blend_truth(session, folder, result, model, blend, threads)
    return row


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table the module docstring describes."""
    blended = any("blend_fall" in r for r in rows)
    extra = (
        " masked fall of the blend | true abs_rel of the blend | kept with the blend | change |"
        if blended
        else ""
    )
    lines = [
        "| session | val triplets | loss photometric fall | masked fall | hold-out start → end "
        "| true abs_rel of the last weights | kept: loss + hold-out | masked | masked, 2 SE |"
        + extra,
        "| --- | ---: | ---: | ---: | ---: | ---: | --- | --- | --- |"
        + (" ---: | ---: | --- | ---: |" if blended else ""),
    ]
    changes = []
    for r in rows:
        if r["signals"] is None:
            tail = " | | start (no step) | 0.0% |" if blended else ""
            lines.append(f"| {r['session']} | | | | | | start (no step) | start | start |{tail}")
            changes.append(0.0)
            continue
        h0, h1 = r["holdout"]
        holdout_ok = h0 is None or h1 is None or h1 <= h0
        cells = [f"{mean:+.2%} ± {se:.2%}" for mean, se in (r["falls"][n] for n in RULE_SIGNALS)]
        loss, masked = (r["falls"][name][0] >= BAR for name in RULE_SIGNALS)
        masked_mean, masked_se = r["falls"]["masked"]
        kept = [holdout_ok and loss, masked, masked and masked_mean >= SIGMAS * masked_se]
        ends = " | ".join("last" if k else "start" for k in kept)
        tail = ""
        if "blend_fall" in r:
            kept_now = keeps({"last": r["falls"]["masked"], "blend": r["blend_fall"]})
            change = {"start": 0.0, "last": r["truth"], "blend": r["blend_truth"]}[kept_now]
            changes.append(change)
            mean_b, se_b = r["blend_fall"]
            tail = (
                f" {mean_b:+.2%} ± {se_b:.2%} | {r['blend_truth']:+.1%} | {kept_now} | "
                f"{change:+.1%} |"
            )
        lines.append(
            f"| {r['session']} | {r['triplets']} | {cells[0]} | {cells[1]} | {h0:.4f} → {h1:.4f} "
            f"| {r['truth']:+.1%} | {ends} |{tail}"
        )
    if blended and changes:
        mean = sum(changes) / len(changes)
        lines.append("| **mean** | | | | | | | | | | | | **" + f"{mean:+.1%}" + "** |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, finetune_study
    from _common import study_parser

    parser = study_parser(__doc__.split("\n\n")[0])
    parser.add_argument(
        "--blend",
        type=float,
        default=0.5,
        help="the last weights' share of the blend measured as a third candidate (0: none)",
    )
    args = parser.parse_args(argv)
    if not 0.0 <= args.blend < 1.0:
        parser.error(f"--blend must be in [0, 1), got {args.blend}")
    import torch

    torch.set_num_threads(args.threads)
    rows = []
    for session in args.session:
        if not (args.work / session.name / "result.json").is_file():
            print(f"{session.name}: not studied in {args.work} (run finetune_study.py first)")
            return 1
        rows.append(session_row(session, args.work, args.model, args.blend, args.threads))
        print(f"measured {session.name}", file=sys.stderr)
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
