"""Config plumbing: dataclasses to and from plain dicts, and `key.sub=value` overrides.

Every component keeps its config dataclass beside it (`selftof.models.config.ModelConfig`, ...);
this module only knows how to serialise any of them (JSON-safe dicts saved beside every checkpoint)
and how to apply command-line overrides to them, strictly: an unknown key or a value of the wrong
type is an error, never silently ignored. It also reads the one image-size grammar every command
takes (`parse_size`: N or WxH, width first) and refuses a size whose memory cannot fit
(`check_frame_memory`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import types
import typing
from typing import Any, TypeVar, Union, get_args, get_origin, get_type_hints

from selftof.errors import UsageError

__all__ = [
    "apply_overrides",
    "available_memory_bytes",
    "check_frame_memory",
    "from_dict",
    "parse_size",
    "to_dict",
]

T = TypeVar("T")


def to_dict(cfg: Any) -> dict[str, Any]:
    """Return a JSON-safe nested dict of a config dataclass (tuples become lists)."""
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise TypeError(f"expected a dataclass instance, got {type(cfg).__name__}")
    out: dict[str, Any] = json.loads(json.dumps(dataclasses.asdict(cfg)))
    return out


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """Turn a JSON value (or a command-line string) into the type `hint` names."""
    origin = get_origin(hint)
    if hint is Any:
        return value
    if origin is Union or origin is types.UnionType:
        options = get_args(hint)
        if value is None and type(None) in options:
            return None
        if isinstance(value, str) and value.lower() in ("none", "null") and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _coerce(value, option, where)
            except UsageError as err:
                errors.append(str(err))
        raise UsageError(errors[0] if errors else f"{where}: cannot use {value!r}")
    if origin is typing.Literal:
        choices = get_args(hint)
        if value in choices:
            return value
        raise UsageError(f"{where}: {value!r} is not one of {', '.join(map(repr, choices))}")
    if origin in (tuple, list):
        items = value
        if isinstance(value, str):
            items = [v for v in value.split(",") if v != ""] if value else []
        if not isinstance(items, list | tuple):
            raise UsageError(f"{where}: expected a list, got {value!r}")
        args = get_args(hint)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], where) for v in items)
        if origin is tuple and args:
            if len(args) != len(items):
                raise UsageError(f"{where}: expected {len(args)} values, got {len(items)}")
            return tuple(_coerce(v, a, where) for v, a in zip(items, args, strict=True))
        inner = args[0] if args else Any
        return [_coerce(v, inner, where) for v in items]
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise UsageError(f"{where}: expected a mapping, got {value!r}")
        return from_dict(hint, value, where)
    if hint is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("1", "true", "yes", "on"):
            return True
        if isinstance(value, str) and value.lower() in ("0", "false", "no", "off"):
            return False
        raise UsageError(f"{where}: expected true or false, got {value!r}")
    if hint is int:
        if isinstance(value, bool):
            raise UsageError(f"{where}: expected an integer, got {value!r}")
        if isinstance(value, int):
            return value
        try:
            return int(str(value))
        except ValueError:
            raise UsageError(f"{where}: expected an integer, got {value!r}") from None
    if hint is float:
        if isinstance(value, bool):
            raise UsageError(f"{where}: expected a number, got {value!r}")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise UsageError(f"{where}: expected a number, got {value!r}") from None
    if hint is str:
        if not isinstance(value, str):
            raise UsageError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: dict[str, Any], where: str = "config") -> T:
    """Build the dataclass `cls` from a nested dict; unknown keys and bad types are errors."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = set(data) - names
    if unknown:
        raise UsageError(
            f"{where}: unknown key(s) {', '.join(sorted(unknown))}; "
            f"known: {', '.join(sorted(names))}"
        )
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}") for k, v in data.items()}
    return cls(**kwargs)


def apply_overrides(cfg: T, overrides: list[str] | tuple[str, ...]) -> T:
    """Return a copy of `cfg` with `section.key=value` overrides applied (strictly typed)."""
    data = to_dict(cfg)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise UsageError(f"override {item!r} is not of the form key=value")
        node: Any = data
        parts = key.strip().split(".")
        for part in parts[:-1]:
            if not isinstance(node, dict) or part not in node or not isinstance(node[part], dict):
                raise UsageError(f"unknown config section {part!r} in override {item!r}")
            node = node[part]
        leaf = parts[-1]
        if not isinstance(node, dict) or leaf not in node:
            known = ", ".join(sorted(node)) if isinstance(node, dict) else ""
            raise UsageError(f"unknown config key {key!r}; known here: {known}")
        node[leaf] = raw
    return from_dict(type(cfg), data)


_SIZE = re.compile(r"\s*(\d+)\s*(?:[xX]\s*(\d+)\s*)?")


def parse_size(text: str, option: str = "--size") -> tuple[int, int]:
    """Return (width, height) of an image size: `N` (square) or `WxH`, width first, as image
    tools write it; raise UsageError naming `option` for anything else."""
    match = _SIZE.fullmatch(text)
    if match is None:
        raise UsageError(f"{option} takes N or WxH in pixels (width first), got {text!r}")
    width = int(match.group(1))
    height = int(match.group(2)) if match.group(2) is not None else width
    if width < 1 or height < 1:
        raise UsageError(f"{option} must be at least 1x1 pixels, got {text!r}")
    return width, height


def available_memory_bytes() -> int | None:
    """Return the memory the system can give without swapping (Linux MemAvailable), or the
    physical memory where that is not known, or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return None


def check_frame_memory(
    width: int, height: int, bytes_per_pixel: float, option: str, copies: int = 1
) -> None:
    """Raise UsageError when `copies` frames of width x height at `bytes_per_pixel` (what a
    command holds per pixel while it works on a frame) need more memory than is available."""
    needed = float(width) * float(height) * bytes_per_pixel * max(copies, 1)
    available = available_memory_bytes()
    if available is not None and needed > available:
        raise UsageError(
            f"{option} {width}x{height} needs about {needed / 1e9:.3g} GB of memory "
            f"({bytes_per_pixel:g} bytes a pixel{f' x {copies} frames' if copies > 1 else ''}); "
            f"this machine has {available / 1e9:.3g} GB available: choose a smaller size"
        )
