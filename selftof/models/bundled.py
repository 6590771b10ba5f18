"""The default model shipped inside the package: where it lies, its manifest, its hash check.

`selftof/models/default/` holds `manifest.json` and, once one is shipped, the model file it names:
a DepthNet exported by `selftof.models.export.export_depth_model` (half precision, no PoseNet,
under 40 MB). The manifest says explicitly whether a model is bundled (`"bundled": false` in a
checkout that has none) and, when one is, its file name, sha256, size, variant, zone grid, input
size and a one-line description. The name `default` (`DEFAULT_MODEL`) stands for that model
wherever a model is named: `selftof enhance --model default` (or no `--model`), `selftof train
--init default`, `resolve_model_file` and `load_depth_model`.

The environment variable `SELFTOF_DEFAULT_MODEL_DIR` points the name at another folder laid out
the same way (a fleet's own default model; the tests' tiny models).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from selftof._version import __version__
from selftof.errors import CheckpointError
from selftof.io.outputs import OutputKind, atomic_write_json

__all__ = [
    "DEFAULT_MODEL",
    "DEFAULT_MODEL_ENV",
    "MANIFEST_FILE",
    "MANIFEST_OUTPUT",
    "PACKAGE_DEFAULT_DIR",
    "DefaultManifest",
    "check_default_sha256",
    "default_model_dir",
    "default_model_file",
    "is_default_name",
    "read_manifest",
    "write_manifest",
]

DEFAULT_MODEL = "default"
"""The name that stands for the bundled model wherever a model path is taken."""
DEFAULT_MODEL_ENV = "SELFTOF_DEFAULT_MODEL_DIR"
"""Environment variable naming another folder to take the default model from."""
PACKAGE_DEFAULT_DIR = Path(__file__).resolve().parent / "default"
"""The folder inside the package that holds the bundled model and its manifest."""
MANIFEST_FILE = "manifest.json"
MANIFEST_FORMAT = "selftof-default-model"
MANIFEST_FORMAT_VERSION = 1
SHA_SHOWN = 12
"""Hex digits of a sha256 shown in messages."""
NAME_ANOTHER = "pass a trained model (--model or --init RUN_DIR_OR_CKPT)"
"""The fix a message names when the default cannot be used (enhance and evaluate take --model,
train takes --init)."""


@dataclass(frozen=True)
class DefaultManifest:
    """What `manifest.json` says of the bundled model."""

    bundled: bool
    """Whether a model file ships in the folder; False in a checkout that has none yet."""
    name: str = ""
    """Short name of the model, shown wherever it is used (e.g. `selftof-star-8x8-256`)."""
    file: str = ""
    """The model file's name, in the manifest's folder."""
    sha256: str = ""
    """Hex SHA-256 of the model file; checked on every load."""
    bytes: int = 0
    """Size of the model file."""
    variant: str = ""
    """Model preset it was trained as (`selftof-star`)."""
    grid: tuple[int, int] = (0, 0)
    """Zone grid (rows, cols) it expects."""
    input_size: tuple[int, int] = (0, 0)
    """(height, width) in pixels it was trained at."""
    precision: str = ""
    """How its weights are stored: fp16 or fp32."""
    description: str = ""
    """One line on what it is and what it was trained on."""
    model_card: str = ""
    """Where its model card is (a path in the selftof repository)."""
    format: str = field(default=MANIFEST_FORMAT)
    format_version: int = field(default=MANIFEST_FORMAT_VERSION)


def default_model_dir() -> Path:
    """Return the folder the default model is taken from (the package's, unless overridden)."""
    override = os.environ.get(DEFAULT_MODEL_ENV)
    return Path(override).expanduser() if override else PACKAGE_DEFAULT_DIR


def is_default_name(name: str | os.PathLike[str]) -> bool:
    """Return whether a model argument names the bundled model rather than a path.

    The bare name `default` always means the bundled model; a run folder that happens to be called
    `default` is reached through its file (`default/model.pt`) or an absolute path.
    """
    return os.fspath(name) == DEFAULT_MODEL


def _damaged(detail: str) -> CheckpointError:
    return CheckpointError(
        f"the bundled default model is missing or damaged ({detail}); "
        f"reinstall selftof or {NAME_ANOTHER}"
    )


def read_manifest(directory: Path | None = None) -> DefaultManifest:
    """Read and check the manifest of the default model folder (the current one by default)."""
    directory = default_model_dir() if directory is None else directory
    path = directory / MANIFEST_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise _damaged(f"no {MANIFEST_FILE} in {directory}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise _damaged(f"{path} is unreadable: {err}") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise _damaged(f"{path} is not a selftof default-model manifest")
    if data.get("format_version") != MANIFEST_FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has manifest format version {data.get('format_version')}, this selftof "
            f"({__version__}) reads version {MANIFEST_FORMAT_VERSION}; reinstall selftof"
        )
    try:
        manifest = _manifest_from(data)
    except (TypeError, ValueError) as err:
        raise _damaged(f"{path} has a bad entry: {err}") from None
    if manifest.bundled and not (manifest.file and len(manifest.sha256) == 64):
        raise _damaged(f"{path} names no model file and sha256")
    return manifest


def _manifest_from(data: dict[str, Any]) -> DefaultManifest:
    """Build a manifest from parsed JSON, strictly (unknown keys and bad types are errors)."""
    known = set(DefaultManifest.__dataclass_fields__)
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"unknown key(s) {', '.join(sorted(unknown))}")
    if not isinstance(data.get("bundled"), bool):
        raise ValueError("'bundled' must be true or false")
    values = dict(data)
    for key in ("grid", "input_size"):
        if key in values:
            pair = values[key]
            two_ints = isinstance(pair, list) and len(pair) == 2
            if not (two_ints and all(type(v) is int for v in pair)):
                raise ValueError(f"{key!r} must be two integers, got {pair!r}")
            values[key] = (pair[0], pair[1])
    for key in ("name", "file", "sha256", "variant", "precision", "description", "model_card"):
        if key in values and not isinstance(values[key], str):
            raise ValueError(f"{key!r} must be a string")
    if "bytes" in values and type(values["bytes"]) is not int:
        raise ValueError("'bytes' must be an integer")
    return DefaultManifest(**values)


