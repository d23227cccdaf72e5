"""MATLAB MAT-files, v5 (``scipy.io.loadmat``) and v7.3 (HDF5, ``h5py``), with variables named by options.

Mapping (``--var KEY=NAME``, defaults in :data:`DEFAULT_VARS`):

==============  ==================  ===============================================================
key             default name        meaning
==============  ==================  ===============================================================
``input``       ``u``               input time series (real vector)
``output``      ``y``               output time series (real vector, same length)
``fs``          ``fs``              sampling rate [Hz] (real scalar); or ``--fs`` on the command line
``freq``        ``f``               FRF frequencies [Hz] (real, positive, increasing)
``frf``         ``H``               FRF values (complex, same length as ``freq``)
``coherence``   ``coh``             optional, in [0, 1]
``variance``    ``Hvar``            optional, ``E|H - E H|^2`` per line
``steps``       ``steps``           optional stepped-sine step table, N x 3: freq [Hz], start, stop
                                    (0-based sample indices, stop exclusive)
==============  ==================  ===============================================================

``NAME:COL`` takes column ``COL`` (0-based) of a matrix variable (``--var input=data:0 --var
output=data:3``); a column out of range is an error naming the variable's shape.

A file holding ``freq`` and ``frf`` is read as an FRF, otherwise as time series. v7.3 stores
MATLAB arrays transposed and complex numbers as a compound of ``real``/``imag``; both are
undone. A missing variable, a complex one where a real one is needed, a non-vector or a
non-finite value raise :class:`~dualdob.errors.SweepFileError` naming the variable and the
option that names it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import h5py
import numpy as np
import scipy.io

from dualdob.errors import SweepFileError, Worded
from dualdob.sweepfile import EXPERIMENTS, Experiment, FRFData

from .steps import check_steps, read_step_table

__all__ = ["DEFAULT_VARS", "split_column", "read_mat_variables", "describe_mat", "mat_experiment", "parse_var_options", "write_mat73"]

DEFAULT_VARS = {"input": "u", "output": "y", "fs": "fs", "freq": "f", "frf": "H", "coherence": "coh",
                "variance": "Hvar", "steps": "steps"}


def parse_var_options(items: Sequence[str]) -> dict[str, str]:
    """``["input=u_V", "fs=Fs"]`` -> the variable names, defaults filled in.

    Raises
    ------
    SweepFileError
        An item that is not ``KEY=NAME`` or an unknown key.
    """
    out = dict(DEFAULT_VARS)
    for it in items:
        key, sep, name = str(it).partition("=")
        key, name = key.strip(), name.strip()
        if not sep or not name:
            raise SweepFileError.on("var", f"{it!r} is not KEY=NAME (e.g. {{var}} input=u_volts)")
        if key not in DEFAULT_VARS:
            raise SweepFileError.on("var", f"unknown key {key!r}; keys are {', '.join(DEFAULT_VARS)}")
        out[key] = name
    return out


def split_column(spec: str) -> tuple[str, int | None]:
    """``"U:2"`` -> ``("U", 2)`` (column 2, 0-based, of the matrix ``U``); ``"u"`` -> ``("u", None)``.

    MATLAB names cannot hold a colon, so a trailing ``:N`` always means a column.

    Raises
    ------
    SweepFileError
        A suffix that is not a non-negative integer.

    Examples
    --------
    >>> split_column("omega:1"), split_column("u")
    (('omega', 1), ('u', None))
    """
    name, sep, col = str(spec).rpartition(":")
    if not sep:
        return str(spec), None
    if not col.strip().isdigit():
        raise SweepFileError.on("var", f"{spec!r}: the part after ':' must be a column number (0-based), e.g. {name}:0")
    return name, int(col)


def _has(v: Mapping[str, np.ndarray], names: Mapping[str, str], key: str) -> bool:
    return split_column(names[key])[0] in v


def _is_v73(path: Path) -> bool:
    with open(path, "rb") as fh:
        head = fh.read(520)
    return head[:128].lstrip().startswith(b"MATLAB 7.3") or head[512:520] == b"\x89HDF\r\n\x1a\n" or \
        head[:8] == b"\x89HDF\r\n\x1a\n"


def read_mat_variables(path: str | Path) -> dict[str, np.ndarray]:
    """The numeric arrays of a MAT-file (v5 or v7.3), by name (structs and cells are skipped).

    Raises
    ------
    SweepFileError
        Missing or unreadable file.
    """
    src = str(path)
    p = Path(path)
    if not p.is_file():
        raise SweepFileError(f"{src}: file not found")
    out: dict[str, np.ndarray] = {}
    try:
        if _is_v73(p):
            with h5py.File(p, "r") as f:
                for k, d in f.items():
                    if not isinstance(d, h5py.Dataset) or k.startswith("#"):
                        continue
                    a = d[()]
                    if a.dtype.names and {"real", "imag"} <= set(a.dtype.names):
                        a = a["real"] + 1j * a["imag"]
                    if not np.issubdtype(np.asarray(a).dtype, np.number):
                        continue
                    out[k] = np.asarray(a).T       # MATLAB is column-major
        else:
            for k, a in scipy.io.loadmat(str(p), squeeze_me=False, mat_dtype=False).items():
                if k.startswith("__") or not isinstance(a, np.ndarray) or not np.issubdtype(a.dtype, np.number):
                    continue
                out[k] = a
    except SweepFileError:
        raise
    except Exception as exc:  # truncated or corrupt files: scipy and h5py raise many kinds
        msg = " ".join(str(exc).split())[:160]
        raise SweepFileError(f"{src}: not a readable MAT-file ({type(exc).__name__}: {msg})") from None
    return out


def describe_mat(path: str | Path) -> list[str]:
    """Lines that say what a MAT-file holds (``dualdob identify --list``)."""
    v = read_mat_variables(path)
    ver = "v7.3" if _is_v73(Path(path)) else "v5"
    lines = [f"{path}: MATLAB {ver} MAT-file, {len(v)} numeric variable(s)"]
    for k, a in v.items():
        kind = "complex" if np.iscomplexobj(a) else "real"
        lines.append(f"  {k:16s} {'x'.join(str(n) for n in a.shape):>12s} {kind}")
    return lines


def _get(src: str, v: Mapping[str, np.ndarray], names: Mapping[str, str], key: str, *, real: bool = True,
         scalar: bool = False, required: bool = True, matrix: bool = False) -> np.ndarray | None:
    name, col = split_column(names[key])
    if name not in v:
        if not required:
            return None
        have = ", ".join(v) or "none"
        raise SweepFileError.on(None, f"{src}: no variable {name!r} ({key}); the file holds: {have}; "
                                       f"name it with {{var}} {key}=NAME")
    a = np.asarray(v[name])
    if col is not None:
        if a.ndim != 2:
            raise SweepFileError.on(None, f"{src}: {{var}} {key}={name}:{col}: {name!r} has shape {a.shape}, not a matrix; "
                                    f"drop :{col}")
        if not (0 <= col < a.shape[1]):
            raise SweepFileError.on(None, f"{src}: {{var}} {key}={name}:{col}: column out of range; {name!r} is "
                                    f"{a.shape[0]}x{a.shape[1]} (columns 0-{a.shape[1] - 1})")
        a = a[:, col]
    if real and np.iscomplexobj(a):
        if np.any(np.imag(a) != 0):
            raise SweepFileError.on(None, f"{src}: variable {name!r} ({key}) is complex where a real one is needed; "
                                           f"pass the real signal (or name another with {{var}} {key}=NAME)")
        a = np.real(a)
    if matrix:
        a = np.atleast_2d(a)
        if a.ndim != 2 or 3 not in a.shape:
            raise SweepFileError(f"{src}: variable {name!r} ({key}) has shape {a.shape}; a step table is N x 3")
        a = a if a.shape[1] == 3 else a.T
    elif scalar:
        if a.size != 1:
            raise SweepFileError(f"{src}: variable {name!r} ({key}) has {a.size} elements; a scalar is needed")
        a = a.reshape(())
    else:
        if a.ndim > 2 or (a.ndim == 2 and min(a.shape) != 1):
            raise SweepFileError(f"{src}: variable {name!r} ({key}) has shape {a.shape}; a vector is needed")
        a = a.ravel()
        if a.size == 0:
            raise SweepFileError(f"{src}: variable {name!r} ({key}) is empty")
    a = a.astype(float if real else complex)
    if not np.all(np.isfinite(a)):
        raise SweepFileError(f"{src}: variable {name!r} ({key}) holds NaN or Inf values; repair or remove them")
    return a


def mat_experiment(path: str | Path, experiment: str = "acceleration", *, var: Mapping[str, str] | None = None,
                   fs_hz: float | None = None, excitation: str = "noise",
                   steps: Any = None) -> tuple[Experiment, dict[str, Any]]:
    """Read one experiment from a MAT-file (module docstring for the mapping).

    Parameters
    ----------
    path : path
    experiment : {"acceleration", "velocity"}
    var : mapping, optional
        Variable names by key (:data:`DEFAULT_VARS` for the rest).
    fs_hz : float, optional
        Sampling rate [Hz] when the file has no ``fs`` variable (``--fs``).
    excitation : str
        How the input was generated; ``stepped-sine`` needs a step table (the ``steps``
        variable or ``steps``).
    steps : path, optional
        A step table file (``--steps``); it takes precedence over the ``steps`` variable.

    Returns
    -------
    (Experiment, dict)

    Raises
    ------
    SweepFileError
    """
    src = str(path)
    names = {**DEFAULT_VARS, **dict(var or {})}
    v = read_mat_variables(path)
    _, iu, _, ou = EXPERIMENTS[experiment]
    if _has(v, names, "freq") or _has(v, names, "frf"):
        f = _get(src, v, names, "freq")
        H = _get(src, v, names, "frf", real=False)
        if H.size != f.size:
            raise SweepFileError(f"{src}: {names['frf']!r} has {H.size} values but {names['freq']!r} has {f.size}")
        if np.any(f <= 0) or np.any(np.diff(f) <= 0):
            raise SweepFileError(f"{src}: {names['freq']!r} (freq, Hz) must be positive and strictly increasing")
        coh = _get(src, v, names, "coherence", required=False)
        var_ = _get(src, v, names, "variance", required=False)
        for k, a in (("coherence", coh), ("variance", var_)):
            if a is not None and a.size != f.size:
                raise SweepFileError(f"{src}: {names[k]!r} ({k}) has {a.size} values but {names['freq']!r} has {f.size}")
        if coh is not None and (np.any(coh < 0) or np.any(coh > 1)):
            raise SweepFileError(f"{src}: {names['coherence']!r} (coherence) must lie in [0, 1]")
        if var_ is not None and np.any(var_ < 0):
            raise SweepFileError(f"{src}: {names['variance']!r} (variance) must be non-negative")
        e = Experiment(experiment, fs_hz, "", frf=FRFData(f, H, coh, var_), input_units=iu, output_units=ou)
        return e, {"format": "MAT FRF", "variables": {k: names[k] for k in ("freq", "frf", "coherence", "variance")
                                                      if _has(v, names, k)}}
    u = _get(src, v, names, "input")
    y = _get(src, v, names, "output")
    if u.size != y.size:
        raise SweepFileError(f"{src}: {names['input']!r} has {u.size} samples but {names['output']!r} has {y.size}")
    if _has(v, names, "fs"):
        fs = float(_get(src, v, names, "fs", scalar=True))
        fs_from = f"variable {names['fs']!r}"
    elif fs_hz is not None:
        fs, fs_from = float(fs_hz), Worded("{identify.fs_hz}")
    else:
        raise SweepFileError.on(None, f"{src}: no sampling-rate variable {names['fs']!r}; name it with {{var}} fs=NAME or pass "
                                       "{fs_hz} HZ")
    if not np.isfinite(fs) or fs <= 0:
        raise SweepFileError(f"{src}: sampling rate {fs!r} is not a positive number of Hz")
    kw: dict[str, Any] = {}
    if excitation == "stepped-sine":
        if steps is not None:
            table = read_step_table(steps, fs, u.size)
        elif _has(v, names, "steps"):
            t = _get(src, v, names, "steps", matrix=True)
            table = check_steps(src, (t[:, 0], t[:, 1], t[:, 2]), fs, u.size)
        else:
            raise SweepFileError.on(None, f"{src}: {{excitation}} stepped-sine needs a step table: a variable "
                                           f"{names['steps']!r} (N x 3: freq Hz, start, stop) or {{steps}} steps.csv")
        kw = dict(zip(("step_freq", "step_start", "step_stop"), table))
    e = Experiment(experiment, fs, excitation, input=u, output=y, input_units=iu, output_units=ou, **kw)
    return e, {"format": "MAT time series", "fs_from": fs_from,
               "variables": {k: names[k] for k in ("input", "output", "fs", "steps") if _has(v, names, k)}}


def write_mat73(path: str | Path, variables: dict[str, np.ndarray]) -> None:
    """Write ``variables`` as a MAT v7.3 file the way MATLAB does (tests, docs): HDF5 with a 512-byte
    header block, arrays stored transposed, complex as a ``real``/``imag`` compound."""
    with h5py.File(path, "w", userblock_size=512) as f:
        for k, v in variables.items():
            a = np.atleast_2d(np.asarray(v))
            if np.iscomplexobj(a):
                dt = np.dtype([("real", "f8"), ("imag", "f8")])
                c = np.empty(a.T.shape, dt)
                c["real"], c["imag"] = a.T.real, a.T.imag
                f[k] = c
            else:
                f[k] = a.T
    with open(path, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Tue Dec 15 2026 HDF5 schema 1.00 .".ljust(116))
