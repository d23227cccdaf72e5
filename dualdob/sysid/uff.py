"""Universal File Format dataset 58 (function at nodal DOF), ASCII and binary, through ``pyuff``.

Modal and servo analysers (Simcenter Testlab, B&K, m+p, OROS, LMS) export measured functions as
UFF 58 records. Mapping to dualdob:

==========================  =====================================================================
UFF 58 (record, field)      dualdob
==========================  =====================================================================
R6 F1 function type 4       an FRF record: ``H = ordinate`` (complex), one :class:`FRFData`
R6 F1 function type 1       a time record; two of them (input = reference DOF, output = response
                            DOF) make an :class:`Experiment` (time series)
R6 F1 function type 6       a coherence record; attached to the FRF of the same DOFs
R7 F3-F5 / abscissa values  frequency [Hz] (type 4, 6) or time [s] (type 1): R8 F1 specific
                            data type 18 (frequency) / 17 (time) or the R8 units label must say
                            so ("Hz", "s"); anything else (rad/s, orders, rpm) is refused
R6 F5-F7, F8-F10            response / reference entity, node, direction: choose a record with
                            ``--rsp NODE:DIR`` / ``--ref NODE:DIR``, or by index (``--record``)
R9 / R10 units labels       recorded as the output / input units in ``diagnostics``
==========================  =====================================================================

Time records must be evenly spaced (``fs = 1 / abscissa increment``) and real. An FRF record
carries no variance: the fit weights its lines relatively and takes the intervals from the
residual (as ``tfest`` does with an ``idfrd`` without covariance).

Every error names the file and the record and raises :class:`~dualdob.errors.SweepFileError`.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pyuff

from dualdob.errors import SweepFileError
from dualdob.sweepfile import EXPERIMENTS, Experiment, FRFData

from .steps import read_step_table

__all__ = ["UFFRecord", "read_uff_records", "describe_uff", "uff_experiment", "write_uff_frf", "write_uff_time",
           "FUNC_TYPES"]

FUNC_TYPES = {0: "general", 1: "time response", 2: "auto spectrum", 3: "cross spectrum", 4: "FRF",
              5: "transmissibility", 6: "coherence", 9: "PSD", 12: "spectrum"}
_FREQ_UNITS = {"hz", "1/s", "cps"}
_TIME_UNITS = {"s", "sec", "seconds"}


@dataclass(frozen=True)
class UFFRecord:
    """One dataset-58 record.

    Attributes
    ----------
    index : int
        Position among the file's dataset-58 records (what ``--record`` counts).
    func_type : int
    rsp, ref : (int, int)
        (node, direction) of the response and the reference.
    x : ndarray
        Abscissa (Hz or s).
    data : ndarray
        Ordinate (complex for FRFs).
    abscissa_unit, ordinate_unit, denominator_unit : str
    label : str
        ID line 1.
    binary : bool
    """

    index: int
    func_type: int
    rsp: tuple[int, int]
    ref: tuple[int, int]
    x: np.ndarray
    data: np.ndarray
    abscissa_unit: str
    ordinate_unit: str
    denominator_unit: str
    label: str
    binary: bool
    abscissa_type: int

    def summary(self) -> str:
        kind = FUNC_TYPES.get(self.func_type, f"type {self.func_type}")
        span = f"{self.x[0]:.6g}-{self.x[-1]:.6g} {self.abscissa_unit or '?'}" if self.x.size else "no data"
        return (f"[{self.index}] {kind:13s} rsp {self.rsp[0]}:{self.rsp[1]:<3d} ref {self.ref[0]}:{self.ref[1]:<3d} "
                f"{self.x.size:6d} points, {span}; ordinate {self.ordinate_unit or '?'}"
                + (f" / {self.denominator_unit}" if self.denominator_unit else "")
                + (f"; '{self.label}'" if self.label and self.label != "NONE" else ""))


def _label(v: Any) -> str:
    s = str(v or "").strip()
    return "" if s.upper() == "NONE" else s


def read_uff_records(path: str | Path) -> list[UFFRecord]:
    """All dataset-58 records of a UFF file (ASCII or binary).

    Raises
    ------
    SweepFileError
        Not readable by ``pyuff``, or no dataset 58 (the message lists the datasets found).
    """
    src = str(path)
    if not Path(path).is_file():
        raise SweepFileError(f"{src}: file not found")
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            u = pyuff.UFF(src)
            types = [int(t) for t in u.get_set_types()]
            idx = [i for i, t in enumerate(types) if t == 58]
            sets = [u.read_sets(i) for i in idx] if idx else []
    except SweepFileError:
        raise
    except Exception as exc:  # pyuff raises bare Exceptions, IndexError, ValueError on malformed files
        msg = " ".join(str(exc).split())[:160]
        raise SweepFileError(f"{src}: not a readable UFF file ({type(exc).__name__}: {msg})") from None
    if not idx:
        found = ", ".join(str(t) for t in sorted(set(types))) or "none"
        raise SweepFileError(f"{src}: no dataset 58 (function at nodal DOF) in this UFF file (datasets found: {found}); "
                             "export the FRF or the time records as dataset 58")
    out = []
    for k, d in enumerate(sets):
        out.append(UFFRecord(index=k, func_type=int(d.get("func_type", 0)),
                             rsp=(int(d.get("rsp_node", 0)), int(d.get("rsp_dir", 0))),
                             ref=(int(d.get("ref_node", 0)), int(d.get("ref_dir", 0))),
                             x=np.asarray(d.get("x", []), float), data=np.asarray(d.get("data", [])),
                             abscissa_unit=_label(d.get("abscissa_axis_units_lab")),
                             ordinate_unit=_label(d.get("ordinate_axis_units_lab")),
                             denominator_unit=_label(d.get("orddenom_axis_units_lab")),
                             label=_label(d.get("id1")), binary=bool(d.get("binary", 0)),
                             abscissa_type=int(d.get("abscissa_spec_data_type", 0) or 0)))
    return out


def describe_uff(path: str | Path) -> list[str]:
    """Lines that say what a UFF file holds (``dualdob identify --list``)."""
    recs = read_uff_records(path)
    fmt = "binary" if any(r.binary for r in recs) else "ASCII"
    return [f"{path}: UFF ({fmt}), {len(recs)} dataset-58 record(s)"] + ["  " + r.summary() for r in recs]


def _check_abscissa(src: str, r: UFFRecord, want: str) -> None:
    unit = r.abscissa_unit.lower()
    if want == "Hz":
        ok = unit in _FREQ_UNITS or (not unit and r.abscissa_type == 18)
        fix = "export the FRF over frequency in Hz"
    else:
        ok = unit in _TIME_UNITS or (not unit and r.abscissa_type == 17)
        fix = "export the time record over time in seconds"
    if not ok:
        said = f"'{r.abscissa_unit}'" if r.abscissa_unit else f"specific data type {r.abscissa_type}"
        raise SweepFileError(f"{src}: record {r.index}: abscissa is {said}, not {want}; {fix}")
    if r.x.size < 2 or not np.all(np.isfinite(r.x)):
        raise SweepFileError(f"{src}: record {r.index}: abscissa has {r.x.size} finite values; at least 2 are needed")


def _norm_unit(u: str) -> str:
    return u.replace(" ", "").replace("**", "^").lower()


def _check_units(src: str, r: UFFRecord, experiment: str) -> None:
    """An FRF whose units labels name the other experiment's object is refused (``--experiment``)."""
    if not (r.ordinate_unit and r.denominator_unit):
        return
    got = (_norm_unit(r.ordinate_unit), _norm_unit(r.denominator_unit))
    for name, (_, iu, _, ou) in EXPERIMENTS.items():
        if got == (_norm_unit(ou), _norm_unit(iu)) and name != experiment:
            raise SweepFileError.on(None, f"{src}: record {r.index} is {r.ordinate_unit} per {r.denominator_unit}, the {name} "
                                    f"object, not the {experiment} one; pass {{experiment}} {name}")


