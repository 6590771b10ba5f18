"""Every table of the SelfToF paper (I-VI) from our code, on held-out simulated sessions.

Simulates training sessions, held-out test sessions (other seeds: other rooms, other paths) and a
"generalisation" set drawn from another scene and motion distribution of the simulator (larger,
more cluttered rooms, a lower and faster camera: our stand-in for the paper's NYU -> ScanNet
transfer of Table III); ingests them at the training preset's size; trains every row of every
table with one recipe (a training preset and a step budget, the same for all rows); scores each
on the held-out sessions with `selftof evaluate`'s library call (`run_evaluation`: the paper's
metrics, median scaling for rows without scale recovery, the PoseNet's pose errors against the
simulator's ground-truth poses); and writes `docs/paper-tables.md`: our numbers beside the
paper's (NYU) for Tables I-VI, with sentences on whether the paper's ordering holds, computed
from the numbers.

Rows (`selftof.train.variants` names; `@0.2` = trained with 20 % of the zones dropped per
sample, as the paper trains its sparsity rows; Tables IV-VI are tested at the training rate):

- Table I: baseline, td, td-dc, td-dc-ms, td-dc-mms, td-dc-mms-tp (= SelfToF), td-s;
- Table II: baseline (Monodepth2), nearest and guided-filter upsampling (no training), SelfToF;
- Table III: baseline, SelfToF, td-s on the generalisation set, with rot / tr pose errors;
- Table IV: SelfToF and SelfToF* (sde-gff) trained and tested at SR 0, 0.2, 0.4;
- Table V, SR 0.2: SelfToF, sde, gff, sde-gff;
- Table VI, SR 0.2: gff-ds-conv, gff-ds-dwconv, sde-gff (average pooling).
- with `--switches`, a table the paper does not have: the published code's choices made
  switchable (selftof-automask, selftof-plain-dc; selftof-star-sqrtc, selftof-star-keymask at
  SR 0.2) against their defaults.

SelfToF is also trained with a second seed: the two runs' difference is the seed-to-seed spread
an ordering has to beat to count as resolved at the budget.

Every stage is cached under `--work`: logs, datasets, runs (an interrupted training resumes from
its last checkpoint), and one result file per row and test set, so a rerun after an
interruption picks up where it stopped, and `--out` can be rewritten from the cache alone.

    .venv/bin/python benchmarks/paper_tables.py --work /tmp/paper                # CPU, reduced
    .venv/bin/python benchmarks/paper_tables.py --work /tmp/paper-gpu --paper     # GPU, full
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# OpenMP threads that sleep while they wait, as the CLI runs them (selftof_cli.main): spinning
# threads make training several times slower on a loaded machine. Set before torch loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from _common import guided_radius_for, ingest_dataset, machine, write_json

REPO = Path(__file__).resolve().parents[1]
METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "a1", "a2", "a3")
POSE_METRICS = ("rot_deg", "tr_deg")
T3_METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "a1", *POSE_METRICS)
HEADERS = {"rot_deg": "rot (deg)", "tr_deg": "tr (deg)"}

# The generalisation set: another distribution of the simulator (fields of selftof.sim.config,
# as `selftof simulate --set` takes them): bigger, more cluttered and plainer rooms, a camera
# carried lower (a robot), faster and looking more level.
GEN_OVERRIDES = (
    "scene.room_size_m=5.0,9.0",
    "scene.furniture_count=10,16",
    "scene.plain_fraction=0.45",
    "motion.height_m=0.5,0.9",
    "motion.pitch_deg=-12,3",
    "motion.speed_m_s=0.3,0.5",
)
# The recipe behind `--paper`: the paper preset (256x256, batch 32) with a budget for one GPU.
PAPER_STEPS = 3000
PAPER_FRAMES = 900
# The reduced CPU recipe: the cpu preset (128x128, batch 8) for 300 steps, about 30 epochs of
# the ~130 triplets of three 300-frame sessions; 17 rows at 0.4-1 s a step on an idle 2-core
# machine (the 2-core AMD EPYC this project was developed on) take one to two hours.
CPU_STEPS = 300
CPU_FRAMES = 300


# --- The paper's numbers (NYU Depth v2; SelfToF paper, Tables I-VI) ----------------------------


def _paper(*values: float | None) -> dict[str, float | None]:
    return dict(zip(METRICS, values, strict=True))


PAPER: dict[str, dict[str, dict[str, float | None]]] = {
    "1": {
        "baseline": _paper(0.154, 0.123, 0.574, 0.196, 0.065, 0.788, 0.951, 0.987),
        "td": _paper(0.098, 0.061, 0.420, 0.132, 0.042, 0.907, 0.985, 0.996),
        "td-dc": _paper(0.085, 0.044, 0.354, 0.118, 0.037, 0.932, 0.989, 0.998),
        "td-dc-ms": _paper(0.078, 0.041, 0.343, 0.121, 0.035, 0.933, 0.986, 0.996),
        "td-dc-mms": _paper(0.071, 0.037, 0.323, 0.113, 0.032, 0.942, 0.988, 0.997),
        "td-dc-mms-tp": _paper(0.049, 0.029, 0.282, 0.091, 0.022, 0.960, 0.990, 0.997),
        "td-s": _paper(0.046, 0.023, 0.230, 0.080, 0.019, 0.964, 0.993, 0.998),
    },
    "2": {
        "baseline": _paper(0.154, 0.123, 0.574, 0.196, 0.065, 0.788, 0.951, 0.987),
        "nearest": _paper(0.070, 0.064, 0.405, 0.140, 0.031, 0.926, 0.970, 0.988),
        "guided": _paper(0.058, 0.041, 0.345, 0.113, 0.027, 0.937, 0.982, 0.994),
        "td-dc-mms-tp": _paper(0.049, 0.029, 0.282, 0.091, 0.022, 0.960, 0.990, 0.997),
    },
    "3": {
        "baseline": dict(
            zip(T3_METRICS, (0.181, 0.109, 0.439, 0.225, 0.076, 0.724, 1.740, 32.770), strict=True)
        ),
        "td-dc-mms-tp": dict(
            zip(T3_METRICS, (0.044, 0.015, 0.169, 0.084, 0.020, 0.966, 1.521, 28.217), strict=True)
        ),
        "td-s": dict(
            zip(T3_METRICS, (0.068, 0.022, 0.168, 0.101, 0.027, 0.933, None, None), strict=True)
        ),
    },
    "4": {
        "td-dc-mms-tp@0": _paper(0.049, 0.029, 0.282, 0.091, 0.022, 0.960, 0.990, 0.997),
        "td-dc-mms-tp@0.2": _paper(0.060, 0.034, 0.305, 0.100, 0.026, 0.952, 0.989, 0.997),
        "td-dc-mms-tp@0.4": _paper(0.070, 0.042, 0.337, 0.111, 0.031, 0.939, 0.987, 0.997),
        "sde-gff@0": _paper(0.049, 0.029, 0.281, 0.090, 0.022, 0.961, 0.990, 0.997),
        "sde-gff@0.2": _paper(0.053, 0.031, 0.291, 0.095, 0.024, 0.957, 0.990, 0.997),
        "sde-gff@0.4": _paper(0.061, 0.036, 0.314, 0.104, 0.027, 0.949, 0.988, 0.997),
    },
    "5": {
        "td-dc-mms-tp": _paper(0.060, 0.034, 0.305, 0.100, 0.026, 0.952, 0.989, 0.997),
        "sde": _paper(0.060, 0.034, 0.304, 0.100, 0.026, 0.953, 0.989, 0.997),
        "gff": _paper(0.057, 0.034, 0.307, 0.100, 0.025, 0.953, 0.989, 0.997),
        "sde-gff": _paper(0.053, 0.031, 0.291, 0.095, 0.024, 0.957, 0.990, 0.997),
    },
    "6": {
        "gff-ds-conv": _paper(0.053, 0.031, 0.294, 0.097, 0.024, 0.956, 0.989, 0.997),
        "gff-ds-dwconv": _paper(0.055, 0.032, 0.296, 0.096, 0.024, 0.956, 0.990, 0.997),
        "sde-gff": _paper(0.053, 0.031, 0.291, 0.095, 0.024, 0.957, 0.990, 0.997),
    },
}


# --- What each table is made of -----------------------------------------------------------------


@dataclass(frozen=True)
class Run:
    """One trained model: an ablation preset at a training drop rate and seed offset."""

    variant: str
    train_sr: float = 0.0
    seed_offset: int = 0

    @property
    def key(self) -> str:
        """Return the run's cache name, e.g. `td-dc@0` or `td-dc-mms-tp@0-seed+1`."""
        extra = f"-seed+{self.seed_offset}" if self.seed_offset else ""
        return f"{self.variant}@{self.train_sr:g}{extra}"


