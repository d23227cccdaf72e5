"""Exception and warning types of dualdob.

Every error a user can cause with bad input subclasses :class:`DualdobInputError`
(itself a :class:`ValueError`). The command line turns these into one line on
stderr and exit status 2; anything else is an internal error (exit status 1).
"""

from __future__ import annotations

__all__ = [
    "DualdobInputError",
    "PlatformFileError",
    "DesignFileError",
    "ModelFileError",
    "SweepFileError",
    "SpecificationError",
    "UnstableDesignError",
    "DualdobWarning",
]


class DualdobInputError(ValueError):
    """Bad input from the user: a file, an option or a specification.

    The message names the item, what was given, what was expected, and a way out.
    """


class PlatformFileError(DualdobInputError):
    """A platform description file is missing, malformed or physically invalid."""


class DesignFileError(DualdobInputError):
    """A ``design.json`` file (schema ``dualdob.design``) is missing or malformed."""


class ModelFileError(DualdobInputError):
    """A ``model.json`` file (schema ``dualdob.model``) is missing or malformed."""


class SweepFileError(DualdobInputError):
    """A sweep measurement file (HDF5 ``dualdob.sweep``, CSV or FRF text) is unusable."""


class SpecificationError(DualdobInputError):
    """An option or a specification cannot be met or makes no sense (band, rates, limits)."""


class UnstableDesignError(DualdobInputError):
    """A design gives an unstable closed loop, so it cannot be simulated or exported."""


class DualdobWarning(UserWarning):
    """Something the user should know about a result that is still returned."""
