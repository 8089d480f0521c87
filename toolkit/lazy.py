"""Lazy public names of a package: ``__getattr__`` and ``__dir__`` from one table.

A package that re-exports names of its modules without importing them up front (so
that ``import toolkit`` or ``import toolkit.sim.kernels`` loads neither Pinocchio nor
the whole loop) states them in a table ``{name: module}`` and takes its module-level
hooks from :func:`lazy_exports`::

    _EXPORTS = {"simulate": "toolkit.sim.loop"}
    __all__ = sorted(_EXPORTS)
    __getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str, exports: Mapping[str, str], namespace: Mapping[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package`` for its lazy names (PEP 562).

    Args:
        package: The package's dotted name (its ``__name__``), for the error message.
        exports: Each lazy name and the module that defines it.
        namespace: The package's ``globals()``, listed by ``__dir__`` beside the names.

    Returns:
        ``(__getattr__, __dir__)``: the first imports the defining module on first use
        and returns the name from it; an unknown name is an ``AttributeError``.
    """

    def getattr_(name: str) -> Any:
        if name in exports:
            return getattr(importlib.import_module(exports[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def dir_() -> list[str]:
        return sorted([*namespace, *exports])

    return getattr_, dir_
