"""Errors of the identification package."""

from __future__ import annotations

import warnings

from dualdob.errors import DualdobInputError, DualdobWarning

__all__ = ["IdentificationError"]


class IdentificationError(DualdobInputError):
    """The data cannot support the requested fit (too few lines, no resonance in band, ...)."""


def warn_user(message: str) -> None:
    """Tell the user something about a fit that is still returned (a :class:`DualdobWarning`).

    ``identify`` collects them into ``Identification.warnings`` and model.json's diagnostics
    (:func:`dualdob.errors.collect_warnings`); the command line prints them.
    """
    warnings.warn(message, DualdobWarning, stacklevel=2)
