"""The step table of stepped-sine time series held outside a sweep file (CSV, MAT, UFF).

A stepped-sine record is a sequence of sines, each held until it settles; the FRF estimator
(:mod:`dualdob.sysid.frf`) needs, per step, the frequency and the *analysis window* (the
settled part). A text file carries them as a table with one row per step::

    freq_hz, start, stop        # start, stop: 0-based sample indices, stop exclusive
    0.5,     4000,  24000
    ...

(header optional; ``start_s, stop_s`` in seconds are accepted instead of sample indices when
the header names them so; they are converted with the record's ``fs``). The same checks as
the sweep file's apply: ``0 < freq < fs/2``, ``0 <= start < stop <= n_samples``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dualdob.errors import SweepFileError

from .texttable import read_table

__all__ = ["read_step_table", "check_steps"]


def check_steps(src: str, steps: Any, fs_hz: float, n_samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate ``(freq_hz, start, stop)`` against the record; integer sample indices out.

    Raises
    ------
    SweepFileError
    """
    f, a, b = (np.asarray(x, float).ravel() for x in steps)
    if not (f.size == a.size == b.size) or f.size == 0:
        raise SweepFileError(f"{src}: step table: freq, start and stop must have the same, non-zero length")
    if np.any(np.abs(a - np.round(a)) > 1e-9) or np.any(np.abs(b - np.round(b)) > 1e-9):
        raise SweepFileError(f"{src}: step table: start and stop must be whole sample indices "
                             "(or name the columns start_s, stop_s for seconds)")
    if np.any(f <= 0) or np.any(f >= fs_hz / 2):
        raise SweepFileError(f"{src}: step table: frequencies must lie in (0, fs/2) = (0, {fs_hz / 2:g}) Hz")
    a, b = np.round(a).astype(np.int64), np.round(b).astype(np.int64)
    if np.any(a < 0) or np.any(b > n_samples) or np.any(b <= a):
        raise SweepFileError(f"{src}: step table: windows must satisfy 0 <= start < stop <= {n_samples} "
                             "(the record's length in samples)")
    return f, a, b


def read_step_table(path: str | Path, fs_hz: float, n_samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read and check a step table (module docstring).

    Raises
    ------
    SweepFileError
        Not a 3-column numeric table, or windows outside the record.
    """

    t = read_table(path, min_columns=1)
    if t.data.shape[1] != 3:
        raise SweepFileError.on(None, f"{path}: step table has {t.data.shape[1]} columns; expected 3: freq_hz, start, stop "
                                "({steps} takes the table of the steps, not the time series)")
    d = t.data
    hdr = [h.strip().lower() for h in (t.header or [])]
    if hdr[1:3] == ["start_s", "stop_s"]:
        d = d.copy()
        d[:, 1:] = np.round(d[:, 1:] * fs_hz)
    return check_steps(str(path), (d[:, 0], d[:, 1], d[:, 2]), fs_hz, n_samples)