@dataclass(frozen=True)
class Entry:
    """One row of a table: a trained run or a baseline method, at a test drop rate."""

    label: str
    """The paper's row label."""
    paper_key: str
    """Key of the row in PAPER[table]."""
    run: Run | None = None
    baseline: str | None = None
    test_sr: float = 0.0
    test_set: str = "test"


@dataclass(frozen=True)
class Table:
    """One of the paper's tables: its rows and its metrics."""

    number: str
    title: str
    entries: tuple[Entry, ...]
    metrics: tuple[str, ...] = METRICS


def _e(label: str, variant: str, train_sr: float = 0.0, test_set: str = "test") -> Entry:
    """Return a trained row, tested at the drop rate it was trained at."""
    return Entry(label, variant, Run(variant, train_sr), test_sr=train_sr, test_set=test_set)


SELFTOF = "td-dc-mms-tp"
STAR = "sde-gff"
TABLES: tuple[Table, ...] = (
    Table(
        "1",
        "Ablation of the components of SelfToF",
        (
            _e("baseline", "baseline"),
            _e("+TD", "td"),
            _e("+TD+DC", "td-dc"),
            _e("+TD+DC+MS", "td-dc-ms"),
            _e("+TD+DC+MMS", "td-dc-mms"),
            _e("+TD+DC+MMS+TP (SelfToF)", SELFTOF),
            _e("baseline+TD+S (supervised)", "td-s"),
        ),
    ),
    Table(
        "2",
        "SelfToF against Monodepth2, nearest upsampling (NN) and the guided filter (GF)",
        (
            _e("Monodepth2", "baseline"),
            Entry("NN", "nearest", baseline="nearest"),
            Entry("GF", "guided", baseline="guided"),
            _e("SelfToF", SELFTOF),
        ),
    ),
    Table(
        "3",
        "Generalisation to another scene and motion distribution (the paper: NYU -> ScanNet)",
        (
            _e("baseline", "baseline", test_set="gen"),
            _e("SelfToF", SELFTOF, test_set="gen"),
            _e("baseline+TD+S", "td-s", test_set="gen"),
        ),
        T3_METRICS,
    ),
    Table(
        "4",
        "SelfToF against SelfToF* at sparsity rates (SR) 0, 0.2 and 0.4",
        tuple(
            dataclasses.replace(_e(label, variant, sr), paper_key=f"{variant}@{sr:g}")
            for label, variant in (("SelfToF", SELFTOF), ("SelfToF*", STAR))
            for sr in (0.0, 0.2, 0.4)
        ),
    ),
    Table(
        "5",
        "From SelfToF to SelfToF* at 20 % sparsity: submanifold encoder (SDE), guided fusion (GFF)",
        (
            _e("SelfToF", SELFTOF, 0.2),
            _e("+SDE", "sde", 0.2),
            _e("+GFF", "gff", 0.2),
            _e("+SDE+GFF (SelfToF*)", STAR, 0.2),
        ),
    ),
    Table(
        "6",
        "GFF's downsampling at 20 % sparsity (with the submanifold encoder)",
        (
            _e("Conv", "gff-ds-conv", 0.2),
            _e("Depthwise Conv", "gff-ds-dwconv", 0.2),
            _e("Avg Pooling (SelfToF*)", STAR, 0.2),
        ),
    ),
)
SWITCHES = Table(
    "S",
    "The published code's choices we made switchable (no table in the paper; `--switches`)",
    (
        _e("SelfToF (no auto-mask, dominant-peak L_dc)", SELFTOF),
        _e("+auto-mask+min-reprojection", "selftof-automask"),
        _e("plain zone statistics in L_dc", "selftof-plain-dc"),
        _e("SelfToF* (no 1/sqrt(C), no key masking)", STAR, 0.2),
        _e("GFF logits / sqrt(C)", "selftof-star-sqrtc", 0.2),
        _e("GFF invalid keys masked", "selftof-star-keymask", 0.2),
    ),
)
SPREAD_RUN = Run(SELFTOF, 0.0, seed_offset=1)
"""SelfToF again with the next seed: the seed-to-seed spread of the recipe."""


