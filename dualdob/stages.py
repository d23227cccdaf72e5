"""Timed stages on the ``dualdob`` loggers: what a command is doing, and for how long.

``dualdob -v CMD`` shows these INFO lines on stderr (one when a stage starts, one with its wall
time when it ends); ``-vv`` adds dualdob's own DEBUG lines. Only the ``dualdob`` logger tree is
raised, so third-party debug output (h5py, matplotlib's font manager) stays off.

Examples
--------
>>> import logging
>>> log = logging.getLogger("dualdob.example")
>>> with stage(log, "identify Ga") as st:
...     st.note = "10 lines"
>>> st.seconds >= 0.0
True
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

__all__ = ["Stage", "stage"]


@dataclass
class Stage:
    """A running or finished stage: its name, an optional note for the end line, its wall time [s]."""

    what: str
    note: str = ""
    seconds: float = 0.0


@contextmanager
def stage(log: logging.Logger, what: str) -> Iterator[Stage]:
    """Log ``what ...`` at INFO, run the body, then ``what: done in T s (note)``.

    Parameters
    ----------
    log : logging.Logger
        A logger under ``dualdob`` (e.g. ``logging.getLogger("dualdob.tune")``).
    what : str
        The stage, e.g. ``"search (screening, multi-start SLSQP, cone programs)"``.

    Yields
    ------
    Stage
        Set ``.note`` inside the body to add a result to the end line; ``.seconds`` is filled on exit.
    """
    st = Stage(what)
    log.info("%s ...", what)
    t0 = time.perf_counter()
    try:
        yield st
    finally:
        st.seconds = time.perf_counter() - t0
        log.info("%s: done in %.2f s%s", what, st.seconds, f" ({st.note})" if st.note else "")
