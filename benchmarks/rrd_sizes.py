"""Print what each entity of a Rerun recording takes, and the file's size.

The sizes are of the Arrow data as Rerun holds it (before the file's LZ4 compression of each
chunk), so they add up to a little more or less than the file.

    .venv/bin/python benchmarks/rrd_sizes.py demo-output/demo.rrd
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path)
    args = parser.parse_args()
    from rerun.chunk import RrdReader

    sizes: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(args.recording).stream().to_chunks():
        sizes[chunk.entity_path] += chunk.to_record_batch().nbytes
    print("| entity | MB |\n| --- | --- |")
    for entity, size in sorted(sizes.items(), key=lambda item: -item[1]):
        if size >= 10_000:
            print(f"| `{entity}` | {size / 1e6:.1f} |")
    print(f"| all entities | {sum(sizes.values()) / 1e6:.1f} |")
    print(f"| the file | {args.recording.stat().st_size / 1e6:.1f} |")


if __name__ == "__main__":
    main()
