"""scripts/room_corpus.py: rooms rendered and ingested in shards, resumable, with the triplet
stride the command gives (a pose corpus takes a target at every frame)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import room_corpus


def _triplets(shard: Path) -> int:
    return int(json.loads((shard / "manifest.json").read_text())["triplets"])


def test_a_stride_one_corpus_has_a_triplet_at_every_frame_that_has_both_sources(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--rooms", "2", "--frames", "12", "--width", "64", "--height", "48"]
    common += ["--size", "32", "--hires-every", "0", "--shard-rooms", "1", "--workers", "1"]
    assert room_corpus.main(["--work", str(tmp_path / "s1"), *common, "--stride", "1"]) == 0
    assert room_corpus.main(["--work", str(tmp_path / "s5"), *common, "--stride", "5"]) == 0
    shards = sorted((tmp_path / "s1" / "ds").glob("shard-*"))
    assert [s.name for s in shards] == ["shard-000", "shard-001"]
    dense = sum(_triplets(s) for s in shards)
    sparse = sum(_triplets(s) for s in (tmp_path / "s5" / "ds").glob("shard-*"))
    assert dense > 2 * sparse > 0
    capsys.readouterr()
    # Run again: every room and shard is there, nothing is rendered or ingested anew.
    assert room_corpus.main(["--work", str(tmp_path / "s1"), *common, "--stride", "1"]) == 0
    out = capsys.readouterr().out
    assert "2 rooms, 2 already rendered" in out and "ingested" not in out


def test_nonsense_counts_are_refused(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        room_corpus.main(["--work", str(tmp_path), "--stride", "0"])
    assert not (tmp_path / "logs").exists()
