"""The storage layer under both readers: one way to find a log's files and to read an MCAP file."""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest
from unit.io import logmaker as lm

import selftof.io.passthrough as passthrough_module
from selftof.io.errors import LogError
from selftof.io.passthrough import PassthroughReader, RawMessage
from selftof.io.reader import open_log
from selftof.io.source import McapFile, log_files

SPEC = lm.LogSpec(frames=8)


def test_both_readers_refuse_the_same_inputs_with_the_same_message(tmp_path: Path) -> None:
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    lm.write_log(mixed / "a.mcap", SPEC)
    lm.write_log(mixed / "b.bag", SPEC, "ros1")
    empty = tmp_path / "empty"
    empty.mkdir()
    for path, match in (
        (tmp_path / "none.mcap", "does not exist"),
        (empty, "holds no .mcap, .db3 or .bag"),
        (mixed, "mixes storage kinds"),
    ):
        with pytest.raises(LogError, match=match) as by_reader:
            open_log(path)
        with pytest.raises(LogError, match=match) as by_copier:
            PassthroughReader(path)
        assert str(by_reader.value) == str(by_copier.value)


def test_a_split_mcap_folder_is_its_files_of_one_kind(tmp_path: Path) -> None:
    folder = tmp_path / "split"
    folder.mkdir()
    lm.write_log(folder / "b.mcap", SPEC)
    shutil.copy(folder / "b.mcap", folder / "a.mcap")
    storage = log_files(folder)
    assert storage.kind == "mcap" and [f.name for f in storage.files] == ["a.mcap", "b.mcap"]


def test_a_cut_file_is_scanned_and_both_readers_recover_the_same_messages(tmp_path: Path) -> None:
    path = lm.cut(lm.write_chunked_mcap(tmp_path / "c.mcap", lm.LogSpec(frames=40), 16_000), 0.6)
    mcap = McapFile(path)
    try:
        assert mcap.summary is None and mcap.damage is not None
    finally:
        mcap.close()
    with open_log(path) as reader:
        read = [(m.topic, m.log_time_ns) for m in reader.messages()]
        (salvage,) = reader.salvaged
    with PassthroughReader(path) as copier:
        copied = [
            (r.channel.topic, r.log_time_ns) for r in copier.records() if isinstance(r, RawMessage)
        ]
        (copied_salvage,) = copier.salvaged
    assert read == copied and 0 < salvage.messages == len(read)
    assert copied_salvage == salvage


def test_the_copier_imports_no_private_name_of_the_reader() -> None:
    tree = ast.parse(Path(passthrough_module.__file__).read_text(encoding="utf-8"))
    from_reader = [
        alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module == "selftof.io.reader"
        for alias in node.names
    ]
    assert not [name for name in from_reader if name.startswith("_")]
