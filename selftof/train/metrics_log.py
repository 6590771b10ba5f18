"""Where training reports what it does: a JSONL metrics file, and TensorBoard when installed."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from types import TracebackType
from typing import Any

__all__ = ["MetricsLog"]


class MetricsLog:
    """Append one JSON object per record to `run_dir/metrics.jsonl` (and TensorBoard events).

    Only the main process should open one. Records carry `kind` ("step", "epoch", "val"), `step`,
    `epoch`, the wall time and the values.
    """

    def __init__(self, run_dir: Path, tensorboard: bool = True) -> None:
        self.path = run_dir / "metrics.jsonl"
        self._file = self.path.open("a", buffering=1)
        self._tb: Any = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard is optional
                self._tb = None
            else:
                self._tb = SummaryWriter(log_dir=str(run_dir / "tensorboard"))

    @property
    def tensorboard(self) -> bool:
        """Return True when TensorBoard event files are being written."""
        return self._tb is not None

    def write(self, kind: str, step: int, epoch: int, values: dict[str, float]) -> None:
        """Record `values` at `step`."""
        clean = {k: (float(v) if math.isfinite(float(v)) else None) for k, v in values.items()}
        record = {"kind": kind, "step": step, "epoch": epoch, "time": time.time(), **clean}
        self._file.write(json.dumps(record) + "\n")
        if self._tb is not None:
            for key, value in values.items():
                if math.isfinite(float(value)):
                    self._tb.add_scalar(f"{kind}/{key}", float(value), step)

    def close(self) -> None:
        """Flush and close the files."""
        self._file.close()
        if self._tb is not None:
            self._tb.close()

    def __enter__(self) -> MetricsLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
