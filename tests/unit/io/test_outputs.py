"""The one output rule (`selftof.io.outputs`): where a command may write, and what --force may
replace."""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path

import pytest

from selftof.errors import UsageError
from selftof.io.outputs import (
    OutputError,
    OutputKind,
    atomic_file,
    atomic_write,
    atomic_write_json,
    check_output,
    file_mode,
    folder_recogniser,
    output_in_place,
    staged_output,
)


def _is_ours(path: Path) -> str | None:
    return None if path.read_bytes().startswith(b"OURS") else "is not one of ours"


FILE = OutputKind("a test file", "selftof test", folder=False, recognise=_is_ours, suffix=".out")
FOLDER = OutputKind(
    "a test folder",
    "selftof test",
    folder=True,
    recognise=folder_recogniser(lambda p: (p / "mark").is_file(), ("mark", "*.npy"), "no mark"),
)
RUN = OutputKind(
    "a test run",
    "selftof test",
    folder=True,
    recognise=folder_recogniser(lambda p: (p / "mark").is_file(), ("mark", "ckpt"), "no mark"),
    make_parents=True,
)


def _tree(root: Path) -> dict[str, bytes | None]:
    """Return every path under `root` (hidden ones too) with its bytes (None for folders)."""
    return {
        str(p.relative_to(root)): (None if p.is_dir() else p.read_bytes())
        for p in sorted(root.rglob("*"))
    }