def all_runs(tables: Sequence[Table], spread: bool) -> list[Run]:
    """Return every run the tables need, once each, in table order (plus the spread run)."""
    runs: list[Run] = []
    for table in tables:
        for entry in table.entries:
            if entry.run is not None and entry.run not in runs:
                runs.append(entry.run)
    if spread:
        runs.append(SPREAD_RUN)
    return runs


# --- Stages (each cached in the work folder) ------------------------------------------------------


def simulate(work: Path, seed: int, frames: int, overrides: Sequence[str], tag: str) -> Path:
    """Simulate one session of the given distribution once; return the log."""
    from selftof.config import apply_overrides
    from selftof.sim.config import SimConfig
    from selftof.sim.session import simulate_session

    log = work / "logs" / f"{tag}-{seed}-{frames}.mcap"
    if not log.exists():
        log.parent.mkdir(parents=True, exist_ok=True)
        print(f"simulating {tag} seed {seed}, {frames} frames ...", flush=True)
        cfg = apply_overrides(SimConfig(seed=seed, frames=frames), list(overrides))
        partial = log.with_name(f".{log.name}.partial")
        simulate_session(cfg, partial)
        os.replace(partial, log)
    return log


@dataclass(frozen=True)
class Recipe:
    """Everything that decides a run besides its row."""

    preset: str
    steps: int
    seed: int
    device: str
    train_seeds: tuple[int, ...]
    frames: int

    @property
    def tag(self) -> str:
        """Return the folder name that keeps runs of other recipes apart."""
        seeds = "-".join(map(str, self.train_seeds))
        return f"{self.preset}-{self.steps}steps-seed{self.seed}-train{seeds}x{self.frames}"


