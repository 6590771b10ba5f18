"""Where a command may write, and how: the one output rule every selftof command follows.

- An output is never written onto, inside or around an input (paths compared resolved, symbolic
  links followed), with `force` or without.
- An existing output is replaced only with `force`, and only when it is what the same command
  makes (recognised by its format and marker, `OutputKind.recognise`) holding nothing else: a
  foreign file, a folder with other content or a symbolic link is never replaced. An empty folder
  is used as it is where the output is a folder (there is nothing in it to lose).
- The output's name may not contradict its format (a ROS 1 bag named `.mcap`, a dataset folder
  named `.mcap`): it could not be read back.
- Its parent folder must exist (a training run's may be created) and take files; the file system's
  refusal (permission, read-only, not a folder, disk full) is one `OutputError` naming the path.
- Outputs are built under a hidden temporary name beside their destination and renamed into place
  complete (`staged_output`); an error or Ctrl-C leaves nothing partial and the old output intact.
  Small files are written the same way (`atomic_file`; `atomic_write` for text or bytes,
  `atomic_write_json` for selftof's JSON records).
- Files and folders get the user's umask, as any Unix tool's do (no owner-only temporaries left).

docs/safety.md lists what each command writes and what `--force` may replace.
"""

from __future__ import annotations

import contextlib
import fnmatch
import json
import os
import shutil
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Literal, overload

from selftof.errors import SelftofError, UsageError

__all__ = [
    "FILE_SUFFIXES",
    "OutputError",
    "OutputKind",
    "atomic_file",
    "atomic_write",
    "atomic_write_json",
    "check_not_input",
    "check_output",
    "file_mode",
    "folder_recogniser",
    "json_format",
    "output_in_place",
    "remove_partials",
    "staged_output",
]

FILE_SUFFIXES = frozenset(
    {".mcap", ".bag", ".db3", ".rrd", ".pt", ".pth", ".json", ".csv", ".npy", ".png", ".yaml"}
)
"""Suffixes of files: a folder output whose name ends in one would read as a file of that kind."""

_SHOWN = 3
"""Most foreign entries a refusal names."""

Recognise = Callable[[Path], "str | None"]
"""Return None when an existing path is this command's own output, else why it is not."""


class OutputError(SelftofError):
    """Raise when the file system refuses an output: no permission, read-only, not a folder."""


@dataclass(frozen=True)
class OutputKind:
    """What a command writes, and how an earlier output of it is recognised."""

    what: str
    """What the output is, with its article, for messages: "an MCAP log", "a dataset"."""
    command: str
    """The command that writes it: "selftof ingest"."""
    folder: bool
    """A folder (True) or a file."""
    recognise: Recognise
    """Return None for an existing path this command made and may replace, else why not."""
    suffix: str | None = None
    """The suffix a file output must have (".mcap"); None: any."""
    make_parents: bool = False
    """Create missing parent folders (a training run's `runs/a`), else they must exist."""
    exists_message: str = "{path} already exists; pass --force to replace it"
    """The refusal of an existing own output without `force` ({path} is filled in)."""


def _umask() -> int:
    """Return the process's umask (read from /proc where it can be, so nothing is changed)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


_UMASK_LOCK = threading.Lock()


def file_mode(folder: bool = False) -> int:
    """Return the mode a new file (or folder) gets under the user's umask: 0o644 under 022."""
    return (0o777 if folder else 0o666) & ~_umask()


def _resolved(path: str | os.PathLike[str]) -> Path:
    return Path(os.path.realpath(path))


def check_not_input(
    out: str | os.PathLike[str],
    inputs: Iterable[str | os.PathLike[str] | None],
    folder: bool = False,
) -> None:
    """Refuse (UsageError) an output that is, lies inside, or (`folder`: an output folder that
    replaces what it holds) holds an input; `check_output` applies it to every output, and a
    folder that only receives outputs (enhance's --output-dir) is checked with it alone."""
    target = _resolved(out)
    for given in inputs:
        if given is None or not os.path.lexists(given):
            continue
        source = _resolved(given)
        where = (
            "is"
            if target == source
            else "lies inside"
            if source in target.parents
            else "holds"
            if folder and target in source.parents
            else None
        )
        if where is not None:
            raise UsageError(
                f"output {out} {where} the input {given}; refusing to write there, also with "
                "--force: choose another output"
            )


def _suffix(out: Path, kind: OutputKind) -> None:
    """Refuse a name whose suffix contradicts the format written."""
    suffix = out.suffix.lower()
    if kind.folder:
        if suffix in FILE_SUFFIXES:
            raise UsageError(f"{out}: {kind.what} is written as a folder; name it without {suffix}")
        return
    if kind.suffix is not None and suffix != kind.suffix:
        better = out.with_suffix(kind.suffix) if suffix else out.with_name(out.name + kind.suffix)
        raise UsageError(
            f"{out}: {kind.what} is written as a {kind.suffix} file (tools read it back by its "
            f"name); name it {better}"
        )


