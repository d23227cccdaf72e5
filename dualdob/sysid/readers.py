"""Readers for CSV/ASCII time series and FRF text files (the HDF5 sweep file is
:func:`dualdob.sweepfile.read_sweep`).

Text format (both readers): the delimited numeric table of :mod:`dualdob.sysid.texttable`.
Every error names the file and, where it applies, the line and column, and raises
:class:`SweepFileError`.

FRF text: columns ``freq_hz, re, im`` and optionally ``coherence`` and ``variance``
(of the complex value, ``E|H - E H|^2``), in this order.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dualdob.errors import SweepFileError
from dualdob.sweepfile import EXCITATIONS, EXPERIMENTS, Experiment, FRFData

from .steps import read_step_table
from .texttable import TextTable, read_table

__all__ = ["read_table", "read_csv_timeseries", "read_frf_text", "TextTable"]


def _column(t: TextTable, col: int | str, option: str) -> np.ndarray:
    if isinstance(col, str) and not col.lstrip("-").isdigit():
        if t.header is None or col not in t.header:
            raise SweepFileError(f"{t.source}: {option} {col!r}: no such column name "
                                 f"(header: {', '.join(t.header) if t.header else 'none'})")
        idx = t.header.index(col)
    else:
        idx = int(col)
    if not (0 <= idx < t.data.shape[1]):
        raise SweepFileError(f"{t.source}: {option} {idx} out of range; the file has columns 0-{t.data.shape[1] - 1}")
    return t.data[:, idx].copy()


def read_csv_timeseries(path: str | Path, fs_hz: float | None, input_col: int | str = 0, output_col: int | str = 1,
                        experiment: str = "acceleration", *, excitation: str = "noise",
                        steps: str | Path | None = None) -> Experiment:
    """Read input/output time series from a CSV/ASCII table.

    Parameters
    ----------
    path : path
    fs_hz : float
        Sampling rate [Hz] (text files carry none; required).
    input_col, output_col : int or str
        Column index (0-based) or header name.
    experiment : {"acceleration", "velocity"}
    excitation : {"chirp", "multisine", "noise", "stepped-sine"}
        How the input was generated.
    steps : path, optional
        Stepped sine: the step table (:func:`dualdob.sysid.steps.read_step_table`), required.

    Raises
    ------
    SweepFileError
    """
    src = str(path)
    if fs_hz is None:
        raise SweepFileError(f"{src}: missing sampling rate; a text file carries none, pass --fs HZ")
    try:
        fs = float(fs_hz)
    except (TypeError, ValueError):
        raise SweepFileError(f"{src}: sampling rate {fs_hz!r} is not a number (Hz)") from None
    if not math.isfinite(fs) or fs <= 0:
        raise SweepFileError(f"{src}: sampling rate must be a positive number of Hz, got {fs_hz!r}")
    if experiment not in EXPERIMENTS:
        raise SweepFileError(f"{src}: experiment {experiment!r} unknown; expected one of {', '.join(EXPERIMENTS)}")
    if excitation not in EXCITATIONS:
        raise SweepFileError(f"{src}: excitation {excitation!r} unknown; use {', '.join(EXCITATIONS)}")
    if excitation == "stepped-sine" and steps is None:
        raise SweepFileError(f"{src}: --excitation stepped-sine needs the step table: pass --steps steps.csv "
                             "(columns freq_hz, start, stop: the settled window of each step, in samples)")
    t = read_table(path, min_columns=2)
    u = _column(t, input_col, "--input-col")
    y = _column(t, output_col, "--output-col")
    if isinstance(input_col, int) and isinstance(output_col, int) and input_col == output_col:
        raise SweepFileError(f"{src}: --input-col and --output-col are both {input_col}; they must differ")
    if u.size < 16:
        raise SweepFileError(f"{src}: only {u.size} samples; at least 16 are needed")
    _, iu, _, ou = EXPERIMENTS[experiment]
    kw = {}
    if excitation == "stepped-sine":
        kw = dict(zip(("step_freq", "step_start", "step_stop"), read_step_table(steps, fs, u.size)))
    return Experiment(name=experiment, fs_hz=fs, excitation=excitation, input=u, output=y, input_units=iu,
                      output_units=ou, **kw)


def read_frf_text(path: str | Path) -> FRFData:
    """Read an FRF table: ``freq_hz, re, im[, coherence[, variance]]``.

    Raises
    ------
    SweepFileError
        Fewer than 3 or more than 5 columns; frequencies not positive and strictly increasing;
        coherence outside [0, 1]; negative variance.
    """
    t = read_table(path, min_columns=3)
    src = t.source
    d = t.data
    if d.shape[1] > 5:
        raise SweepFileError(f"{src}: {d.shape[1]} columns; an FRF table has freq_hz, re, im[, coherence[, variance]]")
    f = d[:, 0]
    if np.any(f <= 0) or np.any(np.diff(f) <= 0):
        bad = int(np.flatnonzero((f <= 0) | np.concatenate([[False], np.diff(f) <= 0]))[0])
        raise SweepFileError(f"{src}: data row {bad + 1}: frequencies (column 0, Hz) must be positive and strictly increasing")
    coh = d[:, 3] if d.shape[1] >= 4 else None
    var = d[:, 4] if d.shape[1] >= 5 else None
    if coh is not None and (np.any(coh < 0) or np.any(coh > 1)):
        raise SweepFileError(f"{src}: coherence (column 3) must lie in [0, 1]")
    if var is not None and np.any(var < 0):
        raise SweepFileError(f"{src}: variance (column 4) must be non-negative")
    return FRFData(f, d[:, 1] + 1j * d[:, 2], coh, var)
