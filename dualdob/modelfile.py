"""The identified-model file: JSON schema ``dualdob.model``, version 1.

Written by ``dualdob identify``, read by ``dualdob tune``. Layout::

    {"schema": "dualdob.model", "version": 1,
     "source": "sweep.h5", "created_by": "dualdob 0.1.0",
     "Ga": {"form": "Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))",
            "params": {"Ka": {"value": 0.002, "unit": "rad/s^2/V", "ci95": [lo, hi]},
                       "wn": {..., "unit": "rad/s"}, "xi": {..., "unit": "1"}, "Ta": {..., "unit": "s"}},
            "num": [...], "den": [...],                  # descending powers of s
            "delay_s": 0.0,                               # fitted dead time [s] (0 unless fitted)
            "covariance": {"params": ["Ka", "wn", "xi", "Ta"], "matrix": [[...], ...]},
            "quality": {...},                             # fit quality per band, free-form
            "lines_used": [f_hz, ...],
            "lines_excluded": [{"freq_hz": f, "reason": "low coherence 0.41"}, ...],
            "frf": {"freq_hz": [...], "re": [...], "im": [...], "variance": [...] | null,
                    "coherence": [...] | null}},
     "Gp": {... same, params T1, T2 [s] (+ K, delay) ...},
     "platform": {"name": "reference", "controllers_hash": "b686c890fc43e8aa", "file": "..."},
     "diagnostics": {...}}                                # free-form (warnings, cross-checks)

Either of ``Ga`` and ``Gp`` may be absent (a file from one experiment only). ``platform`` names
the platform the rig ran with when it was measured and a hash of its controllers Ca, Cv, Cp
(:func:`dualdob.platform.controllers_hash`): the velocity experiment runs through them, so a
model is only valid with the same controllers. Files written before it was recorded have no
``platform`` and still load (``ModelFile.platform`` is then ``None``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from . import __version__
from .atomic import write_json_atomic
from .errors import ModelFileError, reworded
from .jsondoc import read_versioned_json
from .lti import Rational, parse_rational
from .platform import controllers_hash
from .sweepfile import FRFData

__all__ = ["MODEL_SCHEMA", "MODEL_VERSION", "Param", "FittedModel", "ModelFile", "load_model", "write_model",
           "platform_stamp", "check_params", "PARAM_POLE_RTOL", "PARAM_GAIN_RTOL", "COV_RTOL"]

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

    @property
    def dead_time_s(self) -> float:
        """The object's whole dead time [s]: the fitted ``delay_s`` plus a known delay the fit divided
        out of the data first (``quality["known_delay_s"]``); what the plant has beyond ``tf``.

        Examples
        --------
        >>> from dualdob.lti import Rational
        >>> FittedModel("k", {}, Rational([1.0], [1.0]), delay_s=0.25, quality={"known_delay_s": 0.5}).dead_time_s
        0.75
        """
        known = self.quality.get("known_delay_s", 0.0) if isinstance(self.quality, Mapping) else 0.0
        return float(self.delay_s) + float(known or 0.0)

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
    """A ``model.json``: the fitted ``Ga`` and/or ``Gp``, free-form diagnostics, and the platform
    the rig was measured with (:func:`platform_stamp`; ``None`` in files written without it)."""

    Ga: FittedModel | None
    Gp: FittedModel | None
    source: str = ""
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    path: str = ""
    platform: Mapping[str, str] | None = None


def platform_stamp(platform: Any) -> dict[str, str]:
    """``{"name", "controllers_hash", "file"}`` of a :class:`~dualdob.platform.Platform`, the
    ``platform`` entry of a model file.

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> sorted(platform_stamp(load_platform()))
    ['controllers_hash', 'file', 'name']
    """
    return {"name": str(platform.name), "controllers_hash": controllers_hash(platform), "file": str(platform.source)}


def write_model(path: str | Path, model: ModelFile, name: Callable[[str], str | None] | None = None) -> None:
    """Write ``model`` as ``model.json`` atomically.

    Parameters
    ----------
    path : path-like
    model : ModelFile
    name : callable, optional
        ``field -> flag``: its worded texts (diagnostics, notes, reasons: :class:`dualdob.errors.Worded`)
        call each option so (the command that writes the file passes its flags); default: by the
        field, the API's reading.
    """

    doc: dict[str, Any] = {"schema": MODEL_SCHEMA, "version": MODEL_VERSION, "source": model.source,
                           "created_by": f"dualdob {__version__}"}
    for key in ("Ga", "Gp"):
        m = getattr(model, key)
        if m is not None:
            doc[key] = m.to_json()
    if model.platform is not None:
        doc["platform"] = dict(model.platform)
    doc["diagnostics"] = dict(model.diagnostics)
    write_json_atomic(path, doc if name is None else reworded(doc, name))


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


#: Relative distance within which a pole named by ``params`` counts as a pole of num/den. Both
#: are written from the same floats, so they agree to rounding (1e-15) except where poles
#: coincide: a double pole (T1 = T2, the reference velocity loop) moves by sqrt(eps) ~ 1.5e-8
#: relative under rounding of the coefficients; 1e-6 is 60x that.
PARAM_POLE_RTOL = 1e-6
#: Relative tolerance of the gains ``Ka``, ``K`` against num/den (computed exactly from the
#: same coefficients; 1e-9 leaves six orders of magnitude over rounding).
PARAM_GAIN_RTOL = 1e-9


def check_params(tf: Rational, values: Mapping[str, float], delay_s: float, where: str) -> None:
    """Refuse ``params`` that describe another model than ``tf``.

    ``params`` are what a reader of the file sees (and what the fleet's statistics use); ``num``
    and ``den`` are what the tuner designs on. The parameters of the documented forms name poles
    and gains of the transfer function: a resonance ``wn, xi`` (or ``wv, xv``) the roots of
    ``s^2/wn^2 + 2 xi s/wn + 1``, a time constant ``Ta``, ``T1``, ``T2`` the pole ``-1/T``, ``Ka``
    the low-frequency asymptote ``Ka s^2`` of ``Ga~``, ``K`` that of ``K/s`` of ``Gp~``, ``delay``
    the ``delay_s`` field. Parameters of other names are not checked.

    Raises
    ------
    ModelFileError
        A named pole that num/den does not have, or a gain or delay that differs.

    Examples
    --------
    >>> g = Rational([0.002, 0, 0], np.polymul([1 / 41.5**2, 2 * 0.35 / 41.5, 1], [0.00035, 1]))
    >>> check_params(g, {"Ka": 0.002, "wn": 41.5, "xi": 0.35, "Ta": 0.00035}, 0.0, "Ga")
    >>> try:
    ...     check_params(g, {"wn": 41.5, "xi": -0.35}, 0.0, "Ga")
    ... except ModelFileError as exc:
    ...     print(str(exc)[:67])
    Ga.params: wn = 41.5 rad/s, xi = -0.35 give a pole at 14.53+-38.88j
    """
    poles = tf.poles()
    named: list[tuple[str, complex]] = []
    for wk, xk in (("wn", "xi"), ("wv", "xv")):
        if wk in values and xk in values:
            w, x = values[wk], values[xk]
            if not w > 0:
                raise ModelFileError(f"{where}.params.{wk} = {w:g}: a natural frequency must be > 0 rad/s; "
                                     "run 'dualdob identify' again or correct it")
            what = f"{wk} = {w:.6g} rad/s, {xk} = {x:.6g}"
            named += [(what, complex(r)) for r in np.roots([1 / w**2, 2 * x / w, 1.0])]
    for k in ("Ta", "T1", "T2"):
        if values.get(k, 0.0) != 0.0:
            named.append((f"{k} = {values[k]:.6g} s", complex(-1.0 / values[k])))
    for what, r in named:
        gap = float(np.min(np.abs(poles - r))) if poles.size else math.inf
        if gap > PARAM_POLE_RTOL * abs(r):
            have = ", ".join(f"{z:.4g}" for z in poles) or "none"
            at = f"{r.real:.4g}+-{abs(r.imag):.4g}j" if r.imag else f"{r.real:.4g}"
            raise ModelFileError(
                f"{where}.params: {what} give a pole at {at} rad/s, which num/den does not "
                f"have (its poles: {have} rad/s); params and num/den describe different models: run "
                "'dualdob identify' again, or make params and num/den agree")
    num, den = np.asarray(tf.num, float), np.asarray(tf.den, float)
    gains = []
    if "Ka" in values and num.size >= 3 and not np.any(num[-2:]) and den[-1] != 0:
        gains.append(("Ka", num[-3] / den[-1], "rad/s^2/V"))
    if "K" in values and den.size >= 2 and den[-1] == 0 and den[-2] != 0:
        gains.append(("K", num[-1] / den[-2], "1"))
    for k, g, unit in gains:
        if abs(values[k] - g) > PARAM_GAIN_RTOL * max(abs(g), abs(values[k])):
            raise ModelFileError(f"{where}.params.{k} = {values[k]:.6g} {unit}, but num/den has {k} = {g:.6g}; params "
                                 "and num/den describe different models: run 'dualdob identify' again, or make them agree")
    if "delay" in values and abs(values["delay"] - delay_s) > 1e-12 + PARAM_GAIN_RTOL * abs(delay_s):
        raise ModelFileError(f"{where}.params.delay = {values['delay']:.6g} s, but delay_s = {delay_s:.6g} s; "
                             "make them agree (delay_s is the dead time the tuner uses)")


#: A covariance counts as symmetric when ``|C - C^T| <= COV_RTOL max|C|``, and as positive
#: semi-definite when the smallest eigenvalue of its correlation matrix (unit diagonal, so
#: scale-free across parameters from 1e-12 to 1e+4) is ``>= -COV_RTOL``. A covariance written
#: from double-precision floats (``dualdob identify``) meets both to ~1e-15; 1e-8 leaves room
#: for a file rounded to 9 significant digits.
COV_RTOL = 1e-8


def _parse_covariance(cov: Any, params: Mapping[str, Param], where: str) -> tuple[np.ndarray | None, tuple[str, ...]]:
    """The covariance matrix and its parameter names, or ``(None, ())``; refuses a malformed one."""
    if cov is None:
        return None, ()
    fix = "re-run 'dualdob identify', or remove the covariance entry to tune with the fixed robust box"
    if not isinstance(cov, dict):
        raise ModelFileError(f"{where}.covariance: expected {{'params': [...], 'matrix': [[...], ...]}}; {fix}")
    raw = cov.get("params", [])
    if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
        raise ModelFileError(f"{where}.covariance.params: expected a list of parameter names; {fix}")
    cpar = tuple(raw)
    missing = [n for n in cpar if n not in params]
    if missing:
        raise ModelFileError(f"{where}.covariance.params names {missing[0]!r}, which {where}.params does not have; {fix}")
    try:
        cmat = np.array(cov.get("matrix"), dtype=float)
    except (TypeError, ValueError):
        raise ModelFileError(f"{where}.covariance.matrix: expected a square list of lists of numbers; {fix}") from None
    if cmat.shape != (len(cpar), len(cpar)):
        raise ModelFileError(f"{where}.covariance: matrix of shape {cmat.shape} for {len(cpar)} params "
                             f"(expected {len(cpar)} x {len(cpar)}); {fix}")
    if not np.all(np.isfinite(cmat)):
        raise ModelFileError(f"{where}.covariance.matrix: non-finite value; {fix}")
    if cmat.size == 0:
        return None, ()
    big = float(np.max(np.abs(cmat)))
    if float(np.max(np.abs(cmat - cmat.T))) > COV_RTOL * big:
        raise ModelFileError(f"{where}.covariance.matrix is not symmetric; {fix}")
    d = np.diag(cmat)
    if np.any(d < 0):
        k = int(np.argmin(d))
        raise ModelFileError(f"{where}.covariance is not positive semi-definite: the variance of {cpar[k]} is "
                             f"{d[k]:.4g} < 0; {fix}")
    sd = np.where(d > 0, np.sqrt(np.where(d > 0, d, 1.0)), 1.0)
    lam = np.linalg.eigvalsh(cmat / np.outer(sd, sd))
    if lam[0] < -COV_RTOL:
        raise ModelFileError(f"{where}.covariance is not positive semi-definite: its correlation matrix has the "
                             f"eigenvalue {lam[0]:.4g} < 0; {fix}")
    return cmat, cpar


def _check_lines_in_fit_band(frf: FRFData, quality: Mapping[str, Any], where: str) -> None:
    """Refuse measured lines outside the band the model was fitted over (``quality.fit_band_hz``)."""
    band = quality.get("fit_band_hz")
    if not (isinstance(band, list) and len(band) == 2 and all(isinstance(v, (int, float)) for v in band)):
        return
    lo, hi = float(band[0]), float(band[1])
    out = frf.freq_hz[(frf.freq_hz < lo * (1 - 1e-9)) | (frf.freq_hz > hi * (1 + 1e-9))]
    if out.size:
        raise ModelFileError(f"{where}.frf: {out.size} line(s) (first at {out[0]:g} Hz) lie outside the band of the "
                             f"fit {lo:g}-{hi:g} Hz (quality.fit_band_hz), where the model says nothing about them; "
                             "remove those lines, or re-run 'dualdob identify' with a band that covers them")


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
    check_params(tf, {k: p.value for k, p in params.items()}, float(delay), where)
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
    cmat, cpar = _parse_covariance(obj.get("covariance"), params, where)
    quality = obj.get("quality", {}) if isinstance(obj.get("quality", {}), dict) else {}
    if frf is not None:
        _check_lines_in_fit_band(frf, quality, where)
    return FittedModel(
        form=str(obj.get("form", "")), params=params, tf=tf, delay_s=float(delay),
        covariance=cmat, covariance_params=cpar, frf=frf,
        quality=quality,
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
                              what="model file", missing_hint="run 'dualdob identify sweep.h5' to write one, or give the "
                              "path of an existing model.json")
    ga = _parse_model(doc["Ga"], f"{src}: Ga") if doc.get("Ga") is not None else None
    gp = _parse_model(doc["Gp"], f"{src}: Gp") if doc.get("Gp") is not None else None
    if ga is None and gp is None:
        raise ModelFileError(f"{src}: holds neither a Ga nor a Gp model")
    diag = doc.get("diagnostics", {})
    stamp = doc.get("platform")
    if stamp is not None and not (isinstance(stamp, dict) and all(isinstance(stamp.get(k), str) for k in ("name", "controllers_hash"))):
        raise ModelFileError(f"{src}: platform: expected {{'name': ..., 'controllers_hash': ...}} (strings); "
                             "re-run 'dualdob identify' or remove the entry")
    return ModelFile(Ga=ga, Gp=gp, source=str(doc.get("source", "")), diagnostics=diag if isinstance(diag, dict) else {},
                     path=src, platform=None if stamp is None else {k: str(v) for k, v in stamp.items()})