def _parse_dof(text: str | None, option: str) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        node, direction = (int(v) for v in str(text).split(":"))
    except ValueError:
        raise SweepFileError.on(option, f"{text!r} is not NODE:DIR (e.g. 1:3 for node 1, +Z)") from None
    return node, direction


def _pick(src: str, recs: list[UFFRecord], types: Sequence[int], index: int | None,
          rsp: tuple[int, int] | None, ref: tuple[int, int] | None, what: str) -> UFFRecord:
    if index is not None:
        if not (0 <= index < len(recs)):
            raise SweepFileError.on(None, f"{src}: {{record}} {index} out of range; the file has dataset-58 records "
                                           f"0-{len(recs) - 1} (`dualdob identify {{identify.list}} {src}` shows them)")
        r = recs[index]
        if r.func_type not in types:
            raise SweepFileError.on(None, f"{src}: record {index} is a {FUNC_TYPES.get(r.func_type, r.func_type)} record, "
                                           f"not {what}; choose another with {{record}} (`dualdob identify {{identify.list}} {src}`)")
        return r
    cand = [r for r in recs if r.func_type in types and (rsp is None or r.rsp == rsp) and (ref is None or r.ref == ref)]
    if len(cand) == 1:
        return cand[0]
    sel = " with " + " and ".join(f"{n} {d[0]}:{d[1]}" for n, d in (("rsp", rsp), ("ref", ref)) if d) if (rsp or ref) else ""
    if not cand:
        raise SweepFileError.on(None, f"{src}: no {what} record{sel} among its {len(recs)} dataset-58 record(s); "
                                f"`dualdob identify {{identify.list}} {src}` shows what it holds")
    raise SweepFileError.on(None, f"{src}: {len(cand)} {what} records{sel} (indices {', '.join(str(r.index) for r in cand)}); "
                            "choose one with {record} N or {rsp} NODE:DIR / {ref} NODE:DIR")


