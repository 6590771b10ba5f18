"""Errors of the viewer."""

from __future__ import annotations

from selftof.errors import UsageError

__all__ = ["NoDisplayError"]


class NoDisplayError(UsageError):
    """Raise when a native viewer window is asked for where there is no display."""
