"""Helpers the commands share: progress bars."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import click

from selftof.types import ProgressCallback

__all__ = ["progress_bar"]


@contextmanager
def progress_bar(label: str, unit: str = "it") -> Iterator[ProgressCallback]:
    """Yield a `progress(done, total, info="")` callback that draws a bar (or a counter) on stderr.

    Draws nothing when stderr is not a terminal except a final line, so logs stay readable.
    """
    start = time.monotonic()
    state: dict[str, Any] = {"done": 0, "total": None, "last": 0.0, "info": ""}
    tty = sys.stderr.isatty()

    def draw(final: bool = False) -> None:
        done, total = state["done"], state["total"]
        elapsed = max(time.monotonic() - start, 1e-9)
        rate = done / elapsed
        if total:
            frac = min(done / total, 1.0)
            bar = "#" * int(frac * 30)
            eta = (total - done) / rate if rate > 0 else float("inf")
            eta_txt = f"ETA {eta:4.0f}s" if eta != float("inf") else "ETA   ?"
            text = f"{label} [{bar:<30}] {done}/{total} {rate:6.1f} {unit}/s {eta_txt}"
        else:
            text = f"{label} {done} {unit} {rate:6.1f} {unit}/s"
        if state["info"]:
            text += f" {state['info']}"
        if tty:
            click.echo("\r" + text, nl=final, err=True)
        elif final:
            click.echo(text, err=True)

    def callback(done: int, total: int | None, info: str = "") -> None:
        state["done"], state["total"], state["info"] = done, total, info
        now = time.monotonic()
        if now - float(state["last"] or 0.0) > 0.1:
            state["last"] = now
            draw()

    try:
        yield callback
    except BaseException:
        # Leave the terminal on a fresh line so the error message reads as one line.
        if tty and state["done"]:
            click.echo("", err=True)
        raise
    draw(final=True)
