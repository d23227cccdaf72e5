"""Command-line interface of dualdob (``dualdob <command>``)."""

__all__ = ["main"]


def main() -> None:
    """Console entry point (imports click lazily)."""
    from .main import main as _main

    _main()