def _probe(folder: Path) -> None:
    """Raise OutputError unless a file can be made in `folder` (what the writers will do)."""
    try:
        made = tempfile.mkdtemp(dir=folder, prefix=".selftof-probe-")
        os.rmdir(made)
    except OSError as err:
        raise OutputError(f"cannot write in {folder}: {err.strerror or err}") from err


def _parent(out: Path, kind: OutputKind) -> None:
    """Refuse an output whose parent folder is missing (unless made), not a folder, or refuses."""
    parent = out.parent
    if kind.make_parents:
        existing = parent
        while not existing.exists() and existing != existing.parent:
            if existing.is_symlink():
                raise UsageError(f"{existing} is a broken symbolic link, not a folder")
            existing = existing.parent
        if not existing.is_dir():
            raise UsageError(f"{existing} is a file, not a folder; choose another output")
        _probe(existing)
        return
    if not parent.exists():
        raise UsageError(f"folder {parent} does not exist; create it or choose another output")
    if not parent.is_dir():
        raise UsageError(f"{parent} is a file, not a folder; choose another output")
    _probe(parent)


def check_output(
    path: str | os.PathLike[str],
    kind: OutputKind,
    *,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    force: bool = False,
) -> Path:
    """Refuse an output the rule does not allow (see the module); return it as a Path.

    Raises UsageError (exit code 2) for a refusal, OutputError (1) where the file system refuses.
    """
    out = Path(path)
    try:
        _check(out, kind, tuple(inputs), force)
    except OSError as err:  # a path the system will not even look at (permission, a loop)
        raise OutputError(f"cannot use {out}: {err.strerror or err}") from err
    return out


def _check(out: Path, kind: OutputKind, inputs: tuple[Any, ...], force: bool) -> None:
    check_not_input(out, inputs, kind.folder)
    if not out.name or out.name in (".", ".."):
        raise UsageError(f"output {out} is a folder's own name, not a name for {kind.what}")
    if out.is_symlink():
        raise UsageError(f"{out} is a symbolic link; refusing to replace it, choose another output")
    if out.is_dir() and not kind.folder:
        raise UsageError(
            f"{out} is a folder; name the {kind.suffix or 'output'} file to write, e.g. "
            f"{out / ('out' + (kind.suffix or ''))}"
        )
    _suffix(out, kind)
    if out.exists():
        if out.is_dir() and not any(out.iterdir()):
            pass  # an empty folder: nothing to lose, used as it is
        else:
            why = kind.recognise(out)
            if why is not None:
                also = " (also with --force)" if force else ""
                raise UsageError(
                    f"{out} {why}; {kind.command} replaces only {kind.what} it wrote, so it "
                    f"refuses{also}: choose another output, or move it away yourself"
                )
            if not force:
                raise UsageError(kind.exists_message.format(path=out))
    _parent(out, kind)


