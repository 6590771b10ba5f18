"""Errors of the log readers and message decoders."""

from __future__ import annotations

from selftof.errors import InputError

__all__ = ["DecodeError", "LogError"]


class LogError(InputError):
    """Raise for a log that cannot be opened or read: missing, of an unknown kind, or corrupt."""


class DecodeError(InputError):
    """Raise for one message that cannot be decoded or converted (a corrupt JPEG, a bad size)."""
