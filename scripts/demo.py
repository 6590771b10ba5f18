"""The README's demo: run every stage of selftof that exists, on bundled defaults.

It grows as the stages land; each stage prints where its output is.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

OUT = Path("demo-output")


def run(*args: str) -> None:
    """Run one `selftof` command, echoing it first; stop the demo if it fails."""
    cmd = [sys.executable, "-m", "selftof_cli", *args]
    print("$ selftof " + " ".join(args), flush=True)
    subprocess.run(cmd, check=True)


def main() -> None:
    OUT.mkdir(exist_ok=True)
    run("--help")


if __name__ == "__main__":
    main()
