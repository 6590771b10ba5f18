"""The README's demo: the whole chain on bundled defaults, on a laptop CPU.

simulate a session -> inspect it -> ingest it -> train the `cpu` preset briefly -> enhance the log
-> evaluate against the simulated ground truth -> save a Rerun recording. Every output lands in
demo-output/ and the end prints where each one is. Stages whose command is not installed are
skipped with a note.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import click

from selftof_cli.main import cli

OUT = Path(os.environ.get("SELFTOF_DEMO_OUT", "demo-output"))
TRAIN_STEPS = os.environ.get("SELFTOF_DEMO_STEPS", "200")


def have(command: str) -> bool:
    """Return whether this install has the `selftof` subcommand."""
    return command in cli.list_commands(click.Context(cli))


def run(*args: str) -> None:
    """Run one `selftof` command, echoing it first; stop the demo if it fails."""
    print(f"\n$ selftof {' '.join(args)}", flush=True)
    start = time.monotonic()
    subprocess.run([sys.executable, "-m", "selftof_cli", *args], check=True)
    print(f"  ({time.monotonic() - start:.0f} s)", flush=True)


def main() -> None:
    if OUT.exists():
        shutil.rmtree(OUT)
    OUT.mkdir()
    log = OUT / "demo.mcap"
    dataset = OUT / "dataset"
    run_dir = OUT / "run"
    enhanced = OUT / "demo.depth.mcap"
    evaluation = OUT / "evaluation"
    recording = OUT / "demo.rrd"
    outputs: list[tuple[str, Path]] = []

    run("simulate", "-o", str(log), "--seed", "0", "--image-format", "jpeg")
    outputs.append(("simulated log", log))
    run("inspect", str(log))
    run("ingest", str(log), "-o", str(dataset), "--size", "128", "--stride", "2")
    outputs.append(("dataset", dataset))
    run(
        "train",
        str(dataset),
        "-o",
        str(run_dir),
        "--preset",
        "cpu",
        "--max-steps",
        TRAIN_STEPS,
    )
    outputs.append(("trained model", run_dir / "model.pt"))
    view_input = log
    if have("enhance"):
        run("enhance", str(log), "-o", str(enhanced), "--model", str(run_dir))
        outputs.append(("log with enhanced depth", enhanced))
        view_input = enhanced
    else:
        print("\n(enhance is not in this install yet; skipped)")
    if have("evaluate"):
        run(
            "evaluate",
            str(dataset),
            "--model",
            str(run_dir),
            "--methods",
            "selftof,nearest,bilinear,guided",
            "-o",
            str(evaluation),
        )
        outputs.append(("evaluation", evaluation))
    if have("view"):
        run("view", str(view_input), "--save", str(recording))
        outputs.append(("Rerun recording (open with: rerun " + str(recording) + ")", recording))

    print("\nDemo outputs:")
    for name, path in outputs:
        print(f"  {name}: {path}")


if __name__ == "__main__":
    main()
