"""Errors of the geometry layer."""

from __future__ import annotations

from selftof.errors import UsageError

__all__ = ["ShapeError"]


class ShapeError(UsageError):
    """Raise for tensors whose shapes the geometry (or a model built on it) cannot use."""
