"""`selftof train`: self-supervised SelfToF / SelfToF* training on ingested datasets."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from selftof.train.variants import VARIANTS
from selftof_cli.common import progress_bar

HELP = """\
Train a depth model on ingested datasets: self-supervised (no ground truth needed) by default.

DATASET... are folders written by `selftof ingest`. The run directory gets config.json (the full
resolved config), checkpoints/last.pt (saved every --save-every steps, at an epoch end when the
last save is a minute old, and on Ctrl-C), model.pt (the final weights, for `selftof enhance
--model`), metrics.jsonl and, when tensorboard is installed, TensorBoard events. Any config
field can be set with --set KEY=VALUE (e.g. --set optim.lr=3e-4 --set loss.auto_mask=true
--set model.gff_scale_logits=true).

RUN_DIR is made (with its parents) and never lies in or around a dataset. An existing one is
refused unless --force and it holds a selftof run and nothing else (the old run goes once the new
one starts); an empty folder is used as it is; a run that fails before its first checkpoint
leaves nothing behind (docs/safety.md).

Two levers beyond the paper: --set model.head=residual predicts a correction of the upsampled
zones (the untrained model already equals bilinear upsampling; model.residual_base=guided for the
guided filter), and --set objective=supervised trains on ground-truth depth (simulated sessions)
instead, as a pretraining to fine-tune self-supervised on real logs with --init;
--set objective=supervised_pose then trains the PoseNet alone on ground-truth poses (simulated
sessions have them), so that the fine-tune starts with poses that are already good.
--set pose_source=dataset warps with the camera poses the log recorded (a PoseStamped of the
camera: motion capture, visual-inertial odometry, the simulator) instead of the PoseNet's.
--set pose_source=aligned (with --init) warps with poses found before the run by aligning each
triplet's frames on the init model's depth: no pose topic, no PoseNet (docs/training.md). A
fine-tune (--init, e.g. --init default) does this unless pose_source is set (an init with a
trained PoseNet starts each pair's alignment at its motion where that fits), trains only on the
triplets with a motion the images pin down, each over its pinned sources (align_max_ambiguity,
align_pinned=either; both: only triplets with two), withholds the zones the zone
hold-out hides, and keeps the last weights only if the images confirm them: the masked
validation photometric loss fell by 1 % or more and by two standard errors over the validation
triplets (reserve_holdout_zones=true keep_best=start_or_last keep_photometric_gain=0.01
keep_photometric_sigmas=2): otherwise model.pt is the starting weights, and the command says why
(a short session: ingest it with --stride 1 for enough validation triplets; --set keep_blend=0.5
also weighs the blend of the starting and last weights, half each: docs/training.md);
--set pose_source=posenet trains the PoseNet along (the init's, or a fresh one).

Runs on a GPU when there is one (--device), on the CPU otherwise; under
`torchrun --nproc_per_node N` the same command trains with DistributedDataParallel.

Example:

\b
  selftof train ds/ -o runs/a --preset cpu               # minutes on a laptop CPU
  selftof train ds/ -o runs/star --variant selftof-star --drop-rate 0.4
  selftof train ds/ -o runs/t1 --variant td-dc --preset cpu   # a row of the paper's Table I
  selftof train --list-variants
  selftof train --resume runs/a                          # continue where it stopped
  selftof train sim_ds/ -o runs/pre --set objective=supervised --set model.head=residual
  selftof train real_ds/ -o runs/ft --init runs/pre       # then fine-tune self-supervised
  selftof train sim_ds/ -o runs/pose --init runs/pre --set objective=supervised_pose
  selftof train new_robot_ds/ -o runs/ft --init runs/a/model.pt --epochs 5
  selftof train my_ds/ -o runs/mine --init default --preset cpu --max-steps 300
  selftof train mocap_ds/ -o runs/mc --init default --preset cpu --set pose_source=dataset
  selftof train my_ds/ -o runs/pn --init default --preset cpu --set pose_source=posenet
  torchrun --nproc_per_node 4 -m selftof_cli train ds/ -o runs/big --preset paper
"""


@contextlib.contextmanager
def _run_output(run_dir: Path, inputs: tuple[Any, ...], force: bool, fresh: bool) -> Iterator[None]:
    """Hold the run directory for a new run (`selftof.io.outputs.output_in_place`): an old run
    that --force replaces goes only once this one has started, and a run that fails before its
    first checkpoint leaves nothing behind. Under torchrun only rank 0 does this."""
    from selftof.io.outputs import output_in_place
    from selftof.models.loading import RUN_OUTPUT, run_is_usable

    if not fresh or int(os.environ.get("RANK", "0")) != 0:
        yield
        return
    with output_in_place(run_dir, RUN_OUTPUT, inputs=inputs, force=force, keep=run_is_usable):
        yield


def _list_variants(ctx: click.Context, value: bool) -> None:
    """Print every variant and what it changes, then exit (for --list-variants)."""
    if not value:
        return
    # The registry (selftof.train.variants: data, no torch to import, so `--help` stays fast).
    rows = [(v.name, v.row, v.summary) for v in VARIANTS.values()]
    width = max(len(name) for name, _, _ in rows)
    row_width = max(len(row) for _, row, _ in rows)
    for name, row, text in rows:
        click.echo(f"{name:<{width}}  {row:<{row_width}}  {text}")
    ctx.exit(0)


@click.command("train", help=HELP)
@click.argument("datasets", nargs=-1, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "-o", "--output", "run_dir", type=click.Path(path_type=Path), help="Run directory to create."
)
@click.option(
    "--preset",
    type=click.Choice(["paper", "cpu"]),
    default="paper",
    show_default=True,
    help="paper: 256x256, batch 32, 40 epochs; cpu: 128x128, batch 8, bf16, for a laptop.",
)
@click.option(
    "--variant",
    type=click.Choice(list(VARIANTS)),
    default="selftof",
    show_default=True,
    help="Network: SelfToF (dense + add), SelfToF* (submanifold + GFF), the Monodepth2 baseline, "
    "or an ablation preset (a row of the paper's tables; see --list-variants).",
)
@click.option(
    "--list-variants",
    is_flag=True,
    is_eager=True,
    expose_value=False,
    callback=lambda ctx, _param, value: _list_variants(ctx, value),
    help="List the variants with what each changes, and exit.",
)
@click.option("--epochs", type=click.IntRange(1), help="Passes over the training triplets.")
@click.option(
    "--max-steps",
    type=click.IntRange(1),
    help="Train this many optimiser steps (without --epochs, as many epochs as that takes; with "
    "--epochs, whichever ends first).",
)
@click.option(
    "--batch-size", type=click.IntRange(1), help="Global batch size (split over processes)."
)
@click.option(
    "--lr",
    type=click.FloatRange(0.0, min_open=True),
    help="Learning rate (drops to optim.lr_final late in the run).",
)
@click.option(
    "--size", help="Model input N or WxH pixels, width first, multiples of 32 (e.g. 256x192)."
)
@click.option(
    "--drop-rate",
    type=click.FloatRange(0.0, 1.0, max_open=True),
    help="Drop this fraction of zones per sample (SelfToF*), 0 to below 1.",
)
@click.option("--workers", type=click.IntRange(0), help="DataLoader workers per process (0: none).")
@click.option(
    "--seed", type=click.IntRange(0), help="Seed of weights, data order and augmentation."
)
@click.option("--save-every", type=click.IntRange(1), help="Save a checkpoint every N steps.")
@click.option("--device", help="auto (default), cpu, cuda, cuda:1, ... (one that exists)")
@click.option(
    "--precision",
    type=click.Choice(["auto", "fp32", "bf16", "fp16"]),
    help="Autocast precision; auto = bf16 where the hardware has it.",
)
@click.option("--pretrained", help="ImageNet ResNet18 weights: 'imagenet' (download) or a path.")
@click.option(
    "--init",
    "init",
    metavar="RUN_OR_CKPT",
    help="Fine-tune from this checkpoint, run directory or `default` (the bundled model); the "
    "network is the checkpoint's, whatever --variant says.",
)
@click.option(
    "--resume",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Continue the run in this directory from its last checkpoint.",
)
@click.option(
    "--set", "overrides", multiple=True, metavar="KEY=VALUE", help="Set any config field."
)
@click.option(
    "--force",
    is_flag=True,
    help="Start over: replace RUN_DIR if it holds a selftof run and nothing else.",
)
def command(
    datasets: tuple[Path, ...],
    run_dir: Path | None,
    preset: str,
    variant: str,
    epochs: int | None,
    max_steps: int | None,
    batch_size: int | None,
    lr: float | None,
    size: str | None,
    drop_rate: float | None,
    workers: int | None,
    seed: int | None,
    save_every: int | None,
    device: str | None,
    precision: str | None,
    pretrained: str | None,
    init: str | None,
    resume: Path | None,
    overrides: tuple[str, ...],
    force: bool,
) -> None:
    from selftof.train.start import plan_run
    from selftof.train.trainer import StepReport, train

    options = {
        "epochs": epochs,
        "max_steps": max_steps,
        "batch_size": batch_size,
        "drop_rate": drop_rate,
        "num_workers": workers,
        "seed": seed,
        "save_every_steps": save_every,
        "device": device,
        "precision": precision,
        "pretrained": pretrained,
    }
    start = plan_run(
        datasets,
        run_dir,
        preset=preset,
        variant=variant,
        options=options,
        lr=lr,
        size=size,
        overrides=overrides,
        init=init,
        resume=resume,
        force=force,
    )
    cfg, run_dir, datasets, inputs = start.cfg, start.run_dir, start.datasets, start.inputs
    if start.finetune:
        if cfg.pose_source == "dataset":
            pose = "the datasets' recorded camera poses (pose_source=dataset)"
        elif cfg.pose_source == "aligned":
            seeded = cfg.align_from_posenet and start.pose_trained
            pose = "camera poses aligned on the init model's depth" + (
                ", started at its PoseNet's motions" if seeded else ""
            )
            pose += " (pose_source=aligned)"
        else:
            pose = ("a trained" if start.pose_trained else "an untrained") + " PoseNet"
        click.echo(
            f"fine-tuning from {init} with {pose}: {' '.join(start.finetune)} (change with --set)",
            err=True,
        )

    click.echo(
        f"training {cfg.model.name} ({cfg.preset} preset, {cfg.height}x{cfg.width}, batch "
        f"{cfg.batch_size}) on {', '.join(map(str, datasets))} -> {run_dir}",
        err=True,
    )
    with progress_bar("train", unit="step") as bar:

        def on_step(report: StepReport) -> None:
            losses = report.losses
            # The terms the objective has: photometric and zone consistency, or supervised L1.
            terms = " ".join(
                f"{short} {losses[key]:.4f}"
                for key, short in (
                    ("photometric", "ph"),
                    ("depth_consistency", "dc"),
                    ("l1", "l1"),
                    ("rotation_rad", "rot"),
                    ("translation_m", "tr"),
                )
                if key in losses
            )
            bar(
                report.step,
                report.total_steps,
                f"epoch {report.epoch} loss {losses['total']:.4f} {terms}",
            )

        with _run_output(run_dir, inputs, force, fresh=resume is None):
            summary = train(
                list(datasets),
                run_dir,
                cfg,
                resume=start.resume,
                init=start.init_file,
                progress=on_step,
                notice=lambda line: click.echo(line, err=True),
            )
    if summary.interrupted:
        click.echo(
            f"interrupted at step {summary.steps}; checkpoint {summary.checkpoint}; "
            f"continue with: selftof train --resume {run_dir}",
            err=True,
        )
        sys.exit(130)
    click.echo(
        f"trained {summary.steps} steps ({summary.epochs_done} epochs) in {summary.seconds:.0f} s"
    )
    if summary.selection:
        _echo_selection(summary.selection)
    if summary.last_val and "rot_deg" in summary.last_val:
        v = summary.last_val
        click.echo(
            f"validation ({int(v['count'])} pairs): rotation {v['rot_deg']:.2f} deg, translation "
            f"direction {v['tr_deg']:.1f} deg, translation {1000 * v['translation_m']:.1f} mm"
        )
    elif summary.last_val and "abs_rel" in summary.last_val:
        v = summary.last_val
        sel = summary.selection
        kept = (
            sel is not None
            and sel["kept"]
            and (sel["best"]["step"] != summary.steps or sel.get("kept_weights") == "blend")
        )
        which = f" of the last weights, step {summary.steps}" if kept else ""
        click.echo(
            f"validation{which} (MMS-scaled, {int(v['count'])} frames): abs_rel "
            f"{v['abs_rel']:.4f} rmse {v['rmse']:.3f} m a1 {v['a1']:.3f}"
        )
    click.echo(f"model: {summary.model_file}")
    click.echo(f"checkpoint: {summary.checkpoint}")
    click.echo(
        f"metrics: {run_dir / 'metrics.jsonl'}"
        + (" (+ tensorboard/)" if summary.tensorboard else "")
    )


def _signal_text(point: dict[str, Any], masked: bool = False) -> str:
    """One point of the ground-truth-free signals, as text."""
    parts = []
    if point.get("holdout_abs_rel") is not None:
        parts.append(f"zone hold-out abs_rel {point['holdout_abs_rel']:.4f}")
    if point.get("photometric") is not None:
        parts.append(f"val photometric{' (masked)' if masked else ''} {point['photometric']:.4f}")
    return ", ".join(parts) or "not measurable"


def _photometric_name(selection: dict[str, Any]) -> str:
    """What the selection's photometric signal is called in a sentence."""
    masked = selection.get("photometric") == "masked"
    return f"the{' masked' if masked else ''} validation photometric loss"


def _photometric_fall(start: dict[str, Any], last: dict[str, Any]) -> float | None:
    """The share by which the validation photometric loss fell from `start` to `last`."""
    first, final = start.get("photometric"), last.get("photometric")
    if first is None or final is None or not first:
        return None
    return float(1.0 - final / first)


def _start_or_last_reason(selection: dict[str, Any]) -> str:
    """Which end a start_or_last fine-tune kept, and why, as text."""
    start, best, last = selection["start"], selection["best"], selection["last"]
    if last["step"] == start["step"]:
        return "the starting weights (no step trained)"
    first, final = start.get("holdout_abs_rel"), last.get("holdout_abs_rel")
    holdout_counts = bool(selection.get("require_holdout", True))
    worse = first is not None and final is not None and final > first
    fall = _photometric_fall(start, last)
    need = float(selection.get("min_photometric_gain") or 0.0)
    sigmas = float(selection.get("photometric_sigmas") or 0.0)
    se = selection.get("photometric_fall_se")
    triplets = int(last.get("photometric_triplets") or 0)
    fell = fall is not None and fall >= 0
    name = _photometric_name(selection)
    photo = f"{name} fell by {fall:.1%}" if fell else f"{name} did not fall"
    spread = (
        f" ± {se:.1%} (one standard error over {triplets} validation triplets)"
        if fell and se is not None
        else ""
    )
    if best["step"] == start["step"]:
        if holdout_counts and worse:
            return "the starting weights (the zone hold-out at the end is worse than at the start)"
        if fell and fall is not None and fall >= need and sigmas:
            noise = (
                f"{photo}{spread}, less than the {sigmas:g} standard errors that confirm a change"
                if se is not None
                else f"{photo}, but over {triplets} validation triplet"
                f"{'s' if triplets != 1 else ''} its standard error is unknown"
            )
            return f"the starting weights ({noise}: the triplets do not agree on it)"
        short = f"less than the {need:.0%} that" if fell else f"where a fall of {need:.0%}"
        return (
            f"the starting weights ({photo}, {short} confirms a change: "
            "the images do not show that the new depth is better)"
        )
    if not holdout_counts:
        bars = [f"the {need:.0%}"] if need else []
        bars += [f"{sigmas:g} standard errors"] if sigmas else []
        verb = "confirm" if len(bars) > 1 else "confirms"
        bar = f", at least {' and '.join(bars)} that {verb} a change" if bars else ""
        return f"the last weights ({photo}{spread}{bar})"
    confirmed = f", and {photo}" if need and fall is not None else ""
    return (
        f"the last weights (the zone hold-out at the end is not worse than at the start{confirmed})"
    )


def _fall_text(selection: dict[str, Any], prefix: str) -> str:
    """How the photometric loss moved from the start to a candidate (`prefix` "" for the last
    weights, "blend_" for the blend), with its standard error."""
    fall, se = (
        selection.get(f"{prefix}photometric_fall"),
        selection.get(f"{prefix}photometric_fall_se"),
    )
    if fall is None:
        return "was not measured"
    if fall < 0:
        return f"rose by {-fall:.1%}"
    return f"fell by {fall:.1%}" + (f" ± {se:.1%}" if se is not None else "")


def _blend_reason(selection: dict[str, Any]) -> str:
    """Why a start_or_last fine-tune kept the blend of its two ends, as text."""
    share = float(selection.get("blend_share") or 0.0)
    need = float(selection.get("min_photometric_gain") or 0.0)
    sigmas = float(selection.get("photometric_sigmas") or 0.0)
    bars = [f"the {need:.0%}"] if need else []
    bars += [f"{sigmas:g} standard errors"] if sigmas else []
    bar = f", at least {' and '.join(bars)} that confirm a change" if bars else ""
    return (
        f"the blend of the starting and last weights ({share:.0%} of the last: "
        f"{_photometric_name(selection)} {_fall_text(selection, 'blend_')}{bar}, where the last "
        f"weights' {_fall_text(selection, '')})"
    )


def _echo_selection(selection: dict[str, Any]) -> None:
    """Say what the ground-truth-free signals did over the run, and which weights model.pt has."""
    start, best, last = selection["start"], selection["best"], selection["last"]
    masked = selection.get("photometric") == "masked"
    click.echo(f"start (step {start['step']}): {_signal_text(start, masked)}")
    click.echo(f"end (step {last['step']}): {_signal_text(last, masked)}")
    blend = selection.get("blend")
    if blend is not None:
        share = float(selection.get("blend_share") or 0.0)
        click.echo(f"blend ({share:.0%} of the last weights): {_signal_text(blend, masked)}")
    if not selection["kept"] or best is None:
        return
    kept = _signal_text(best, masked)
    if selection.get("kept_weights") == "blend":
        click.echo(f"kept {_blend_reason(selection)}: {kept}")
    elif selection.get("rule") == "start_or_last":
        also = (
            f"; the blend's {_fall_text(selection, 'blend_')}"
            if blend is not None and last["step"] != start["step"]
            else ""
        )
        click.echo(f"kept {_start_or_last_reason(selection)}{also}, step {best['step']}: {kept}")
    else:
        click.echo(f"kept the best by the zone hold-out, step {best['step']}: {kept}")
    first, final = start.get("holdout_abs_rel"), last.get("holdout_abs_rel")
    if first is not None and final is not None and final > first:
        click.echo(
            f"warning: the fine-tune made the zone hold-out worse ({first:.4f} -> {final:.4f})"
            + (
                "; model.pt holds the starting weights"
                if best["step"] == start["step"]
                else "; model.pt holds the blend of the starting and last weights, which the "
                "images confirm"
                if selection.get("kept_weights") == "blend"
                else "; model.pt holds the last weights, which the images confirm"
                if selection.get("rule") == "start_or_last"
                else ""
            ),
            err=True,
        )
    photo_first, photo_last = start.get("photometric"), last.get("photometric")
    if photo_first is not None and photo_last is not None and photo_last > photo_first:
        click.echo(
            f"warning: {_photometric_name(selection)} rose by "
            f"{photo_last / photo_first - 1:.1%} ({photo_first:.5f} -> {photo_last:.5f})",
            err=True,
        )
