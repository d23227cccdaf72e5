"""The sweep measurement file: HDF5 schema ``dualdob.sweep``, version 1 (DESIGN.md §7).

Layout::

    /                      attrs: schema="dualdob.sweep", version=1
    /acceleration          attrs: fs [Hz], excitation; input u [V] -> output a [rad/s^2]
        input, output      1-D float datasets, attr units
        reference          optional 1-D float: the excitation added inside a closed loop
                           (the plant is then estimated as S_yr/S_ur, sysid.closedloop)
        step_freq [Hz], step_start, step_stop   (stepped sine: analysis window of each step,
                                                 sample indices, stop exclusive)
        frf/freq [Hz], frf/H (complex), frf/coherence, frf/variance   (optional FRF)
        period_samples (attr), excited_bins   (periodic excitation: samples per period and the
                                               excited DFT bins of one period, as designed)
    /velocity              same; input v [rad/s] -> output w [rad/s]
    /truth                 optional: attrs and datasets a simulation used

A group written by ``dualdob excite`` holds the designed ``input`` (with ``period_samples`` and
``excited_bins`` for a multisine, the step windows for a stepped sine), attribute ``skeleton = 1``
and no ``output`` yet: the measured response goes into ``output``
(and the measured input into ``input``) before ``identify`` reads it.

:func:`read_sweep` validates strictly and names the file and dataset in every error;
:func:`write_sweep` writes atomically (temporary file, then rename).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import h5py
import numpy as np

from .atomic import atomic_path
from .errors import SweepFileError

__all__ = [
    "SWEEP_SCHEMA",
    "SWEEP_VERSION",
    "EXPERIMENTS",
    "EXCITATIONS",
    "FRFData",
    "Experiment",
    "SweepFile",
    "read_sweep",
    "write_sweep",
]

SWEEP_SCHEMA = "dualdob.sweep"
SWEEP_VERSION = 1
#: experiment name -> (input name, input units, output name, output units)
EXPERIMENTS = {
    "acceleration": ("u", "V", "a", "rad/s^2"),
    "velocity": ("v", "rad/s", "w", "rad/s"),
}
EXCITATIONS = ("stepped-sine", "chirp", "multisine", "noise")


@dataclass(frozen=True)
class FRFData:
    """A measured frequency response.

    Attributes
    ----------
    freq_hz : ndarray
        Frequencies [Hz], increasing.
    H : ndarray of complex
        Response (output units per input unit).
    coherence : ndarray or None
        Magnitude-squared coherence in [0, 1].
    variance : ndarray or None
        Variance of ``H`` per line (of the complex value, ``E|H - E H|^2``).
    """

    freq_hz: np.ndarray
    H: np.ndarray
    coherence: np.ndarray | None = None
    variance: np.ndarray | None = None


@dataclass(frozen=True)
class Experiment:
    """One experiment of a sweep file (time series and/or FRF).

    Attributes
    ----------
    name : str
        ``"acceleration"`` or ``"velocity"``.
    fs_hz : float or None
        Sampling rate of the time series [Hz].
    excitation : str
    input, output : ndarray or None
        Time series (units in ``input_units``, ``output_units``).
    step_freq, step_start, step_stop : ndarray or None
        Stepped sine: frequency [Hz] and analysis window [start, stop) of each step.
    frf : FRFData or None
    period_samples : int or None
        Periodic excitation: samples in one period.
    excited_bins : ndarray of int or None
        Periodic excitation: the DFT bins of one period the design excites (``f = k fs / N``).
    reference : ndarray or None
        Closed-loop record: the reference (excitation) signal, same length as ``input``.
    """

    name: str
    fs_hz: float | None
    excitation: str
    input: np.ndarray | None = None
    output: np.ndarray | None = None
    input_units: str = ""
    output_units: str = ""
    step_freq: np.ndarray | None = None
    step_start: np.ndarray | None = None
    step_stop: np.ndarray | None = None
    frf: FRFData | None = None
    period_samples: int | None = None
    excited_bins: np.ndarray | None = None
    reference: np.ndarray | None = None


@dataclass(frozen=True)
class SweepFile:
    """A sweep file: experiments by name and the optional simulation truth."""

    experiments: Mapping[str, Experiment]
    truth: Mapping[str, Any] = field(default_factory=dict)
    source: str = ""


# ------------------------------------------------------------------------------ writing
def write_sweep(path: str | Path, sweep: SweepFile) -> None:
    """Write ``sweep`` to ``path`` (HDF5, schema v1) atomically.

    ``truth`` values that are scalars or strings become attributes of ``/truth``; arrays
    become datasets; nested mappings become subgroups.
    """
    def put_truth(g: Any, obj: Mapping[str, Any]) -> None:
        for k, v in obj.items():
            if isinstance(v, Mapping):
                put_truth(g.create_group(k), v)
            elif isinstance(v, (str, int, float, np.integer, np.floating, bool)):
                g.attrs[k] = v
            else:
                g.create_dataset(k, data=np.asarray(v))

    # Built in memory, then written as plain bytes: HDF5 meeting a full disk half-way through its
    # own writes prints to stderr from destructors and can crash the process; a plain write
    # fails with ENOSPC, which the atomic writer reports (and cleans up).
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        f.attrs["schema"] = SWEEP_SCHEMA
        f.attrs["version"] = SWEEP_VERSION
        for name, e in sweep.experiments.items():
            g = f.create_group(name)
            if e.fs_hz is not None:
                g.attrs["fs"] = float(e.fs_hz)
            g.attrs["excitation"] = e.excitation
            _, iu, _, ou = EXPERIMENTS.get(name, ("", "", "", ""))
            for key, data, units in (("input", e.input, e.input_units or iu), ("output", e.output, e.output_units or ou),
                                     ("reference", e.reference, e.input_units or iu)):
                if data is not None:
                    d = g.create_dataset(key, data=np.asarray(data, dtype=float))
                    d.attrs["units"] = units
            for key, data, units, dt in (("step_freq", e.step_freq, "Hz", float), ("step_start", e.step_start, "sample", np.int64),
                                         ("step_stop", e.step_stop, "sample", np.int64)):
                if data is not None:
                    g.create_dataset(key, data=np.asarray(data, dtype=dt)).attrs["units"] = units
            if e.output is None and e.input is not None:
                g.attrs["skeleton"] = 1
            if e.period_samples is not None:
                g.attrs["period_samples"] = int(e.period_samples)
            if e.excited_bins is not None:
                g.create_dataset("excited_bins", data=np.asarray(e.excited_bins, np.int64)).attrs["units"] = "bin"
            if e.frf is not None:
                fr = g.create_group("frf")
                fr.create_dataset("freq", data=np.asarray(e.frf.freq_hz, float)).attrs["units"] = "Hz"
                fr.create_dataset("H", data=np.asarray(e.frf.H, complex)).attrs["units"] = f"{ou}/{iu}" if ou else ""
                if e.frf.coherence is not None:
                    fr.create_dataset("coherence", data=np.asarray(e.frf.coherence, float)).attrs["units"] = "1"
                if e.frf.variance is not None:
                    ds = fr.create_dataset("variance", data=np.asarray(e.frf.variance, float))
                    ds.attrs["units"] = f"({ou}/{iu})^2" if ou else ""
        if sweep.truth:
            put_truth(f.create_group("truth"), sweep.truth)
    with atomic_path(path, suffix=".h5") as tmp:
        tmp.write_bytes(buf.getvalue())


# ------------------------------------------------------------------------------ reading
def _vector(g: Any, key: str, where: str, *, dtype: Any = float, required: bool = True) -> np.ndarray | None:
    if key not in g:
        if required:
            raise SweepFileError(f"{where}: missing dataset '{key}'")
        return None
    d = g[key]
    if not isinstance(d, h5py.Dataset):
        raise SweepFileError(f"{where}/{key}: expected a dataset, found a group")
    try:
        arr = np.asarray(d[()])
    except Exception as exc:  # corrupt chunk, unknown filter
        raise SweepFileError(f"{where}/{key}: cannot read dataset ({exc})") from None
    if arr.ndim != 1:
        raise SweepFileError(f"{where}/{key}: expected a 1-D dataset, got shape {arr.shape}")
    if arr.size == 0:
        raise SweepFileError(f"{where}/{key}: dataset is empty")
    if dtype is complex:
        if not np.issubdtype(arr.dtype, np.number):
            raise SweepFileError(f"{where}/{key}: expected complex numbers, got dtype {arr.dtype}")
        arr = arr.astype(complex)
    elif dtype is int:
        if not np.issubdtype(arr.dtype, np.integer):
            raise SweepFileError(f"{where}/{key}: expected integers (sample indices), got dtype {arr.dtype}")
        arr = arr.astype(np.int64)
    else:
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise SweepFileError(f"{where}/{key}: expected real numbers, got dtype {arr.dtype}")
        arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise SweepFileError(f"{where}/{key}: non-finite value (NaN or Inf) at index {bad}; remove or repair those samples")
    return arr


def _periodic(g: Any, where: str) -> tuple[int | None, np.ndarray | None]:
    """``period_samples`` and ``excited_bins`` of a group, validated (both or neither)."""
    has_p, has_b = "period_samples" in g.attrs, "excited_bins" in g
    if not has_p and not has_b:
        return None, None
    if has_p != has_b:
        missing = "dataset excited_bins" if has_p else "attribute period_samples"
        raise SweepFileError(f"{where}: a periodic excitation needs both period_samples and excited_bins; {missing} "
                             "is missing")
    raw = g.attrs["period_samples"]
    try:
        per = int(raw)
        ok = float(raw) == per and per >= 4
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise SweepFileError(f"{where}: attribute period_samples must be a whole number of samples >= 4, got {raw!r}")
    bins = _vector(g, "excited_bins", where, dtype=int)
    if np.any(bins < 1) or np.any(2 * bins >= per) or np.any(np.diff(bins) <= 0):
        raise SweepFileError(f"{where}/excited_bins: bins must increase strictly and lie in 1 .. {(per - 1) // 2} "
                             f"(below Nyquist of a {per}-sample period)")
    return per, bins


def _read_truth(g: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in g.attrs.items():
        out[k] = v.decode() if isinstance(v, bytes) else (v.item() if isinstance(v, np.generic) else v)
    for k, v in g.items():
        out[k] = _read_truth(v) if isinstance(v, h5py.Group) else np.asarray(v[()])
    return out


def _check_units(where: str, name: str, iu: str, ou: str) -> None:
    """Refuse a group whose units are those of the other experiment (the groups are swapped)."""
    other = next((k for k in EXPERIMENTS if k != name), None)
    own, theirs = EXPERIMENTS.get(name), EXPERIMENTS.get(other or "")
    if own is None or theirs is None or (iu, ou) != (theirs[1], theirs[3]) or (iu, ou) == (own[1], own[3]):
        return
    raise SweepFileError(f"{where}: holds {iu} -> {ou} data, the units of the {other} experiment "
                         f"({theirs[0]} -> {theirs[2]}), not {own[1]} -> {own[3]}; the groups /{name} and /{other} "
                         "look swapped: rename them (or correct the units attributes if only those are wrong)")


def read_sweep(path: str | Path) -> SweepFile:
    """Read and validate a ``dualdob.sweep`` v1 HDF5 file.

    Raises
    ------
    SweepFileError
        Missing, truncated or non-HDF5 file; wrong schema or version; missing ``fs``;
        unknown excitation; NaN/Inf samples; mismatched lengths; bad step windows or FRF.
    """
    src = str(path)
    p = Path(path)
    if not p.is_file():
        raise SweepFileError(f"{src}: sweep file not found")
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise SweepFileError(f"{src}: not a readable HDF5 file (truncated or another format: {exc})") from None
    try:
        return _read_open(f, src)
    except SweepFileError:
        raise
    except Exception as exc:  # corrupt metadata deep in the file, exotic attribute types
        msg = " ".join(str(exc).split())[:200]
        raise SweepFileError(f"{src}: malformed or corrupt sweep file ({type(exc).__name__}: {msg})") from None
    finally:
        try:
            f.close()
        except Exception:  # pragma: no cover - closing a corrupt file
            pass


def _read_open(f: Any, src: str) -> SweepFile:
    with f:
        schema = f.attrs.get("schema")
        schema = schema.decode() if isinstance(schema, bytes) else schema
        if schema != SWEEP_SCHEMA:
            raise SweepFileError(f"{src}: root attribute schema is {schema!r}, expected '{SWEEP_SCHEMA}'")
        version = f.attrs.get("version")
        try:
            version_ok = int(version) == SWEEP_VERSION and float(version) == SWEEP_VERSION
        except (TypeError, ValueError):
            version_ok = False
        if not version_ok:
            raise SweepFileError(f"{src}: {SWEEP_SCHEMA} version {version!r} is not supported (expected {SWEEP_VERSION})")
        exps: dict[str, Experiment] = {}
        for name in EXPERIMENTS:
            if name not in f:
                continue
            g = f[name]
            where = f"{src}: /{name}"
            if not isinstance(g, h5py.Group):
                raise SweepFileError(f"{where}: expected a group")
            exc_ = g.attrs.get("excitation", None)
            exc_ = exc_.decode() if isinstance(exc_, bytes) else exc_
            has_ts = "input" in g or "output" in g
            has_frf = "frf" in g
            if not has_ts and not has_frf:
                raise SweepFileError(f"{where}: holds neither time series (input/output) nor an FRF (frf/)")
            fs = None
            inp = out = sf = s0 = s1 = ref = None
            per, bins = None, None
            iu = ou = ""
            if has_ts:
                if exc_ not in EXCITATIONS:
                    raise SweepFileError(f"{where}: attribute excitation is {exc_!r}, expected one of {', '.join(EXCITATIONS)}")
                if "fs" not in g.attrs:
                    raise SweepFileError(f"{where}: missing attribute 'fs' (sampling rate in Hz)")
                try:
                    fs = float(g.attrs["fs"])
                except (TypeError, ValueError):
                    raise SweepFileError(f"{where}: attribute fs must be a number in Hz, got {g.attrs['fs']!r}") from None
                if not np.isfinite(fs) or fs <= 0:
                    raise SweepFileError(f"{where}: attribute fs must be a positive number of Hz, got {fs!r}")
                inp = _vector(g, "input", where)
                if "output" not in g and int(g.attrs.get("skeleton", 0)) == 1:
                    out = None          # a skeleton: the designed excitation, no response yet
                else:
                    out = _vector(g, "output", where)
                if out is not None and inp.size != out.size:
                    raise SweepFileError(f"{where}: input has {inp.size} samples but output has {out.size}; they must match")
                ref = _vector(g, "reference", where, required=False)
                if ref is not None and ref.size != inp.size:
                    raise SweepFileError(f"{where}/reference: {ref.size} samples but input has {inp.size}; they must match")
                iu = str(g["input"].attrs.get("units", ""))
                ou = str(g["output"].attrs.get("units", "")) if out is not None else ""
                _check_units(where, name, iu, ou)
                per, bins = _periodic(g, where)
                if exc_ == "stepped-sine":
                    sf = _vector(g, "step_freq", where)
                    s0 = _vector(g, "step_start", where, dtype=int)
                    s1 = _vector(g, "step_stop", where, dtype=int)
                    if not (sf.size == s0.size == s1.size):
                        raise SweepFileError(f"{where}: step_freq, step_start and step_stop must have the same length")
                    if np.any(sf <= 0) or np.any(sf >= fs / 2):
                        raise SweepFileError(f"{where}/step_freq: step frequencies must lie in (0, fs/2) = (0, {fs / 2:g}) Hz")
                    if np.any(s0 < 0) or np.any(s1 > inp.size) or np.any(s1 <= s0):
                        raise SweepFileError(f"{where}: step windows must satisfy 0 <= step_start < step_stop <= {inp.size}")
            frf = None
            if has_frf:
                fg = g["frf"]
                fw = f"{where}/frf"
                if not isinstance(fg, h5py.Group):
                    raise SweepFileError(f"{fw}: expected a group")
                fr = _vector(fg, "freq", fw)
                H = _vector(fg, "H", fw, dtype=complex)
                coh = _vector(fg, "coherence", fw, required=False)
                var = _vector(fg, "variance", fw, required=False)
                for key, arr in (("H", H), ("coherence", coh), ("variance", var)):
                    if arr is not None and arr.size != fr.size:
                        raise SweepFileError(f"{fw}/{key}: {arr.size} values but freq has {fr.size}")
                if np.any(fr <= 0) or np.any(np.diff(fr) <= 0):
                    raise SweepFileError(f"{fw}/freq: frequencies must be positive and strictly increasing (Hz)")
                if coh is not None and (np.any(coh < 0) or np.any(coh > 1)):
                    raise SweepFileError(f"{fw}/coherence: values must lie in [0, 1]")
                if var is not None and np.any(var < 0):
                    raise SweepFileError(f"{fw}/variance: values must be non-negative")
                frf = FRFData(fr, H, coh, var)
            exps[name] = Experiment(name=name, fs_hz=fs, excitation=str(exc_ or ""), input=inp, output=out,
                                    input_units=iu, output_units=ou, step_freq=sf, step_start=s0, step_stop=s1, frf=frf,
                                    period_samples=per, excited_bins=bins, reference=ref)
        if not exps:
            raise SweepFileError(f"{src}: no experiment group; expected /acceleration and/or /velocity")
        truth = _read_truth(f["truth"]) if "truth" in f and isinstance(f["truth"], h5py.Group) else {}
    return SweepFile(experiments=exps, truth=truth, source=src)
