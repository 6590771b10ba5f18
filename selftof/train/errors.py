"""Errors of the training loop."""

from __future__ import annotations

from selftof.errors import SelftofError

__all__ = ["TrainError"]


class TrainError(SelftofError):
    """Training cannot go on (a non-finite loss, an unusable dataset or run directory)."""
