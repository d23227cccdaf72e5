"""dualdob: line-of-sight stabilisation with dual disturbance observers.

Swept-sine measurements -> models (``dualdob.sysid``) -> disturbance-observer
compensators (``dualdob.tuning``) -> time-domain verification (``dualdob.sim``) ->
firmware headers (``dualdob.firmware``).
"""

__version__ = "0.1.0"

from .designfile import load_design, resolve_design  # noqa: E402
from .errors import (  # noqa: E402
    DesignFileError,
    DualdobInputError,
    DualdobWarning,
    ModelFileError,
    PlatformFileError,
    SpecificationError,
    SweepFileError,
    UnstableDesignError,
)
from .lti import Rational  # noqa: E402
from .platform import Design, Platform, load_platform, reference_platform_path  # noqa: E402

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