def json_format(path: Path) -> str | None:
    """Return the `format` field of a JSON object file (how selftof marks what it wrote), or
    None when the file is missing, unreadable, not JSON or has none."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    value = data.get("format") if isinstance(data, dict) else None
    return value if isinstance(value, str) else None


def folder_recogniser(
    marker: Callable[[Path], bool], allowed: tuple[str, ...], what: str
) -> Recognise:
    """Return a `recognise` for folder outputs: `marker(folder)` must hold, and every entry must
    match one of the `allowed` name patterns (a folder name ends in "/": its content is ours).

    `what` names the marker for the message ("no manifest.json of a selftof dataset").
    """

    def recognise(path: Path) -> str | None:
        if not path.is_dir():
            return "is a file"
        foreign = []
        for entry in sorted(path.iterdir()):
            pattern = entry.name + "/" if entry.is_dir() else entry.name
            if not any(fnmatch.fnmatchcase(pattern, p) for p in allowed):
                foreign.append(pattern)
        if foreign:
            shown = ", ".join(foreign[:_SHOWN]) + (", ..." if len(foreign) > _SHOWN else "")
            return f"is a folder with other content ({shown})"
        if not marker(path):
            return f"is a folder with {what}"
        return None

    return recognise


def _made_parents(out: Path, kind: OutputKind) -> list[Path]:
    """Return the parent folders of `out` that do not exist yet, outermost last."""
    missing = []
    parent = out.parent
    while kind.make_parents and not parent.exists() and parent != parent.parent:
        missing.append(parent)
        parent = parent.parent
    return missing


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _output_error(err: OSError, out: Path) -> OutputError:
    """Return the OS error met while writing `out` as one line naming `out`."""
    return OutputError(f"cannot write {out}: {err.strerror or err}")


@contextlib.contextmanager
def staged_output(
    path: str | os.PathLike[str],
    kind: OutputKind,
    *,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    force: bool = False,
) -> Iterator[Path]:
    """Check `path` (`check_output`), then yield a path to build the output at: a hidden
    temporary folder beside `path` holds it under `path`'s name. A clean exit moves it into place
    (replacing the old output, which `check_output` allowed); an error removes it.

    The caller makes the file or folder at the yielded path itself (with `open` or `mkdir`, so
    it gets the user's umask).
    """
    inputs = tuple(inputs)
    out = check_output(path, kind, inputs=inputs, force=force)
    try:
        stage = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".partial"))
    except OSError as err:
        raise OutputError(f"cannot write in {out.parent}: {err.strerror or err}") from err
    target = stage / out.name
    try:
        try:
            yield target
        except OSError as err:
            if err.filename and stage in Path(os.fsdecode(err.filename)).parents:
                raise _output_error(err, out) from err
            raise
        if not os.path.lexists(target):
            raise RuntimeError(f"{kind.command} made nothing at {target}")
        # It may have appeared (or changed) while this one was being made.
        check_output(out, kind, inputs=inputs, force=force)
        old = stage / ".replaced"
        try:
            if os.path.lexists(out):
                os.replace(out, old)
            try:
                os.replace(target, out)
            except OSError:
                if os.path.lexists(old):
                    os.replace(old, out)
                raise
        except OSError as err:
            raise _output_error(err, out) from err
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def remove_partials(path: str | os.PathLike[str]) -> list[Path]:
    """Remove what killed writers of `path` left: `staged_output`'s hidden `.NAME.*.partial`
    folders beside it (a process killed outright cannot remove its own). Call it only when no
    writer of `path` is running. Return the folders removed."""
    out = Path(path)
    removed = []
    with contextlib.suppress(OSError):
        for stage in out.parent.glob(f".{_glob_escape(out.name)}.*.partial"):
            if stage.is_dir() and not stage.is_symlink():
                shutil.rmtree(stage, ignore_errors=True)
                removed.append(stage)
    return removed


def _glob_escape(name: str) -> str:
    """Return `name` with glob's special characters taken literally."""
    return "".join(f"[{c}]" if c in "*?[]" else c for c in name)


@contextlib.contextmanager
def output_in_place(
    path: str | os.PathLike[str],
    kind: OutputKind,
    *,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    force: bool = False,
    keep: Callable[[Path], bool] = lambda _path: False,
) -> Iterator[Path]:
    """Check `path` (`check_output`) for an output written in place over a long time (a training
    run, watched while it grows), and yield it.

    An old output that `force` replaces is moved aside first; a clean exit deletes it. On an
    error, what was made at `path` is removed unless `keep(path)` says it is worth keeping (a
    run with a checkpoint), and the old output is put back; parent folders made for it go too.
    """
    out = check_output(path, kind, inputs=inputs, force=force)
    made_parents = _made_parents(out, kind)
    aside: Path | None = None
    if os.path.lexists(out):
        try:
            aside = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".old"))
            os.replace(out, aside / out.name)
        except OSError as err:
            if aside is not None:
                shutil.rmtree(aside, ignore_errors=True)
            raise OutputError(f"cannot replace {out}: {err.strerror or err}") from err
    try:
        yield out
    except BaseException:
        if os.path.lexists(out) and not keep(out):
            _remove(out)
        if aside is not None and not os.path.lexists(out):
            os.replace(aside / out.name, out)
        for parent in made_parents:
            with contextlib.suppress(OSError):
                parent.rmdir()  # only when empty
        raise
    finally:
        if aside is not None:
            shutil.rmtree(aside, ignore_errors=True)


@overload
def atomic_file(
    path: str | os.PathLike[str], mode: Literal["wb"] = "wb", *, fsync: bool = False
) -> contextlib.AbstractContextManager[IO[bytes]]: ...
@overload
def atomic_file(
    path: str | os.PathLike[str], mode: Literal["w"], *, fsync: bool = False
) -> contextlib.AbstractContextManager[IO[str]]: ...
def atomic_file(
    path: str | os.PathLike[str], mode: str = "wb", *, fsync: bool = False
) -> contextlib.AbstractContextManager[IO[Any]]:
    """Open a temporary file beside `path` for writing ("wb", or "w" for UTF-8 text); on a
    clean exit give it the user's umask mode and rename it over `path`, else delete it.

    `fsync` flushes it to disk before the rename (checkpoints: a crash leaves the old or the new).
    """
    return _atomic_file(Path(path), mode, fsync)


@contextlib.contextmanager
def _atomic_file(path: Path, mode: str, fsync: bool) -> Iterator[IO[Any]]:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        stream: IO[Any] = (
            os.fdopen(fd, "w", encoding="utf-8", newline="\n")
            if mode == "w"
            else os.fdopen(fd, "wb")
        )
        with stream as f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write `data` (text as UTF-8) to `path` atomically, with the user's umask; return the path."""
    path = Path(path)
    if isinstance(data, str):
        with atomic_file(path, "w") as f:
            f.write(data)
    else:
        with atomic_file(path, "wb") as fb:
            fb.write(data)
    return path


def atomic_write_json(
    path: str | os.PathLike[str], data: object, *, allow_nan: bool = True
) -> Path:
    """Write `data` as selftof writes JSON records (indented by 2, a final newline) to `path`
    atomically (`atomic_write`); return the path.

    `allow_nan=False` refuses NaN and infinities (ValueError) before anything is written, for
    files other programs must parse as strict JSON.
    """
    return atomic_write(path, json.dumps(data, indent=2, allow_nan=allow_nan) + "\n")
