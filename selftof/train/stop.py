"""Stopping a run cleanly: a signal asks for a checkpoint and a stop after the current step."""

from __future__ import annotations

import contextlib
import logging
import signal
from types import FrameType
from typing import Any

__all__ = ["StopFlag"]

log = logging.getLogger("selftof.train")


class StopFlag:
    """Turn SIGINT/SIGTERM into a request to save and stop after the current step."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:  # a second signal: stop at once
            raise KeyboardInterrupt
        self.requested = True
        log.warning("signal %d: saving a checkpoint and stopping after this step", signum)

    def __enter__(self) -> StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            # Outside the main thread signals cannot be caught: leave them alone.
            with contextlib.suppress(ValueError):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
