"""dualdob: line-of-sight stabilisation with dual disturbance observers.

Swept-sine measurements -> models (``dualdob.sysid``) -> disturbance-observer
compensators (``dualdob.tuning``) -> time-domain verification (``dualdob.sim``) ->
firmware headers (``dualdob.firmware``).

The public names other than the errors are imported lazily (PEP 562 module ``__getattr__``,
:mod:`dualdob.lazy`): ``dualdob --help`` and ``--version`` import the package (for
``__version__``) and no command module, so ``import dualdob`` loads only the error types.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .errors import (
    DesignFileError,
    DualdobInputError,
    DualdobWarning,
    ModelFileError,
    PlatformFileError,
    SpecificationError,
    SweepFileError,
    UnstableDesignError,
)
from .lazy import lazy_exports

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from .designfile import load_design, resolve_design
    from .lti import Rational
    from .platform import Design, Platform, load_platform, reference_platform_path

__version__ = "0.1.0"

#: Public name -> submodule that defines it (imported on first use).
_EXPORTS = {
    "Rational": "lti",
    "Platform": "platform",
    "Design": "platform",
    "load_platform": "platform",
    "reference_platform_path": "platform",
    "load_design": "designfile",
    "resolve_design": "designfile",
}

__all__ = [
    "__version__",
    "Rational",
    "Platform",
    "Design",
    "load_platform",
    "reference_platform_path",
    "load_design",
    "resolve_design",
    "DualdobInputError",
    "PlatformFileError",
    "DesignFileError",
    "ModelFileError",
    "SweepFileError",
    "SpecificationError",
    "UnstableDesignError",
    "DualdobWarning",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
