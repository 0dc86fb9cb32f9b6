"""A package's API names imported on first use, so that importing one light module of the package (its
torch-free config) does not load the whole package (torch) through its `__init__`."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_names(package: str, where: dict[str, tuple[str, ...]]) -> Callable[[str], Any]:
    """A module `__getattr__` for `package`: each name of `where[module]` is imported from
    `package.module` when first read (PEP 562), then kept in the package's namespace."""
    home = {name: module for module, names in where.items() for name in names}

    def getattr_(name: str) -> Any:
        if name not in home:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{home[name]}"), name)
        setattr(importlib.import_module(package), name, value)
        return value

    return getattr_
