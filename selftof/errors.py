"""The one error hierarchy of selftof.

Every error the library raises for bad input, bad configuration or a failed operation is a
`SelftofError`. The CLI turns it into a one-line message and the exit code it carries: 2 for a
usage problem (wrong or ambiguous options), 1 for a failure (unreadable log, corrupt checkpoint).
Subpackages define their own subclasses in their own `errors.py`.
"""

from __future__ import annotations

__all__ = [
    "CheckpointError",
    "DatasetError",
    "InputError",
    "SelftofError",
    "UsageError",
]


class SelftofError(Exception):
    """Base class of every error selftof raises on purpose."""

    exit_code: int = 1


class UsageError(SelftofError):
    """Raise for options that are wrong, missing or ambiguous (exit code 2)."""

    exit_code = 2


class InputError(SelftofError):
    """Raise for input data that cannot be used: a corrupt log, a missing topic, a bad image."""


class DatasetError(SelftofError):
    """Raise for a dataset directory that is missing, incomplete or of another format version."""


class CheckpointError(SelftofError):
    """Raise for a checkpoint that is missing, corrupt or from an incompatible version."""
