"""Command-line interface of dualdob (``dualdob <command>``)."""

from .main import main

__all__ = ["main"]
