"""Every input ``dualdob identify`` takes, told apart by :func:`dualdob.sniff.sniff` and read into a
:class:`~dualdob.sweepfile.SweepFile`.

==================  ==========================================================================
what the file is    reader
==================  ==========================================================================
dualdob sweep HDF5  :func:`dualdob.sweepfile.read_sweep` (both experiments, step windows, fs)
UFF 58              :func:`dualdob.sysid.uff.uff_experiment` (FRF or time records)
MAT v5 / v7.3       :func:`dualdob.sysid.matfile.mat_experiment` (variables named by ``--var``)
text table          ``--frf``: :func:`~dualdob.sysid.readers.read_frf_text`; otherwise time
                    series, :func:`~dualdob.sysid.readers.read_csv_timeseries` (``--fs``,
                    ``--steps`` for stepped sine)
==================  ==========================================================================

Anything else (a dualdob model or design, an image, an HDF5 of another schema, an empty table)
is refused before reading, naming what it is and which command takes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from dualdob.errors import DualdobInputError, SpecificationError, SweepFileError, Worded
from dualdob.sniff import expect, sniff
from dualdob.sweepfile import EXPERIMENTS, Experiment, SweepFile, read_sweep

from .matfile import DEFAULT_VARS, describe_mat, mat_experiment, read_mat_variables
from .mimo import MimoRecord
from .readers import read_csv_timeseries, read_frf_text, table_column
from .texttable import read_table
from .uff import describe_uff, uff_experiment

if TYPE_CHECKING:
    from .mimo import MimoRecord

__all__ = ["InputOptions", "Source", "read_input", "read_mimo_record", "describe_input", "IDENTIFY_KINDS"]

IDENTIFY_KINDS = {"sweep", "table", "uff", "mat5", "mat73"}


@dataclass(frozen=True)
class InputOptions:
    """How to read a file that does not say everything itself (command-line options)."""

    experiment: str = "acceleration"
    is_frf: bool = False
    fs_hz: float | None = None
    input_col: int | str = 0
    output_col: int | str = 1
    excitation: str = "noise"
    steps: str | None = None
    record: str | None = None
    rsp: str | None = None
    ref: str | None = None
    var: dict[str, str] = field(default_factory=dict)
    averages: int | None = None
    reference_col: int | str | None = None


@dataclass(frozen=True)
class Source:
    """A file read: the sweep, its kind, what was read (for ``diagnostics``), and whether its hold is known."""

    sweep: SweepFile
    kind: str
    info: dict[str, Any]
    hold_known: bool


def _refuse_options_of_other_formats(path: str, kind: str, opt: InputOptions) -> None:
    """An option of one format given with a file of another is refused: silently ignoring it would
    fit something other than what the user asked for."""

    given = {"record": opt.record, "rsp": opt.rsp, "ref": opt.ref, "averages": opt.averages}
    if kind != "uff":
        bad = [k for k, v in given.items() if v is not None]
        if bad:
            named = ", ".join(f"{{{k}}}" for k in bad)
            raise SpecificationError.on(None, f"{named}: UFF options, but {path} is not a UFF file; drop them")

    if kind not in ("mat5", "mat73") and opt.var and dict(opt.var) != DEFAULT_VARS:
        raise SpecificationError.on("var", f"a MATLAB option, but {path} is not a .mat file; drop it")
    if opt.reference_col is not None and (kind != "table" or opt.is_frf):
        raise SpecificationError.on("reference_col", f"a column of a text time series, but {path} is not one; a sweep "
                                    "file carries its reference as the dataset 'reference' of the experiment's group")


def read_input(path: str, opt: InputOptions) -> Source:
    """Sniff ``path`` and read it with the reader of its kind (module docstring).

    Raises
    ------
    DualdobInputError
        A file of a kind identify does not take (one line naming it), or a reader's error.
    """

    if Path(path).suffix.lower() in (".h5", ".hdf5", ".hdf") and sniff(path).kind not in ("sweep", "hdf5", "missing",
                                                                                           "directory"):
        raise SweepFileError(f"{path}: not an HDF5 file despite its suffix (no HDF5 signature: truncated, or another "
                             "format renamed); pass the sweep file that `dualdob simulate sweep` or the rig wrote")
    k = expect(path, IDENTIFY_KINDS, "identify").kind
    _refuse_options_of_other_formats(path, k, opt)
    _, iu, _, ou = EXPERIMENTS[opt.experiment]
    if k == "sweep":
        return Source(read_sweep(path), k, {"format": "dualdob sweep (HDF5)"}, True)
    if k == "uff":
        e, info = uff_experiment(path, opt.experiment, record=opt.record, rsp=opt.rsp, ref=opt.ref,
                                 excitation=opt.excitation, steps=opt.steps, averages=opt.averages)
        if e.fs_hz is None and opt.fs_hz is not None:
            e = replace(e, fs_hz=opt.fs_hz)     # the rate an FRF was measured at (--sampling zoh)
        return Source(SweepFile({opt.experiment: e}, source=path), k, info, False)
    if k in ("mat5", "mat73"):
        e, info = mat_experiment(path, opt.experiment, var=opt.var, fs_hz=opt.fs_hz, excitation=opt.excitation,
                                 steps=opt.steps)
        return Source(SweepFile({opt.experiment: e}, source=path), k, {**info, "mat_version": k}, False)

    if opt.is_frf:
        frf = read_frf_text(path)
        e = Experiment(opt.experiment, opt.fs_hz, "", frf=frf, input_units=iu, output_units=ou)
        return Source(SweepFile({opt.experiment: e}, source=path), k, {"format": "FRF table"}, False)
    e = read_csv_timeseries(path, opt.fs_hz, opt.input_col, opt.output_col, opt.experiment,
                            excitation=opt.excitation, steps=opt.steps, reference_col=opt.reference_col)
    return Source(SweepFile({opt.experiment: e}, source=path), k,
                  {"format": "text time series", "fs_hz": Worded(f"{opt.fs_hz:g} Hz, given with {{identify.fs_hz}} (a text file "
                                                                "carries no sample rate)"),
                   **({"steps": opt.steps} if opt.steps else {})}, False)


def read_mimo_record(path: str, opt: InputOptions, input_cols: Sequence[int | str],
                     output_cols: Sequence[int | str]) -> MimoRecord:
    """One experiment of a MIMO system: the input and output channels of a text table (columns by
    index or header name) or of a MAT-file (``--var input=U --var output=Y``: matrices with one
    column per channel).

    Raises
    ------
    DualdobInputError
        Another kind of file, a missing column or variable, no sample rate.
    """
    k = expect(path, {"table", "mat5", "mat73"}, "identify {mimo}").kind
    if k == "table":
        if opt.fs_hz is None:
            raise SpecificationError.on(None, f"{path}: {{mimo}} with a text table needs {{fs_hz}} (a text file carries no sample rate)")
        t = read_table(path, min_columns=2)
        u = np.column_stack([table_column(t, c, "input_col") for c in input_cols])
        y = np.column_stack([table_column(t, c, "output_col") for c in output_cols])
        return MimoRecord(float(opt.fs_hz), u, y, path)
    v = read_mat_variables(path)
    names = {**DEFAULT_VARS, **dict(opt.var)}

    def matrix(key: str) -> np.ndarray:
        if names[key] not in v:
            raise SpecificationError.on(None, f"{path}: no variable {names[key]!r} ({key}); the file holds {', '.join(v)}; "
                                               f"name it with {{var}} {key}=NAME (a matrix, one column per channel)")
        a = np.real_if_close(np.asarray(v[names[key]], float))
        a = np.atleast_2d(a)
        return a if a.shape[0] >= a.shape[1] else a.T       # channels are fewer than samples
    fs = opt.fs_hz
    if names["fs"] in v:
        fs = float(np.asarray(v[names["fs"]]).ravel()[0])
    if fs is None:
        raise SpecificationError.on(None, f"{path}: no sampling-rate variable {names['fs']!r}; name it with {{var}} fs=NAME or "
                                       "pass {fs_hz}")
    return MimoRecord(float(fs), matrix("input"), matrix("output"), path)


def describe_input(path: str) -> list[str]:
    """Lines saying what ``path`` holds (``dualdob identify --list``)."""

    k = sniff(path)
    if k.kind == "uff":
        return describe_uff(path)
    if k.kind in ("mat5", "mat73"):
        return describe_mat(path)
    if k.kind == "sweep":
        sw = read_sweep(path)
        lines = [f"{path}: dualdob sweep file (HDF5), {len(sw.experiments)} experiment(s)"]
        for n, e in sw.experiments.items():
            ts = (f"{e.excitation}, {e.input.size} samples at {e.fs_hz:g} Hz ({e.input.size / e.fs_hz:.3g} s)"
                  if e.input is not None else "no time series")
            steps = f", {e.step_freq.size} steps {e.step_freq.min():.4g}-{e.step_freq.max():.4g} Hz" \
                if e.step_freq is not None else ""
            frf = f"; FRF of {e.frf.freq_hz.size} lines" if e.frf is not None else ""
            ref = "; reference recorded (closed loop: S_yr/S_ur)" if e.reference is not None else ""
            lines.append(f"  /{n}: {e.input_units or '?'} -> {e.output_units or '?'}; {ts}{steps}{frf}{ref}")
        if sw.truth:
            lines.append("  /truth: simulation truth present")
        return lines
    if k.kind == "table":
        t = read_table(path)
        d = t.data
        hdr = ", ".join(t.header) if t.header else "none"
        lines = [f"{path}: text table, {d.shape[0]} rows x {d.shape[1]} columns; header: {hdr}"]
        for j in range(d.shape[1]):
            name = t.header[j] if t.header and j < len(t.header) else ""
            lines.append(f"  column {j} {name:12s} min {np.min(d[:, j]):.6g}  max {np.max(d[:, j]):.6g}")
        return lines

    extra = f" ({k.detail})" if k.detail else ""
    if k.kind == "missing":
        raise DualdobInputError(f"{path}: no such file; check the path")
    raise DualdobInputError.on(None, f"{path} is {k.description}{extra}, not an input of identify; {k.hint}")