def default_model_file(directory: Path | None = None) -> tuple[Path, DefaultManifest]:
    """Return the bundled model file and its manifest; raise when none is bundled or it is gone.

    The file's hash is checked by whoever reads it (`check_default_sha256`), so it is read once.
    """
    directory = default_model_dir() if directory is None else directory
    manifest = read_manifest(directory)
    if not manifest.bundled:
        raise CheckpointError(
            f"no default model is bundled with this selftof ({__version__}, {directory}): "
            f"{NAME_ANOTHER}"
        )
    path = directory / manifest.file
    if not path.is_file():
        raise _damaged(f"{path} is not there; the manifest expects sha256 {_short(manifest)}")
    return path, manifest


def check_default_sha256(manifest: DefaultManifest, sha256: str) -> None:
    """Raise unless a file's sha256 is the one the manifest records."""
    if sha256 != manifest.sha256:
        raise _damaged(f"sha256 {sha256[:SHA_SHOWN]}, the manifest expects {_short(manifest)}")


def _short(manifest: DefaultManifest) -> str:
    return manifest.sha256[:SHA_SHOWN]


def write_manifest(directory: Path, manifest: DefaultManifest) -> Path:
    """Write `manifest.json` into `directory` atomically (temporary file, then rename)."""
    return atomic_write_json(directory / MANIFEST_FILE, asdict(manifest))


def _is_manifest(path: Path) -> str | None:
    """Return None for a default-model manifest (of any version), else why it is not one."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return "is not a default-model manifest (not JSON)"
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        return "is not a default-model manifest"
    return None


MANIFEST_OUTPUT = OutputKind(
    "a default-model manifest",
    "selftof export --manifest",
    folder=False,
    recognise=_is_manifest,
    suffix=".json",
)
"""The manifest `selftof export --manifest` writes beside the model, for `selftof.io.outputs`."""
