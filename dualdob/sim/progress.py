"""A progress bar on stderr, only for an interactive terminal and runs longer than a second."""

from __future__ import annotations

import contextlib
import sys
import time
from typing import Any, Callable, Iterator

import click

__all__ = ["progress_reporter"]


@contextlib.contextmanager
def progress_reporter(total: int, label: str, *, quiet: bool = False, min_s: float = 1.0
                      ) -> Iterator[Callable[[int], Any]]:
    """Yield ``advance(n)``; a ``click.progressbar`` on stderr appears once the run has lasted
    ``min_s`` seconds, and never when ``quiet`` or when stderr is not a terminal."""
    if quiet or not sys.stderr.isatty() or total <= 0:
        yield lambda n: None
        return
    t0 = time.monotonic()
    state: dict[str, Any] = {"bar": None, "pending": 0}
    try:
        def advance(n: int) -> None:
            if state["bar"] is None:
                state["pending"] += n
                if time.monotonic() - t0 < min_s:
                    return
                state["bar"] = click.progressbar(length=total, label=label, file=sys.stderr).__enter__()
                n, state["pending"] = state["pending"], 0
            state["bar"].update(n)
        yield advance
    finally:
        if state["bar"] is not None:
            state["bar"].__exit__(None, None, None)