def uff_experiment(path: str | Path, experiment: str = "acceleration", *, record: str | None = None,
                   rsp: str | None = None, ref: str | None = None, excitation: str = "noise",
                   steps: Any = None, averages: int | None = None) -> tuple[Experiment, dict[str, Any]]:
    """Read one experiment from a UFF file: an FRF record, or an input and an output time record.

    Parameters
    ----------
    path : path
    experiment : {"acceleration", "velocity"}
    record : str, optional
        ``"N"`` (FRF record index) or ``"IN,OUT"`` (indices of the input and output time records).
    rsp, ref : str, optional
        ``"NODE:DIR"`` of the response / reference DOF.
    excitation : str
        For time records: how the input was generated (``stepped-sine`` needs ``steps``).
    steps : path, optional
        The step table of stepped-sine time records (:func:`dualdob.sysid.steps.read_step_table`).
    averages : int, optional
        Number of averages ``n`` behind an FRF record with a coherence record: the line
        variance is then ``|H|^2 (1 - gamma^2) / (gamma^2 n)`` (H1 estimate, Bendat & Piersol).

    Returns
    -------
    (Experiment, dict)
        The experiment and what was read (records, units) for ``diagnostics``.

    Raises
    ------
    SweepFileError
    """
    src = str(path)
    recs = read_uff_records(path)
    if experiment not in EXPERIMENTS:
        raise SweepFileError(f"{src}: experiment {experiment!r} unknown; expected one of {', '.join(EXPERIMENTS)}")
    d_rsp, d_ref = _parse_dof(rsp, "rsp"), _parse_dof(ref, "ref")
    idx: list[int] = []
    if record is not None:
        try:
            idx = [int(v) for v in str(record).split(",")]
        except ValueError:
            raise SweepFileError.on("record", f"{record!r} is not an index N or a pair IN,OUT of record indices") from None
    _, iu, _, ou = EXPERIMENTS[experiment]
    has_frf = any(r.func_type == 4 for r in recs)
    if len(idx) == 2 or (not idx and not has_frf):
        if len(idx) == 2:
            ri = _pick(src, recs, (1,), idx[0], None, None, "time")
            ro = _pick(src, recs, (1,), idx[1], None, None, "time")
        else:
            times = [r for r in recs if r.func_type == 1]
            if d_ref is not None or d_rsp is not None:
                ri = _pick(src, recs, (1,), None, d_ref, None, "input time")
                ro = _pick(src, recs, (1,), None, d_rsp, None, "output time")
            elif len(times) == 2:
                ri, ro = times
            else:
                raise SweepFileError.on(None, f"{src}: {len(times)} time records and no FRF record; name the input and output "
                                               "with {record} IN,OUT (`dualdob identify {identify.list} FILE` shows them)")
        for r in (ri, ro):
            _check_abscissa(src, r, "s")
            if np.iscomplexobj(r.data) and np.any(np.imag(r.data) != 0):
                raise SweepFileError(f"{src}: record {r.index}: a time record must be real, this one is complex")
        dt = np.diff(ri.x)
        if ri.x.size != ro.x.size or not np.allclose(ri.x, ro.x, rtol=0, atol=1e-9 * abs(dt[0]) * ri.x.size):
            raise SweepFileError(f"{src}: records {ri.index} and {ro.index} are not sampled at the same times")
        if not np.allclose(dt, dt[0], rtol=1e-6):
            raise SweepFileError(f"{src}: record {ri.index}: unevenly spaced time record; resample it at a fixed rate")
        fs = 1.0 / float(dt.mean())
        kw: dict[str, Any] = {}
        if excitation == "stepped-sine":
            if steps is None:
                raise SweepFileError.on(None, f"{src}: {{excitation}} stepped-sine needs the step table ({{steps}} steps.csv)")

            kw = dict(zip(("step_freq", "step_start", "step_stop"), read_step_table(steps, fs, ri.data.size)))
        e = Experiment(experiment, fs, excitation, input=np.real(ri.data).astype(float),
                       output=np.real(ro.data).astype(float), input_units=ri.ordinate_unit or iu,
                       output_units=ro.ordinate_unit or ou, **kw)
        info = {"format": "UFF 58 time records", "input_record": ri.index, "output_record": ro.index,
                "input_units": ri.ordinate_unit, "output_units": ro.ordinate_unit, "fs_hz": fs,
                "binary": ri.binary}
        return e, info
    if len(idx) > 2:
        raise SweepFileError.on("record", f"{record!r}: give one FRF record N or an input/output pair IN,OUT")
    r = _pick(src, recs, (4,), idx[0] if idx else None, d_rsp, d_ref, "FRF")
    _check_abscissa(src, r, "Hz")
    f = r.x
    H = np.asarray(r.data, complex)
    if H.size != f.size:
        raise SweepFileError(f"{src}: record {r.index}: {H.size} ordinate values for {f.size} abscissa values")
    if not np.all(np.isfinite(H)):
        raise SweepFileError(f"{src}: record {r.index}: non-finite FRF values (NaN or Inf)")
    keep = f > 0
    f, H = f[keep], H[keep]
    if np.any(np.diff(f) <= 0):
        raise SweepFileError(f"{src}: record {r.index}: frequencies must be strictly increasing")
    coh = None
    for c in recs:
        if c.func_type == 6 and c.rsp == r.rsp and c.ref == r.ref and c.x.size == r.x.size:
            coh = np.clip(np.real(np.asarray(c.data))[keep].astype(float), 0.0, 1.0)
            break
    _check_units(src, r, experiment)
    var = None
    if averages is not None:
        if coh is None:
            raise SweepFileError.on(None, f"{src}: {{averages}} needs a coherence record (function type 6) of the same DOFs as "
                                    f"record {r.index}; there is none")
        if np.any(coh <= 0):
            raise SweepFileError(f"{src}: coherence of record {r.index} is 0 at some lines; their variance is unbounded")
        var = np.abs(H) ** 2 * (1 - coh) / (coh * int(averages))
    e = Experiment(experiment, None, "", frf=FRFData(f, H, coh, var), input_units=r.denominator_unit or iu,
                   output_units=r.ordinate_unit or ou)
    info = {"format": "UFF 58 FRF", "record": r.index, "rsp": list(r.rsp), "ref": list(r.ref),
            "ordinate_units": r.ordinate_unit, "denominator_units": r.denominator_unit,
            "coherence_record": coh is not None, "binary": r.binary,
            "variance": (f"|H|^2 (1 - coherence) / (coherence x {averages} averages)" if var is not None
                         else "none: lines weighted relatively, intervals from the residual"), "dc_line_dropped": bool((~keep).any())}
    return e, info


