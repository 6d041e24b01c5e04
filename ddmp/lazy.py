"""Names of a package imported on first use (PEP 562), so that importing the package loads nothing heavy."""
from __future__ import annotations

import importlib


def exports(package: str, names: dict, namespace: dict):
    """A module ``__getattr__`` for ``package``: ``names`` maps a name to the submodule (relative to
    ``package``) that defines it; the first use imports it and keeps it in ``namespace``."""
    def __getattr__(name):
        if name in names:
            value = getattr(importlib.import_module(f".{names[name]}", package), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module '{package}' has no attribute '{name}'")
    return __getattr__
