"""Test helper: a tiny bundled default model in a folder of its own, as the package lays it out."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from unit.inference.enhancelogs import tiny_checkpoint

from selftof.models.bundled import DEFAULT_MODEL_ENV, MANIFEST_FILE, PACKAGE_DEFAULT_DIR

MODEL_NAME = "tiny-star"


def bundle_tiny_default(directory: Path, variant: str = "selftof-star", size: int = 64) -> Path:
    """Export an untrained DepthNet (fp16) into `directory` with its manifest; return the file."""
    from selftof.models.export import export_depth_model

    directory.mkdir(parents=True, exist_ok=True)
    source = tiny_checkpoint(directory.parent / f"{directory.name}-run" / "model.pt", variant, size)
    out = directory / f"{MODEL_NAME}.pt"
    export_depth_model(source, out, "fp16", bundle=True, description="a tiny test model")
    return out


def unbundled_dir(directory: Path) -> Path:
    """Write a folder whose manifest says no model is bundled (the checkout's own state)."""
    directory.mkdir(parents=True, exist_ok=True)
    state = json.loads((PACKAGE_DEFAULT_DIR / MANIFEST_FILE).read_text())
    state.update(bundled=False, file="", sha256="", bytes=0)
    (directory / MANIFEST_FILE).write_text(json.dumps(state))
    return directory


def use_default_dir(monkeypatch: pytest.MonkeyPatch, directory: Path) -> None:
    """Point the name `default` at `directory` for one test."""
    monkeypatch.setenv(DEFAULT_MODEL_ENV, str(directory))