def test_an_output_never_is_lies_in_or_holds_an_input(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    log = data / "log.out"
    log.write_bytes(b"OURS, but an input")
    link = tmp_path / "link.out"
    link.symlink_to(log)
    for out, kind, source, where in (
        (log, FILE, log, "is the input"),
        (data / "x.out", FILE, data, "lies inside the input"),
        (data, FOLDER, data, "is the input"),
        (tmp_path, FOLDER, log, "holds the input"),
    ):
        for force in (False, True):
            with pytest.raises(UsageError, match=where):
                check_output(out, kind, inputs=(source,), force=force)
    # A symbolic link to the input resolves to it; one to anything is never replaced.
    with pytest.raises(UsageError, match="is the input"):
        check_output(link, FILE, inputs=(log,), force=True)
    with pytest.raises(UsageError, match="symbolic link"):
        check_output(link, FILE, force=True)


def test_force_replaces_only_the_commands_own_output(tmp_path: Path) -> None:
    ours, theirs = tmp_path / "a.out", tmp_path / "b.out"
    ours.write_bytes(b"OURS 1")
    theirs.write_bytes(b"a user's file")
    with pytest.raises(UsageError, match="already exists; pass --force"):
        check_output(ours, FILE)
    assert check_output(ours, FILE, force=True) == ours
    for force in (False, True):
        with pytest.raises(UsageError, match="is not one of ours; selftof test replaces only"):
            check_output(theirs, FILE, force=force)
    folder = tmp_path / "folder"
    folder.mkdir()
    (folder / "mark").write_text("")
    (folder / "a.npy").write_bytes(b"")
    check_output(folder, FOLDER, force=True)
    (folder / "notes.txt").write_text("keep")
    with pytest.raises(UsageError, match=r"other content \(notes.txt\)"):
        check_output(folder, FOLDER, force=True)
    unmarked = tmp_path / "unmarked"
    unmarked.mkdir()
    (unmarked / "a.npy").write_bytes(b"")
    with pytest.raises(UsageError, match="no mark"):
        check_output(unmarked, FOLDER, force=True)


def test_an_empty_folder_is_used_a_folder_is_no_file(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    check_output(empty, FOLDER)  # nothing in it to lose: no --force needed
    for force in (False, True):  # and for a file output, --force would not help: never offered
        with pytest.raises(UsageError, match=r"is a folder; name the \.out file") as err:
            check_output(empty, FILE, force=force)
        assert "--force" not in str(err.value)


def test_names_that_contradict_the_format(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"written as a \.out file.*name it .*x\.out"):
        check_output(tmp_path / "x.mcap", FILE)
    with pytest.raises(UsageError, match=r"name it .*plain\.out"):
        check_output(tmp_path / "plain", FILE)
    with pytest.raises(UsageError, match="is written as a folder"):
        check_output(tmp_path / "ds.mcap", FOLDER)
    with pytest.raises(UsageError, match="folder's own name"):
        check_output(Path("."), FOLDER)


def test_parents_must_exist_and_take_files(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(UsageError, match="does not exist"):
        check_output(tmp_path / "no" / "x.out", FILE)
    with pytest.raises(UsageError, match="is a file, not a folder"):
        check_output(afile / "x.out", FILE)
    with pytest.raises(UsageError, match="is a file, not a folder"):
        check_output(afile / "deep" / "run", RUN)
    check_output(tmp_path / "runs" / "a", RUN)  # a run's parents are made
    assert not (tmp_path / "runs").exists()
    with pytest.raises(OutputError, match="cannot write in /proc"):
        check_output(Path("/proc/x.out"), FILE)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_staged_output_moves_into_place_or_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "a.out"
    with staged_output(out, FILE) as target:
        assert target.parent != tmp_path and target.name == "a.out"
        target.write_bytes(b"OURS new")
    assert out.read_bytes() == b"OURS new"
    with pytest.raises(KeyboardInterrupt), staged_output(out, FILE, force=True) as target:
        target.write_bytes(b"OURS half")
        raise KeyboardInterrupt
    assert out.read_bytes() == b"OURS new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.out"]
    with staged_output(out, FILE, force=True) as target:
        target.write_bytes(b"OURS newer")
    assert out.read_bytes() == b"OURS newer"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.out"]


def test_staged_output_refuses_one_that_appeared_meanwhile(tmp_path: Path) -> None:
    out = tmp_path / "a.out"
    with pytest.raises(UsageError, match="is not one of ours"), staged_output(out, FILE) as target:
        target.write_bytes(b"OURS")
        out.write_bytes(b"someone else's")
    assert out.read_bytes() == b"someone else's"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.out"]


def test_output_in_place_restores_the_old_run_on_failure(tmp_path: Path) -> None:
    run = tmp_path / "runs" / "a"
    run.mkdir(parents=True)
    (run / "mark").write_text("old")
    before = _tree(tmp_path)

    def has_ckpt(path: Path) -> bool:
        return (path / "ckpt").is_file()

    with pytest.raises(RuntimeError), output_in_place(run, RUN, force=True, keep=has_ckpt):
        assert not run.exists()  # moved aside while the new run starts
        run.mkdir()
        (run / "mark").write_text("new")
        raise RuntimeError("fails before its first checkpoint")
    assert _tree(tmp_path) == before
    with pytest.raises(RuntimeError), output_in_place(run, RUN, force=True, keep=has_ckpt):
        run.mkdir()
        (run / "ckpt").write_text("worth keeping")
        raise RuntimeError("fails later")
    assert (run / "ckpt").is_file() and not (run / "mark").exists()
    fresh = tmp_path / "new" / "deep" / "b"
    with pytest.raises(RuntimeError), output_in_place(fresh, RUN, keep=has_ckpt):
        fresh.mkdir(parents=True)
        raise RuntimeError
    assert not (tmp_path / "new").exists()  # the parents it made go too


def test_files_and_folders_get_the_users_umask(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        atomic_write(tmp_path / "a.txt", "x")
        with staged_output(tmp_path / "f", FOLDER) as target:
            target.mkdir()
            (target / "mark").write_text("")
        assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640 == file_mode()
        assert stat.S_IMODE((tmp_path / "f").stat().st_mode) == 0o750 == file_mode(folder=True)
    finally:
        os.umask(old)
    os.umask(0o022)
    try:
        atomic_write(tmp_path / "b.bin", b"x")
        assert stat.S_IMODE((tmp_path / "b.bin").stat().st_mode) == 0o644
    finally:
        os.umask(old)


def test_atomic_writes_leave_the_old_file_when_they_fail(tmp_path: Path) -> None:
    path = tmp_path / "record.json"
    atomic_write_json(path, {"format": "x", "values": [1, 2]})
    assert path.read_text() == json.dumps({"format": "x", "values": [1, 2]}, indent=2) + "\n"
    before = _tree(tmp_path)
    with pytest.raises(ValueError, match="JSON compliant"):
        atomic_write_json(path, {"value": float("nan")}, allow_nan=False)
    with pytest.raises(RuntimeError), atomic_file(path, "w") as f:
        f.write("half")
        raise RuntimeError("fails while writing")
    assert _tree(tmp_path) == before  # the old file as it was, no temporary left
    assert math.isnan(json.loads(atomic_write_json(path, {"v": float("nan")}).read_text())["v"])


def test_a_folder_replace_that_fails_leaves_the_old_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "f"
    out.mkdir()
    (out / "mark").write_text("old")
    before = _tree(tmp_path)
    with pytest.raises(RuntimeError), staged_output(out, FOLDER, force=True) as target:
        target.mkdir()
        (target / "mark").write_text("half")
        raise RuntimeError("the write fails")
    assert _tree(tmp_path) == before
    real_replace = os.replace

    def refuse_new(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        if Path(src).name == "f" and Path(dst) == out:
            raise OSError(28, "No space left on device")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", refuse_new)
    with (
        pytest.raises(OutputError, match=r"cannot write .*f: No space left on device"),
        staged_output(out, FOLDER, force=True) as target,
    ):
        target.mkdir()
        (target / "mark").write_text("new")
    assert _tree(tmp_path) == before  # the rename into place failed: the old folder is back
