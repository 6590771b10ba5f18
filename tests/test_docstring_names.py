"""Package docstrings name modules and classes that exist (`module.Name` in backticks)."""

from __future__ import annotations

import importlib
import pkgutil
import re

import selftof

_REFERENCE = re.compile(r"`([a-z_]+)\.([A-Za-z_]+)`")


def test_every_module_dot_name_in_a_package_docstring_exists() -> None:
    missing = []
    for info in pkgutil.iter_modules(selftof.__path__):
        if not info.ispkg:
            continue
        package = importlib.import_module(f"selftof.{info.name}")
        for module, name in _REFERENCE.findall(package.__doc__ or ""):
            qualified = f"selftof.{info.name}.{module}"
            try:
                found = hasattr(importlib.import_module(qualified), name)
            except ModuleNotFoundError:
                continue  # not a submodule: some other dotted word
            if not found:
                missing.append(f"{qualified}.{name}")
    assert not missing
