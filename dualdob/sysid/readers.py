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
import re
from pathlib import Path

import numpy as np

from dualdob.errors import SweepFileError
from dualdob.sweepfile import EXCITATIONS, EXPERIMENTS, Experiment, FRFData

from .steps import read_step_table
from .texttable import TextTable, read_table

__all__ = ["read_table", "table_column", "read_csv_timeseries", "read_frf_text", "TextTable", "FRF_COLUMN_NAMES"]


def table_column(t: TextTable, col: int | str, option: str) -> np.ndarray:
    """Column ``col`` (0-based index or header name) of ``t``; errors name the field ``option`` (``"input_col"``)."""
    if isinstance(col, str) and not col.lstrip("-").isdigit():
        if t.header is None or col not in t.header:
            raise SweepFileError.on(None, f"{t.source}: {{{option}}} {col!r}: no such column name "
                                    f"(header: {', '.join(t.header) if t.header else 'none'})")
        idx = t.header.index(col)
    else:
        idx = int(col)
    if not (0 <= idx < t.data.shape[1]):
        raise SweepFileError.on(None, f"{t.source}: {{{option}}} {idx} out of range; the file has columns 0-{t.data.shape[1] - 1}")
    return t.data[:, idx].copy()


def read_csv_timeseries(path: str | Path, fs_hz: float | None, input_col: int | str = 0, output_col: int | str = 1,
                        experiment: str = "acceleration", *, excitation: str = "noise",
                        steps: str | Path | None = None, reference_col: int | str | None = None) -> Experiment:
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
    reference_col : int or str, optional
        Closed-loop record: the column of the reference (the excitation added in the loop).

    Raises
    ------
    SweepFileError
    """
    src = str(path)
    if fs_hz is None:
        raise SweepFileError.on(None, f"{src}: missing sampling rate; a text file carries none, pass {{fs_hz}} HZ")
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
        raise SweepFileError.on(None, f"{src}: {{excitation}} stepped-sine needs the step table: pass {{steps}} steps.csv "
                                "(columns freq_hz, start, stop: the settled window of each step, in samples)")
    t = read_table(path, min_columns=2)
    u = table_column(t, input_col, "input_col")
    y = table_column(t, output_col, "output_col")
    if isinstance(input_col, int) and isinstance(output_col, int) and input_col == output_col:
        raise SweepFileError.on(None, f"{src}: {{input_col}} and {{output_col}} are both {input_col}; they must differ")
    ref = None if reference_col is None else table_column(t, reference_col, "reference_col")
    if u.size < 16:
        raise SweepFileError(f"{src}: only {u.size} samples; at least 16 are needed")
    _, iu, _, ou = EXPERIMENTS[experiment]
    kw = {}
    if excitation == "stepped-sine":
        kw = dict(zip(("step_freq", "step_start", "step_stop"), read_step_table(steps, fs, u.size)))
    return Experiment(name=experiment, fs_hz=fs, excitation=excitation, input=u, output=y, input_units=iu,
                      output_units=ou, reference=ref, **kw)


#: FRF table columns and the header names that denote them (lower case, units in brackets dropped).
FRF_COLUMN_NAMES = {
    "freq_hz": ("freq_hz", "freq", "f", "f_hz", "frequency", "frequency_hz", "hz"),
    "re": ("re", "real", "re_h", "h_re", "hre", "real_h"),
    "im": ("im", "imag", "im_h", "h_im", "him", "imag_h"),
    "coherence": ("coherence", "coh", "gamma2", "coh2"),
    "variance": ("variance", "var", "hvar", "var_h"),
}


def _frf_columns_by_name(t: TextTable) -> np.ndarray:
    """The columns of an FRF table with a header, in the order freq_hz, re, im[, coherence[, variance]]."""
    def norm(h: str) -> str:
        return re.sub(r"\s*[\[(].*?[\])]\s*", "", h).strip().lower().replace(" ", "_")

    where: dict[str, int] = {}
    for j, h in enumerate(t.header or []):
        key = next((k for k, names in FRF_COLUMN_NAMES.items() if norm(h) in names), None)
        if key is None:
            raise SweepFileError(f"{t.source}: header column {j} {h!r} is not an FRF column; name the columns "
                                 f"{', '.join(FRF_COLUMN_NAMES)} (or e.g. freq, real, imag, coh, var)")
        if key in where:
            raise SweepFileError(f"{t.source}: header columns {where[key]} and {j} both name {key}; keep one")
        where[key] = j
    missing = [k for k in ("freq_hz", "re", "im") if k not in where]
    if missing:
        raise SweepFileError(f"{t.source}: the header names no {', '.join(missing)} column (header: "
                             f"{', '.join(t.header or [])}); an FRF table needs freq_hz, re and im")
    if "variance" in where and "coherence" not in where:
        return _with_variance_only(t.data, where)
    return t.data[:, [where[k] for k in FRF_COLUMN_NAMES if k in where]]


def _with_variance_only(d: np.ndarray, where: dict[str, int]) -> np.ndarray:
    """Columns freq, re, im, NaN coherence (none given), variance."""
    return np.column_stack([d[:, where["freq_hz"]], d[:, where["re"]], d[:, where["im"]],
                            np.full(d.shape[0], np.nan), d[:, where["variance"]]])


def read_frf_text(path: str | Path) -> FRFData:
    """Read an FRF table: ``freq_hz, re, im[, coherence[, variance]]``.

    With a header line the columns are found by their names (:data:`FRF_COLUMN_NAMES`, case and
    bracketed units ignored: ``Freq [Hz]``, ``Real``, ``Imag``, ``coh``, ``var``), in any order;
    without one, by position.

    Raises
    ------
    SweepFileError
        Fewer than 3 or more than 5 columns; frequencies not positive and strictly increasing;
        coherence outside [0, 1]; negative variance.
    """
    t = read_table(path, min_columns=3)
    src = t.source
    d = t.data
    if d.shape[1] > 5 and t.header is None:
        raise SweepFileError(f"{src}: {d.shape[1]} columns; an FRF table has freq_hz, re, im[, coherence[, variance]]")
    if t.header is not None:
        d = _frf_columns_by_name(t)
    f = d[:, 0]
    if np.any(f <= 0) or np.any(np.diff(f) <= 0):
        bad = int(np.flatnonzero((f <= 0) | np.concatenate([[False], np.diff(f) <= 0]))[0])
        raise SweepFileError(f"{src}: data row {bad + 1}: frequencies (column 0, Hz) must be positive and strictly increasing")
    coh = d[:, 3] if d.shape[1] >= 4 and not np.all(np.isnan(d[:, 3])) else None
    var = d[:, 4] if d.shape[1] >= 5 else None
    if coh is not None and (np.any(coh < 0) or np.any(coh > 1)):
        raise SweepFileError(f"{src}: coherence (column 3) must lie in [0, 1]")
    if var is not None and np.any(var < 0):
        raise SweepFileError(f"{src}: variance (column 4) must be non-negative")
    return FRFData(f, d[:, 1] + 1j * d[:, 2], coh, var)
