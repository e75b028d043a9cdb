"""Lazy package attributes: a package lists its API in ``__all__`` and imports the module
that holds a name when the name is first used (as scikit-image's ``lazy_loader``), so that
``import probescan.camera`` does not load OpenCV, nor ``import probescan`` anything heavy.

A name must not be also the name of a module of its package: importing that module would
set the package's attribute to the module (``tests/test_api.py`` checks this).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def attach(
    package: str,
    names: Mapping[str, Sequence[str]],
    submodules: Sequence[str] = (),
) -> tuple[Callable[[str], Any], Callable[[], list[str]], list[str]]:
    """``__getattr__``, ``__dir__`` and ``__all__`` of a package.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    names : mapping of str to sequence of str
        For each module of the package (its name relative to the package), the public
        names it holds.
    submodules : sequence of str
        Sub-packages or modules that are themselves part of the API, imported on use.

    Returns
    -------
    tuple
        ``(__getattr__, __dir__, __all__)``, to assign at the package's top level.
    """
    where = {name: module for module, attrs in names.items() for name in attrs}
    lazy = set(where) | set(submodules)

    def __getattr__(name: str) -> Any:
        if name in submodules:
            value = importlib.import_module(f"{package}.{name}")
        elif name in where:
            value = getattr(importlib.import_module(f"{package}.{where[name]}"), name)
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        setattr(sys.modules[package], name, value)  # found at once from now on
        return value

    def __dir__() -> list[str]:
        return sorted(lazy | set(vars(sys.modules[package])))

    return __getattr__, __dir__, sorted(lazy)
