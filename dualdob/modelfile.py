"""The identified-model file: JSON schema ``dualdob.model``, version 1.

Written by ``dualdob identify``, read by ``dualdob tune``. Layout::

    {"schema": "dualdob.model", "version": 1,
     "source": "sweep.h5", "created_by": "dualdob 0.1.0",
     "Ga": {"form": "Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))",
            "params": {"Ka": {"value": 0.002, "unit": "rad/s^2/V", "ci95": [lo, hi]},
                       "wn": {..., "unit": "rad/s"}, "xi": {..., "unit": "1"}, "Ta": {..., "unit": "s"}},
            "num": [...], "den": [...],                  # descending powers of s
            "delay_s": 0.0,                               # fitted dead time (Gp only, when fitted)
            "covariance": {"params": ["Ka", "wn", "xi", "Ta"], "matrix": [[...], ...]},
            "quality": {...},                             # fit quality per band, free-form
            "lines_used": [f_hz, ...],
            "lines_excluded": [{"freq_hz": f, "reason": "low coherence 0.41"}, ...],
            "frf": {"freq_hz": [...], "re": [...], "im": [...], "variance": [...] | null,
                    "coherence": [...] | null}},
     "Gp": {... same, params T1, T2 [s] (+ K, delay) ...},
     "diagnostics": {...}}                                # free-form (warnings, cross-checks)

Either of ``Ga`` and ``Gp`` may be absent (a file from one experiment only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import __version__
from .atomic import write_json_atomic
from .errors import ModelFileError
from .jsondoc import read_versioned_json
from .lti import Rational, parse_rational
from .sweepfile import FRFData

__all__ = ["MODEL_SCHEMA", "MODEL_VERSION", "Param", "FittedModel", "ModelFile", "load_model", "write_model"]

MODEL_SCHEMA = "dualdob.model"
MODEL_VERSION = 1


@dataclass(frozen=True)
class Param:
    """A physical parameter with its unit and 95 % confidence interval (``None`` if fixed)."""

    value: float
    unit: str
    ci95: tuple[float, float] | None = None
    note: str = ""


@dataclass(frozen=True)
class FittedModel:
    """One fitted object (``Ga`` or ``Gp``).

    Attributes
    ----------
    form : str
        The parametric form, in words.
    params : dict of str to Param
    tf : Rational
        The fitted transfer function (without the dead time).
    delay_s : float
        Fitted dead time [s] (0 when not fitted).
    covariance : ndarray or None
        Covariance of ``covariance_params``.
    covariance_params : list of str
    frf : FRFData or None
        The measured FRF the fit used (lines used only).
    quality, extra : dict
        Fit quality per band; any further items of the file.
    lines_used : list of float
        Frequencies [Hz] used.
    lines_excluded : list of dict
        ``{"freq_hz": f, "reason": text}``.
    """

    form: str
    params: Mapping[str, Param]
    tf: Rational
    delay_s: float = 0.0
    covariance: np.ndarray | None = None
    covariance_params: tuple[str, ...] = ()
    frf: FRFData | None = None
    quality: Mapping[str, Any] = field(default_factory=dict)
    lines_used: tuple[float, ...] = ()
    lines_excluded: tuple[Mapping[str, Any], ...] = ()

    def to_json(self) -> dict[str, Any]:
        def fl(x: Any) -> Any:
            return None if x is None else [float(v) for v in np.asarray(x).ravel()]
        out: dict[str, Any] = {
            "form": self.form,
            "params": {k: {"value": float(p.value), "unit": p.unit,
                           "ci95": None if p.ci95 is None else [float(p.ci95[0]), float(p.ci95[1])],
                           **({"note": p.note} if p.note else {})} for k, p in self.params.items()},
            **self.tf.to_dict(),
            "delay_s": float(self.delay_s),
            "covariance": None if self.covariance is None else {
                "params": list(self.covariance_params),
                "matrix": np.asarray(self.covariance, float).tolist()},
            "quality": dict(self.quality),
            "lines_used": [float(f) for f in self.lines_used],
            "lines_excluded": [dict(e) for e in self.lines_excluded],
            "frf": None,
        }
        if self.frf is not None:
            out["frf"] = {"freq_hz": fl(self.frf.freq_hz), "re": fl(self.frf.H.real), "im": fl(self.frf.H.imag),
                          "variance": fl(self.frf.variance), "coherence": fl(self.frf.coherence)}
        return out


@dataclass(frozen=True)
class ModelFile:
    """A ``model.json``: the fitted ``Ga`` and/or ``Gp`` and free-form diagnostics."""

    Ga: FittedModel | None
    Gp: FittedModel | None
    source: str = ""
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    path: str = ""


def write_model(path: str | Path, model: ModelFile) -> None:
    """Write ``model`` as ``model.json`` atomically."""

    doc: dict[str, Any] = {"schema": MODEL_SCHEMA, "version": MODEL_VERSION, "source": model.source,
                           "created_by": f"dualdob {__version__}"}
    for name in ("Ga", "Gp"):
        m = getattr(model, name)
        if m is not None:
            doc[name] = m.to_json()
    doc["diagnostics"] = dict(model.diagnostics)
    write_json_atomic(path, doc)


def _floats(obj: Any, where: str, n: int | None = None, *, allow_none: bool = False) -> np.ndarray | None:
    if obj is None and allow_none:
        return None
    if not isinstance(obj, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in obj):
        raise ModelFileError(f"{where}: expected a list of numbers")
    arr = np.array(obj, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ModelFileError(f"{where}: non-finite value")
    if n is not None and arr.size != n:
        raise ModelFileError(f"{where}: expected {n} values, got {arr.size}")
    return arr


def _parse_model(obj: Any, where: str) -> FittedModel:
    if not isinstance(obj, dict):
        raise ModelFileError(f"{where}: expected an object")
    try:
        tf = parse_rational(obj, where=where)
    except ValueError as exc:
        raise ModelFileError(str(exc)) from None
    params: dict[str, Param] = {}
    raw = obj.get("params", {})
    if not isinstance(raw, dict):
        raise ModelFileError(f"{where}.params: expected an object")
    for k, p in raw.items():
        if not isinstance(p, dict) or "value" not in p:
            raise ModelFileError(f"{where}.params.{k}: expected {{'value': ..., 'unit': ..., 'ci95': [lo, hi]}}")
        v = p["value"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ModelFileError(f"{where}.params.{k}.value: expected a finite number, got {v!r}")
        ci = p.get("ci95")
        ci_t = None
        if ci is not None:
            arr = _floats(ci, f"{where}.params.{k}.ci95", 2)
            ci_t = (float(arr[0]), float(arr[1]))
        params[k] = Param(float(v), str(p.get("unit", "")), ci_t, str(p.get("note", "")))
    delay = obj.get("delay_s", 0.0) or 0.0
    if isinstance(delay, bool) or not isinstance(delay, (int, float)) or not math.isfinite(delay) or delay < 0:
        raise ModelFileError(f"{where}.delay_s: expected a non-negative number of seconds")
    frf = None
    fj = obj.get("frf")
    if fj is not None:
        if not isinstance(fj, dict):
            raise ModelFileError(f"{where}.frf: expected an object")
        fr = _floats(fj.get("freq_hz"), f"{where}.frf.freq_hz")
        re = _floats(fj.get("re"), f"{where}.frf.re", fr.size)
        im = _floats(fj.get("im"), f"{where}.frf.im", fr.size)
        var = _floats(fj.get("variance"), f"{where}.frf.variance", fr.size, allow_none=True)
        coh = _floats(fj.get("coherence"), f"{where}.frf.coherence", fr.size, allow_none=True)
        if np.any(fr <= 0):
            raise ModelFileError(f"{where}.frf.freq_hz: frequencies must be positive (Hz)")
        frf = FRFData(fr, re + 1j * im, coh, var)
    cov = obj.get("covariance")
    cmat, cpar = None, ()
    if isinstance(cov, dict):
        cpar = tuple(str(x) for x in cov.get("params", []))
        try:
            cmat = np.array(cov.get("matrix"), dtype=float)
        except (TypeError, ValueError):
            raise ModelFileError(f"{where}.covariance.matrix: expected a square list of lists of numbers") from None
        if cmat.shape != (len(cpar), len(cpar)):
            raise ModelFileError(f"{where}.covariance: matrix shape {cmat.shape} does not match {len(cpar)} params")
    return FittedModel(
        form=str(obj.get("form", "")), params=params, tf=tf, delay_s=float(delay),
        covariance=cmat, covariance_params=cpar, frf=frf,
        quality=obj.get("quality", {}) if isinstance(obj.get("quality", {}), dict) else {},
        lines_used=tuple(float(x) for x in obj.get("lines_used", []) if isinstance(x, (int, float))),
        lines_excluded=tuple(e for e in obj.get("lines_excluded", []) if isinstance(e, dict)),
    )


def load_model(path: str | Path) -> ModelFile:
    """Read and validate a ``model.json``.

    Raises
    ------
    ModelFileError
        Missing file, invalid JSON, another schema or version, malformed model.
    """
    src = str(path)
    doc = read_versioned_json(path, schema=MODEL_SCHEMA, version=MODEL_VERSION, error=ModelFileError,
                              what="model file", missing_hint="run 'dualdob identify sweep.h5' first or pass --model")
    ga = _parse_model(doc["Ga"], f"{src}: Ga") if doc.get("Ga") is not None else None
    gp = _parse_model(doc["Gp"], f"{src}: Gp") if doc.get("Gp") is not None else None
    if ga is None and gp is None:
        raise ModelFileError(f"{src}: holds neither a Ga nor a Gp model")
    diag = doc.get("diagnostics", {})
    return ModelFile(Ga=ga, Gp=gp, source=str(doc.get("source", "")), diagnostics=diag if isinstance(diag, dict) else {}, path=src)
