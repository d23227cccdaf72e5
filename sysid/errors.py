"""Errors of the identification package."""

from __future__ import annotations

from dualdob.errors import DualdobInputError

__all__ = ["IdentificationError"]


class IdentificationError(DualdobInputError):
    """The data cannot support the requested fit (too few lines, no resonance in band, ...)."""