def _write(path: str | Path, dsets: list[dict[str, Any]]) -> None:
    p = Path(path)
    if p.exists():
        p.unlink()
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        pyuff.UFF(str(p)).write_sets(dsets, mode="add")


def write_uff_frf(path: str | Path, freq_hz: np.ndarray, H: np.ndarray, *, binary: bool = False,
                  rsp: tuple[int, int] = (1, 3), ref: tuple[int, int] = (1, 3), output_units: str = "rad/s^2",
                  input_units: str = "V", coherence: np.ndarray | None = None, label: str = "dualdob FRF") -> None:
    """Write an FRF (and optionally its coherence) as UFF 58 records with ``pyuff`` (tests, docs)."""
    common = dict(binary=int(binary), rsp_node=rsp[0], rsp_dir=rsp[1], ref_node=ref[0], ref_dir=ref[1],
                  x=np.asarray(freq_hz, float), abscissa_spacing=0, abscissa_spec_data_type=18,
                  abscissa_axis_units_lab="Hz", rsp_ent_name="rsp", ref_ent_name="ref", ordinate_spec_data_type=0,
                  orddenom_spec_data_type=0, z_axis_spec_data_type=0)
    ds = [pyuff.prepare_58(func_type=4, data=np.asarray(H, complex), id1=label, ordinate_axis_units_lab=output_units,
                           orddenom_axis_units_lab=input_units, **common)]
    if coherence is not None:
        ds.append(pyuff.prepare_58(func_type=6, data=np.asarray(coherence, float), id1=label + " coherence",
                                   ordinate_axis_units_lab="1", **common))
    _write(path, ds)


def write_uff_time(path: str | Path, fs_hz: float, u: np.ndarray, y: np.ndarray, *, binary: bool = False,
                   input_units: str = "V", output_units: str = "rad/s^2") -> None:
    """Write input (node 1, reference DOF) and output (node 2) time records as UFF 58 (tests, docs)."""
    t = np.arange(np.size(u)) / float(fs_hz)
    ds = []
    for node, x, unit in ((1, u, input_units), (2, y, output_units)):
        ds.append(pyuff.prepare_58(binary=int(binary), func_type=1, rsp_node=node, rsp_dir=3, ref_node=1, ref_dir=3,
                                   data=np.asarray(x, float), x=t, abscissa_spacing=1, abscissa_spec_data_type=17,
                                   abscissa_axis_units_lab="s", ordinate_axis_units_lab=unit, id1=f"node {node}",
                                   ordinate_spec_data_type=0, orddenom_spec_data_type=0, z_axis_spec_data_type=0,
                                   rsp_ent_name="rsp", ref_ent_name="ref"))
    _write(path, ds)
