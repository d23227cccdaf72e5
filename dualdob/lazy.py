"""Lazy public names of a package (PEP 562 module ``__getattr__``).

A package whose submodules pull in heavy libraries (scipy, numba, h5py) lists its public names
with the submodule that defines each; a name is imported on first use and then bound in the
package, so ``import dualdob.sim`` imports nothing and each name loads only its submodule.

Examples
--------
>>> getattr_, dir_ = lazy_exports("dualdob", {"Rational": "lti"})
>>> getattr_("Rational").__name__
'Rational'
"""

from __future__ import annotations

import importlib
import sys
from typing import Any, Callable, Mapping

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of ``package``, serving ``exports`` (name -> submodule)."""

    def __getattr__(name: str) -> Any:
        sub = exports.get(name)
        if sub is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{sub}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__
