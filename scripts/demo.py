"""The README's demo: the whole chain on bundled defaults, on a laptop CPU.

simulate a session -> inspect it -> enhance it with the bundled default model -> ingest it ->
evaluate the default model against the simulated ground truth and the baselines -> fine-tune the
default model on the session, self-supervised (no ground truth), briefly -> evaluate the
fine-tuned model -> save a Rerun recording of the enhanced log. Every output lands in
demo-output/ and the end prints where each one is.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

OUT = Path(os.environ.get("SELFTOF_DEMO_OUT", "demo-output"))
FINE_TUNE_STEPS = os.environ.get("SELFTOF_DEMO_STEPS", "60")
SEED = "5"
"""A room the default model was not trained on (docs/model-card.md lists its seeds)."""
CLASSIC = ("--drop-rate", "0,0.4", "--guided-radius", "5,8", "--guided-eps", "1,0.0001")
"""The evaluations' baselines: the guided filter at the published setting (5 px at 128, eps 1)
and at the setting tuned on validation room 81 (8 px, eps 1e-4), beside nearest and bilinear,
at 0 and 40 % of the zones dropped; each table ends with the best classic method and the
model's abs_rel against it."""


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
    enhanced = OUT / "demo.depth.mcap"
    dataset = OUT / "dataset"
    run_dir = OUT / "fine-tuned"
    recording = OUT / "demo.rrd"
    outputs: list[tuple[str, Path]] = []

    run("simulate", "-o", str(log), "--seed", SEED, "--image-format", "jpeg")
    outputs.append(("simulated log", log))
    run("inspect", str(log))
    run("enhance", str(log), "-o", str(enhanced))
    outputs.append(("log with enhanced depth (default model)", enhanced))
    run("ingest", str(log), "-o", str(dataset), "--size", "128", "--stride", "2")
    outputs.append(("dataset", dataset))
    run("evaluate", str(dataset), "--model", "default", "-o", str(OUT / "eval-default"), *CLASSIC)
    outputs.append(("evaluation of the default model", OUT / "eval-default"))
    run(
        "train",
        str(dataset),
        "-o",
        str(run_dir),
        "--init",
        "default",
        "--preset",
        "cpu",
        "--max-steps",
        FINE_TUNE_STEPS,
    )
    outputs.append(("fine-tuned model", run_dir / "model.pt"))
    eval_tuned = OUT / "eval-fine-tuned"
    run("evaluate", str(dataset), "--model", str(run_dir), "-o", str(eval_tuned), *CLASSIC)
    outputs.append(("evaluation of the fine-tuned model", eval_tuned))
    run("view", str(enhanced), "--save", str(recording))
    outputs.append(("Rerun recording (open with: rerun " + str(recording) + ")", recording))

    print("\nDemo outputs:")
    for name, path in outputs:
        print(f"  {name}: {path}")


if __name__ == "__main__":
    main()