def train_run(work: Path, datasets: list[Path], recipe: Recipe, run: Run) -> dict[str, Any]:
    """Train one row (or reuse it; resume an interrupted one); return what it cost."""
    from selftof.config import to_dict
    from selftof.models.loading import LAST_CHECKPOINT, MODEL_FILE
    from selftof.train.config import train_preset
    from selftof.train.start import load_train_config
    from selftof.train.trainer import StepReport, train

    cfg = train_preset(
        recipe.preset,
        run.variant,
        max_steps=recipe.steps,
        epochs=1_000_000,  # the step budget ends the run, not the epochs
        drop_rate=run.train_sr,
        device=recipe.device,
        seed=recipe.seed + run.seed_offset,
    )
    run_dir = work / "runs" / recipe.tag / run.key
    info_file = run_dir / "bench.json"
    if (run_dir / MODEL_FILE).is_file() and info_file.is_file():
        return dict(json.loads(info_file.read_text()))
    resume = (run_dir / LAST_CHECKPOINT).is_file() and (run_dir / "config.json").is_file()
    if resume and to_dict(load_train_config(run_dir)) != to_dict(cfg):
        resume = False
    if run_dir.exists() and not resume:
        shutil.rmtree(run_dir)
    print(f"  training {run.key} ({'resuming' if resume else 'from scratch'}) ...", flush=True)
    start = time.monotonic()
    every = max(1, recipe.steps // 10)

    def progress(report: StepReport) -> None:
        if report.step % every == 0 or report.step == report.total_steps:
            print(
                f"    step {report.step}/{report.total_steps}  loss {report.losses['total']:.4f}"
                f"  {report.steps_per_s:.2f} steps/s",
                flush=True,
            )

    summary = train(datasets, run_dir, cfg, resume=resume, progress=progress)
    seconds = time.monotonic() - start
    if summary.model_file is None or summary.interrupted:
        raise SystemExit(f"training {run.key} stopped at step {summary.steps}; rerun to resume")
    info = {
        "variant": run.variant,
        "train_sr": run.train_sr,
        "seed": cfg.seed,
        "steps": summary.steps,
        "seconds": seconds,
        "s_per_step": seconds / max(summary.steps, 1),
        "resumed": resume,
        "config": to_dict(cfg),
    }
    write_json(info_file, info)
    # The finished run keeps model.pt (both nets): the training state with Adam's moments is
    # only for resuming, and would make the work folder 0.6 GB a run.
    (run_dir / LAST_CHECKPOINT).unlink(missing_ok=True)
    print(f"    {summary.steps} steps in {seconds:.0f} s", flush=True)
    return info


@dataclass(frozen=True)
class EvalSet:
    """A held-out dataset and how it is scored."""

    name: str
    dataset: Path
    tag: str
    max_frames: int | None
    seed: int
    guided_radius_px: int


def _eval_config(eval_set: EvalSet, methods: tuple[str, ...], rates: tuple[float, ...]) -> Any:
    from selftof.evaluation.baselines import BaselineConfig
    from selftof.inference.evaluate import EvaluateConfig

    return EvaluateConfig(
        methods=methods,
        drop_rates=rates,
        seed=eval_set.seed,
        max_frames=eval_set.max_frames,
        baselines=BaselineConfig(guided_radius_px=eval_set.guided_radius_px),
        figure_frames=0,
    )


def evaluate_cached(
    work: Path,
    recipe_tag: str,
    eval_set: EvalSet,
    name: str,
    rates: tuple[float, ...],
    model: Path | None = None,
    device: str = "auto",
) -> dict[str, Any]:
    """Score a run (or, without a model, the baselines) on one held-out set once; return its
    result rows and pose rows."""
    from selftof.evaluation.methods import BASELINES, MODEL_METHOD
    from selftof.inference.evaluate_run import run_evaluation

    folder = work / "results" / recipe_tag / eval_set.tag
    result_file = folder / f"{name}.json"
    if result_file.is_file():
        cached = dict(json.loads(result_file.read_text()))
        if tuple(cached["drop_rates"]) == rates:
            return cached
    folder.mkdir(parents=True, exist_ok=True)
    methods = (MODEL_METHOD,) if model is not None else BASELINES
    print(f"  evaluating {name} on the {eval_set.name} set at SR {rates} ...", flush=True)
    start = time.monotonic()
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        summary = run_evaluation(
            eval_set.dataset,
            _eval_config(eval_set, methods, rates),
            out_dir=Path(tmp) / "eval",
            model=model,
            device=device,
        )
    result = {
        "name": name,
        "set": eval_set.name,
        "drop_rates": list(rates),
        "frames": summary.evaluation.frames,
        "rows": [row.to_dict() for row in summary.evaluation.rows],
        "pose": [row.to_dict() for row in summary.pose_rows],
        "pose_note": summary.pose_note,
        "seconds": time.monotonic() - start,
    }
    write_json(result_file, result)
    return result


# --- Reading results and writing the tables -----------------------------------------------------


Cell = dict[str, Any]


def _cell(result: dict[str, Any], method: str, rate: float) -> Cell:
    """Return one method's `all`-pixels row at a rate, with its pose errors when there are."""
    row = next(
        r
        for r in result["rows"]
        if r["method"] == method and r["drop_rate"] == rate and r["region"] == "all"
    )
    cell = dict(row)
    pose = next((p for p in result["pose"] if p["drop_rate"] == rate), None)
    for name in POSE_METRICS:
        cell[name] = None if pose is None else pose[name]
    return cell


def _fmt(value: float | None) -> str:
    return (
        "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.3f}"
    )


def markdown_table(table: Table, cells: dict[str, Cell]) -> str:
    """Return the table as markdown: per row our numbers, then the paper's."""
    heads = [HEADERS.get(m, m) for m in table.metrics]
    lines = [
        "| row | SA | SR | numbers | " + " | ".join(heads) + " |",
        "| --- | --- | --- | --- |" + " ---: |" * len(heads),
    ]
    paper = PAPER.get(table.number)
    for entry in table.entries:
        ours = cells.get(_entry_id(entry))
        sa = "-" if ours is None else ("Yes" if ours["scale_aware"] else "No")
        values = " | ".join(_fmt(None if ours is None else ours.get(m)) for m in table.metrics)
        lines.append(f"| {entry.label} | {sa} | {entry.test_sr:g} | ours | {values} |")
        if paper is not None:
            ref = paper[entry.paper_key]
            paper_values = " | ".join(_fmt(ref.get(m)) for m in table.metrics)
            lines.append(f"| | | | paper (NYU) | {paper_values} |")
    return "\n".join(lines)


def _entry_id(entry: Entry) -> str:
    source = entry.run.key if entry.run is not None else entry.baseline
    return f"{source}|{entry.test_set}|{entry.test_sr:g}"


@dataclass(frozen=True)
class Check:
    """One ordering the paper's table shows, tested on our numbers."""

    text: str
    """What the paper shows, e.g. "+TD beats baseline on abs_rel"."""
    holds: bool | None
    """Whether ours show it too; None: a number is missing."""
    ours: str
    """Our numbers behind it."""
    margin: float | None = None
    """|difference| of ours (the metric's units)."""
    abs_rel: bool = True
    """Whether the margin is in abs_rel (comparable with the seed spread)."""

    def resolved(self, spread: float | None) -> bool:
        """Return whether the margin is beyond the seed-to-seed spread (True without one)."""
        if not self.abs_rel or spread is None or self.margin is None:
            return True
        return self.margin > spread


def _better(a: float | None, b: float | None, metric: str) -> bool | None:
    if a is None or b is None:
        return None
    return a > b if metric in ("a1", "a2", "a3") else a < b


def _metric(cells: dict[str, Cell], entry: Entry, metric: str) -> float | None:
    cell = cells.get(_entry_id(entry))
    value = None if cell is None else cell.get(metric)
    return None if value is None or math.isnan(value) else float(value)


def compare(
    cells: dict[str, Cell],
    a: Entry,
    b: Entry,
    metric: str = "abs_rel",
    text: str = "",
) -> Check:
    """Check that row `a` beats row `b` on `metric`, as in the paper."""
    va, vb = _metric(cells, a, metric), _metric(cells, b, metric)
    holds = _better(va, vb, metric)
    margin = None if va is None or vb is None else abs(va - vb)
    text = text or f"{a.label} beats {b.label} on {HEADERS.get(metric, metric)}"
    return Check(text, holds, f"{_fmt(va)} vs {_fmt(vb)}", margin, metric == "abs_rel")


def table_checks(table: Table, cells: dict[str, Cell]) -> list[Check]:
    """Return the orderings the paper's version of `table` shows, tested on our numbers."""
    e = table.entries
    if table.number == "1":
        steps = [compare(cells, e[i + 1], e[i]) for i in range(5)]
        return [*steps, compare(cells, e[6], e[5], text="the supervised row beats SelfToF")]
    if table.number == "2":
        return [
            compare(cells, e[3], e[2]),
            compare(cells, e[2], e[1]),
            compare(cells, e[1], e[0]),
        ]
    if table.number == "3":
        return [
            compare(cells, e[1], e[0], "abs_rel"),
            compare(cells, e[1], e[0], "rot_deg"),
            compare(cells, e[1], e[0], "tr_deg"),
            compare(
                cells,
                e[1],
                e[2],
                text="SelfToF generalises better than the supervised row (abs_rel)",
            ),
        ]
    if table.number == "4":
        selftof, star = e[:3], e[3:]
        checks = [
            compare(cells, selftof[0], selftof[1], text="SelfToF gets worse from SR 0 to 0.2"),
            compare(cells, selftof[1], selftof[2], text="SelfToF gets worse from SR 0.2 to 0.4"),
            compare(cells, star[1], selftof[1], text="SelfToF* beats SelfToF at SR 0.2"),
            compare(cells, star[2], selftof[2], text="SelfToF* beats SelfToF at SR 0.4"),
        ]
        ends = [[_metric(cells, x[i], "abs_rel") for i in (0, 2)] for x in (selftof, star)]
        if all(v is not None for pair in ends for v in pair):
            r_self, r_star = (float(hi) - float(lo) for lo, hi in ends)  # type: ignore[arg-type]
            checks.append(
                Check(
                    "SelfToF* loses less abs_rel than SelfToF from SR 0 to 0.4",
                    r_star < r_self,
                    f"{r_star:+.3f} vs {r_self:+.3f}",
                    abs(r_star - r_self),
                )
            )
        return checks
    if table.number == "5":
        return [
            compare(cells, e[3], e[0], text="+SDE+GFF beats SelfToF"),
            compare(cells, e[3], e[1], text="+SDE+GFF beats +SDE"),
            compare(cells, e[3], e[2], text="+SDE+GFF beats +GFF (GFF works with the SDE)"),
            compare(cells, e[2], e[0], text="+GFF beats SelfToF"),
        ]
    if table.number == "S":
        # No paper ordering: whether each switch beats the published code's default here.
        return [
            compare(cells, e[i], e[0 if i < 3 else 3], text=f"{e[i].label} beats the default")
            for i in (1, 2, 4, 5)
        ]
    if table.number == "6":
        return [
            compare(
                cells,
                e[2],
                e[0],
                "rmse",
                "average pooling beats conv on rmse (the paper's abs_rel ties)",
            ),
            compare(cells, e[2], e[1], text="average pooling beats depthwise conv"),
        ]
    return []


def ordering_text(checks: list[Check], spread: float | None, paper: bool = True) -> str:
    """Return the sentences saying whether the paper's ordering holds (or, for a table the
    paper does not have, which comparisons come out as stated), from the checks."""
    known = [c for c in checks if c.holds is not None]
    if not known:
        return "Not all rows were run: no ordering to compare."
    held = [c for c in known if c.holds]
    failed = [c for c in known if not c.holds]
    unresolved = [c for c in known if not c.resolved(spread)]
    text = (
        f"The paper's ordering holds here for {len(held)} of {len(known)} comparisons"
        if paper
        else f"The paper has no such table; here {len(held)} of {len(known)} comparisons come out"
    )
    if spread is not None and unresolved:
        verb = "is" if len(unresolved) == 1 else "are"
        text += (
            f", but {len(unresolved)} of the {len(known)} margins {verb} within the seed-to-seed "
            f"spread ({spread:.3f} abs_rel) and do not resolve either way at this budget"
        )
    text += "."
    if held:
        text += " Holds: " + "; ".join(f"{c.text} ({c.ours})" for c in held) + "."
    if failed:
        # The measured facts only: the numbers and where the margin falls against the seed
        # spread. No reason is given: none of them was tested by a run of its own.
        parts = []
        for c in failed:
            if not c.resolved(spread):
                why = ", within the spread"
            elif c.abs_rel and spread is not None and c.margin is not None:
                why = ", beyond the spread"
            else:
                why = ""
            parts.append(f"{c.text}: {c.ours}{why}")
        text += " Does not hold: " + "; ".join(parts) + "."
    return text


def render(
    tables: Sequence[Table],
    cells: dict[str, Cell],
    spread: float | None,
    header: str,
) -> str:
    """Return the whole markdown document."""
    out = [header]
    for table in tables:
        checks = table_checks(table, cells)
        out += [
            f"## Table {table.number}: {table.title}",
            "",
            markdown_table(table, cells),
            "",
            ordering_text(checks, spread, paper=table.number in PAPER),
            "",
        ]
    return "\n".join(out)


# --- Real data: NYU Depth v2 and ZJU-L5 under `selftof evaluate --protocol paper` ----------------

REAL_DATA_HEADING = "## Real data: NYU Depth v2 and ZJU-L5, `selftof evaluate --protocol paper`"
NOT_RUN = "not run here: dataset not available"
# (data set, row label, method key in metrics.json, drop rate, the paper's numbers or None)
REAL_ROWS: tuple[tuple[str, str, str, float, dict[str, float | None] | None], ...] = (
    ("nyu", "NN", "nearest", 0.0, PAPER["2"]["nearest"]),
    ("nyu", "GF", "guided", 0.0, PAPER["2"]["guided"]),
    ("nyu", "SelfToF (--model)", "selftof", 0.0, PAPER["2"]["td-dc-mms-tp"]),
    ("nyu", "SelfToF (--model)", "selftof", 0.2, PAPER["4"]["td-dc-mms-tp@0.2"]),
    ("nyu", "SelfToF (--model)", "selftof", 0.4, PAPER["4"]["td-dc-mms-tp@0.4"]),
    ("zjul5", "NN", "nearest", 0.0, None),
    ("zjul5", "GF", "guided", 0.0, None),
    ("zjul5", "SelfToF (--model)", "selftof", 0.0, None),
)
REAL_NAMES = {"nyu": "NYU Depth v2, official 654 test images", "zjul5": "ZJU-L5 (DELTAR), test"}


def _real_results(folder: Path | None) -> dict[tuple[str, float], dict[str, Any]] | None:
    """Return (method, drop rate) to the `all` row of a --protocol paper evaluation folder."""
    if folder is None:
        return None
    data = json.loads((folder / "metrics.json").read_text())
    if not data.get("settings", {}).get("paper_protocol"):
        raise SystemExit(f"{folder}: not an evaluation run with --protocol paper")
    return {
        (r["method"], float(r["drop_rate"])): r for r in data["results"] if r["region"] == "all"
    }


def real_data_section(evals: dict[str, Path | None]) -> str:
    """Return the real-data table: rows from paper-protocol evaluation folders, or NOT_RUN."""
    results = {name: _real_results(folder) for name, folder in evals.items()}
    lines = [
        REAL_DATA_HEADING,
        "",
        "Rows come from evaluation folders written by `selftof evaluate DATASET --protocol paper` "
        "(pass them as `--nyu-eval` and `--zjul5-eval`; `--real-only` rewrites this section "
        "alone). docs/datasets.md says where each data set is published and gives the commands "
        "from the download to these rows.",
        "",
        "| data | row | SR | numbers | " + " | ".join(METRICS) + " |",
        "| --- | --- | --- | --- |" + " ---: |" * len(METRICS),
    ]
    for data, label, method, rate, paper in REAL_ROWS:
        found = results.get(data)
        row = None if found is None else found.get((method, rate))
        if row is None:
            why = NOT_RUN if found is None else "not in the evaluation given"
            ours = f"| {REAL_NAMES[data]} | {label} | {rate:g} | ours | {why} |" + " |" * (
                len(METRICS) - 1
            )
        else:
            ours = (
                f"| {REAL_NAMES[data]} | {label} | {rate:g} | ours | "
                + " | ".join(_fmt(row.get(m)) for m in METRICS)
                + " |"
            )
        lines.append(ours)
        if paper is not None:
            lines.append(
                "| | | | paper | " + " | ".join(_fmt(paper.get(m)) for m in METRICS) + " |"
            )
    lines.append("")
    return "\n".join(lines)


def write_real_only(out: Path, evals: dict[str, Path | None]) -> None:
    """Replace the real-data section of an existing document (the rest stays as generated)."""
    text = out.read_text() if out.is_file() else ""
    head = text.split(REAL_DATA_HEADING)[0].rstrip("\n")
    write_atomic(out, (head + "\n\n" if head else "") + real_data_section(evals))


def write_atomic(path: Path, text: str) -> None:
    """Write text to `path` through a temporary file in its folder and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as stream:
            stream.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# --- The whole run --------------------------------------------------------------------------------


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(",") if v.strip())


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line (the `--paper` recipe fills what is not given)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="cache folder for every stage")
    parser.add_argument(
        "--out", type=Path, default=REPO / "docs" / "paper-tables.md", help="markdown to write"
    )
    parser.add_argument("--preset", choices=["cpu", "paper"], help="training preset [cpu]")
    parser.add_argument(
        "--paper",
        action="store_true",
        help=f"the full recipe: paper preset, {PAPER_STEPS} steps, {PAPER_FRAMES} frames (a GPU)",
    )
    parser.add_argument("--steps", type=int, help=f"optimiser steps per row [cpu: {CPU_STEPS}]")
    parser.add_argument(
        "--frames", type=int, help=f"frames per training session [cpu: {CPU_FRAMES}]"
    )
    parser.add_argument("--test-frames", type=int, default=120, help="frames per held-out one")
    parser.add_argument("--train-seeds", default="31,32,33", help="training sessions")
    parser.add_argument("--test-seeds", default="91,92", help="held-out sessions")
    parser.add_argument("--gen-seeds", default="71,72", help="generalisation sessions")
    parser.add_argument("--max-eval-frames", type=int, default=120, help="scored, evenly spaced")
    parser.add_argument("--seed", type=int, default=0, help="training and drop-mask seed")
    parser.add_argument("--device", default="auto", help="auto, cpu, cuda, ...")
    parser.add_argument("--tables", default="1,2,3,4,5,6", help="which tables to run")
    parser.add_argument("--no-spread", action="store_true", help="skip the second SelfToF seed")
    parser.add_argument(
        "--switches", action="store_true", help="also the published code's switches (4 runs)"
    )
    parser.add_argument("--threads", type=int, help="torch threads [default: torch's]")
    parser.add_argument(
        "--nyu-eval", type=Path, help="a `selftof evaluate --protocol paper` folder of NYU"
    )
    parser.add_argument(
        "--zjul5-eval", type=Path, help="a `selftof evaluate --protocol paper` folder of ZJU-L5"
    )
    parser.add_argument(
        "--real-only", action="store_true", help="rewrite only the real-data section of --out"
    )
    args = parser.parse_args(argv)
    args.preset = args.preset or ("paper" if args.paper else "cpu")
    args.steps = args.steps or (PAPER_STEPS if args.paper else CPU_STEPS)
    args.frames = args.frames or (PAPER_FRAMES if args.paper else CPU_FRAMES)
    return args


def _datasets(
    work: Path, args: argparse.Namespace, size: int
) -> tuple[list[Path], dict[str, Path]]:
    train_seeds, test_seeds, gen_seeds = (
        _ints(args.train_seeds),
        _ints(args.test_seeds),
        _ints(args.gen_seeds),
    )
    if len({*train_seeds} | {*test_seeds} | {*gen_seeds}) != len(
        train_seeds + test_seeds + gen_seeds
    ):
        raise SystemExit("training, held-out and generalisation seeds must all differ")
    data = work / "datasets"
    train = [
        ingest_dataset(
            [simulate(work, s, args.frames, (), "default")],
            data / f"train-{s}-{args.frames}-{size}",
            size,
        )
        for s in train_seeds
    ]
    sets = {}
    for name, seeds, overrides in (
        ("test", test_seeds, ()),
        ("gen", gen_seeds, GEN_OVERRIDES),
    ):
        tag = "default" if not overrides else "gen"
        logs = [simulate(work, s, args.test_frames, overrides, tag) for s in seeds]
        seeds_tag = "-".join(map(str, seeds))
        sets[name] = ingest_dataset(
            logs, data / f"{name}-{seeds_tag}-{args.test_frames}-{size}", size
        )
    return train, sets


def main(argv: Sequence[str] | None = None) -> None:
    """Run every stage (or reuse it), then write the tables."""
    args = parse_args(argv)
    evals = {"nyu": args.nyu_eval, "zjul5": args.zjul5_eval}
    if args.real_only:
        write_real_only(args.out, evals)
        print(f"wrote the real-data section of {args.out}", flush=True)
        return

    import torch

    from selftof.train.config import train_preset

    if args.threads:
        torch.set_num_threads(args.threads)
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    wanted = set(args.tables.split(","))
    tables = [t for t in TABLES if t.number in wanted] + ([SWITCHES] if args.switches else [])
    if not tables:
        raise SystemExit(f"--tables: choose from {', '.join(t.number for t in TABLES)}")
    size = train_preset(args.preset).height
    started = time.monotonic()
    print(f"machine: {machine()}", flush=True)
    train_sets, eval_data = _datasets(work, args, size)
    data_s = time.monotonic() - started

    recipe = Recipe(
        args.preset, args.steps, args.seed, args.device, _ints(args.train_seeds), args.frames
    )
    radius = guided_radius_for(size)
    eval_sets = {
        name: EvalSet(
            name,
            path,
            f"{path.name}-max{args.max_eval_frames}-seed{args.seed}",
            args.max_eval_frames,
            args.seed,
            radius,
        )
        for name, path in eval_data.items()
    }
    runs = all_runs(tables, spread=not args.no_spread)
    needs: dict[Run, dict[str, set[float]]] = {}
    for table in tables:
        for entry in table.entries:
            if entry.run is not None:
                needs.setdefault(entry.run, {}).setdefault(entry.test_set, set()).add(entry.test_sr)
    needs.setdefault(SPREAD_RUN, {}).setdefault("test", set()).add(0.0)
    if args.no_spread:
        needs.pop(SPREAD_RUN, None)

    training: dict[str, dict[str, Any]] = {}
    results: dict[tuple[str, str], dict[str, Any]] = {}
    for i, run in enumerate(runs, 1):
        print(f"[{i}/{len(runs)}] {run.key}", flush=True)
        training[run.key] = train_run(work, train_sets, recipe, run)
        run_dir = work / "runs" / recipe.tag / run.key
        for set_name, rates in needs[run].items():
            results[(run.key, set_name)] = evaluate_cached(
                work,
                recipe.tag,
                eval_sets[set_name],
                run.key,
                tuple(sorted({0.0, *rates})),
                model=run_dir,
                device=args.device,
            )
    baseline_sets = {e.test_set for t in tables for e in t.entries if e.baseline is not None}
    for set_name in sorted(baseline_sets):
        results[("baselines", set_name)] = evaluate_cached(
            work, recipe.tag, eval_sets[set_name], "baselines", (0.0,)
        )

    cells: dict[str, Cell] = {}
    for table in tables:
        for entry in table.entries:
            if entry.run is not None:
                result = results[(entry.run.key, entry.test_set)]
                cell = _cell(result, "selftof", entry.test_sr)
                if training[entry.run.key]["config"]["objective"] == "supervised":
                    # Supervised training leaves the PoseNet as initialised: no pose to report
                    # (the paper's "-").
                    cell.update(dict.fromkeys(POSE_METRICS))
                cells[_entry_id(entry)] = cell
            else:
                assert entry.baseline is not None
                result = results[("baselines", entry.test_set)]
                cells[_entry_id(entry)] = _cell(result, entry.baseline, entry.test_sr)
    spread = None
    if not args.no_spread:
        first = _cell(results[(Run(SELFTOF).key, "test")], "selftof", 0.0)["abs_rel"]
        second = _cell(results[(SPREAD_RUN.key, "test")], "selftof", 0.0)["abs_rel"]
        spread = abs(first - second)

    total_s = time.monotonic() - started
    header = _header(args, recipe, size, training, results, eval_sets, spread, data_s, total_s)
    write_atomic(args.out, render(tables, cells, spread, header) + "\n" + real_data_section(evals))
    write_json(
        work / "results" / recipe.tag / "paper_tables.json",
        {
            "settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
            "machine": machine(),
            "training": training,
            "cells": cells,
            "spread_abs_rel": spread,
            "seconds": {"data": data_s, "total": total_s},
        },
    )
    per_row = [t["s_per_step"] * t["steps"] for t in training.values()]
    print(
        f"wrote {args.out}: {len(tables)} tables, {len(runs)} runs "
        f"(training {sum(per_row):.0f} s this recipe, {total_s:.0f} s this invocation)",
        flush=True,
    )


def _header(
    args: argparse.Namespace,
    recipe: Recipe,
    size: int,
    training: dict[str, dict[str, Any]],
    results: dict[tuple[str, str], dict[str, Any]],
    eval_sets: dict[str, EvalSet],
    spread: float | None,
    data_s: float,
    total_s: float,
) -> str:
    """Return the document's opening: what was run, how, where, and how to rerun it."""
    from selftof.train.config import train_preset

    cfg = train_preset(args.preset)
    reduced = args.preset == "cpu"
    seconds = [t["seconds"] for t in training.values()]
    rates = sorted(t["s_per_step"] for t in training.values())
    s_per_step = rates[len(rates) // 2] if rates else 0.0
    frames = {
        name: next((r["frames"] for (k, s), r in results.items() if s == name), 0)
        for name in eval_sets
    }
    command = (
        f".venv/bin/python benchmarks/paper_tables.py --work {args.work} --steps {args.steps} "
        f"--frames {args.frames} --test-frames {args.test_frames} "
        f"--max-eval-frames {args.max_eval_frames}"
        + (" --paper" if args.paper else f" --preset {args.preset}")
    )
    recipe_text = (
        f"the `{args.preset}` training preset ({cfg.height}x{cfg.width}, batch {cfg.batch_size}, "
        f"Adam lr {cfg.optim.lr:g} dropping to {cfg.optim.lr_final:g} after "
        f"{cfg.optim.drop_at:.0%} of the run) for **{args.steps} optimiser steps per row**, "
        f"seed {args.seed}, no ImageNet weights"
    )
    lines = [
        "# The paper's tables, from our code",
        "",
        "Generated by `benchmarks/paper_tables.py`; do not edit by hand. Rerun:",
        "",
        "```",
        command,
        "```",
        "",
        f"**Recipe.** Every row: {recipe_text}. "
        + (
            "This is a **reduced recipe for a CPU**, far from the paper's (40 epochs of 47K NYU "
            "triplets at 256x256, batch 32, from ImageNet weights); orderings that depend on "
            "long training may not show. `--paper` runs the full preset on a GPU."
            if reduced
            else "This is the paper preset on one device, with a step budget instead of 40 epochs."
        ),
        "",
        f"**Data** (the simulator, `selftof.sim`): training sessions seeds {args.train_seeds} "
        f"({args.frames} frames each); held-out sessions seeds {args.test_seeds} and, for Table "
        f"3, sessions seeds {args.gen_seeds} of another distribution ({', '.join(GEN_OVERRIDES)}); "
        f"{args.test_frames} frames each, ingested at {size}x{size}. Scored: "
        f"{frames.get('test', 0)} held-out frames and {frames.get('gen', 0)} generalisation "
        "frames (evenly spaced, at most "
        f"{args.max_eval_frames}), by `selftof evaluate`'s code: metrics per image on "
        "0.01-10 m pixels, then the mean; rows without scale recovery median-scaled per image "
        "(SA = No); drop masks seeded per frame (SR = zones dropped at test, and for rows "
        "trained with drops at training too); the guided filter with the paper's radius scaled "
        f"to the input ({eval_sets['test'].guided_radius_px} px); pose errors (Table 3) of the "
        "run's PoseNet over both source frames of each triplet against the simulator's poses "
        "(rot: angle of R_pred^T R_gt; tr: angle between the translations).",
        "",
        "**Resolution.** "
        + (
            f"SelfToF trained again with seed {args.seed + 1} differs by {spread:.3f} abs_rel: "
            "an ordering with a smaller margin is not resolved at this budget."
            if spread is not None
            else "Not measured (`--no-spread`)."
        ),
        "",
        f"**Machine:** {machine()}. Training {sum(seconds):.0f} s for {len(seconds)} runs "
        f"({min(seconds, default=0):.0f}-{max(seconds, default=0):.0f} s each, median "
        f"{s_per_step:.2f} s per step with setup; each run's time as it was trained); this "
        f"invocation {total_s:.0f} s, of which {data_s:.0f} s data (stages cached by earlier "
        "invocations cost nothing here). Paper numbers: NYU Depth v2, from the paper's tables.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
