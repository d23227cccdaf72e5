r"""Validation of a fitted model on a second data set, as MATLAB's ``compare`` and ``resid`` do.

For each fitted object whose experiment the validation data hold (``Ga`` on ``/acceleration``,
``Gp`` on ``/velocity``):

Fit percentage (``compare``)
    ``fit = 100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` [%] (NRMSE fit). On FRF lines ``y`` is
    the measured complex response and ``y_hat`` the model's at the same lines; on time series
    (when the validation data have them) ``y`` is the measured output and ``y_hat`` the model's
    simulated output for the measured input (zero initial state, zero-order hold at the data's
    rate: :func:`dualdob.sysid.synthetic.zoh_filter`). 100 % is a perfect fit.
Normalised residual per band
    ``z_k = (H_k - G_k) / sqrt(v_k)`` with the line's variance ``v_k``; per log-equal band the
    rms of ``|z_k|`` (about 1 when the model is right and the variances are too). Lines without
    a variance get the relative residual ``|H_k - G_k| / |G_k|`` instead, and say so.
Whiteness and independence (``resid``)
    Time series: the normalised autocorrelation ``r_e(tau)`` of the residual ``e = y - y_hat`` at
    lags 1..M and the cross-correlation ``r_ue(tau)`` of input and residual at lags -M..M. Under
    the hypothesis "white residual, independent of the input" each is asymptotically normal
    with sd ``1/sqrt(N)`` (autocorrelation) and ``sqrt(P/N)``, ``P = sum_k rho_e(k) rho_u(k)``
    (Bartlett's formula; ``rho`` normalised autocorrelations, ``|k| <= 10 M``) for the
    cross-correlation. Reported: the 99 % band ``2.576 sd`` that ``resid`` draws and how many
    lags leave it; the test's verdict is the portmanteau statistic over all lags,
    ``Q = sum_tau (r(tau)/sd)^2 ~ chi2(n_lags)`` (Ljung-Box form; ``2 |r|^2/sd^2`` per lag and
    twice the degrees of freedom for complex residuals), passed when ``p >= 0.01`` (per-lag
    bands alone would fail a white residual one time in five over 25 lags). FRF lines only: the same statistics over the line index of the
    normalised residual ``z`` (adjacent lines should be independent) and of ``z`` against the
    model's unit phasor ``G_k/|G_k|`` (a residual in phase with the model is a gain error).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import scipy.stats

from dualdob.discretize import zoh_frequency_response
from dualdob.lti import Rational
from dualdob.modelfile import FittedModel, ModelFile
from dualdob.sweepfile import Experiment, SweepFile

from .errors import IdentificationError
from .fit import clean_json, velocity_to_position
from .frf import FRFEstimate
from .synthetic import zoh_filter

__all__ = ["validate", "fit_percent", "whiteness", "cross_independence", "Z99"]

Z99 = 2.5758293035489004


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """NRMSE fit of MATLAB ``compare``: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%].

    Examples
    --------
    >>> round(fit_percent(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0])), 6)
    100.0
    """
    y, yhat = np.asarray(y), np.asarray(yhat)
    den = np.linalg.norm(y - y.mean())
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den)) if den > 0 else float("nan")


def _xcorr(a: np.ndarray, b: np.ndarray, maxlag: int) -> np.ndarray:
    """``sum_t a_t conj(b_{t+tau}) / sqrt(sum|a|^2 sum|b|^2)`` for tau = -maxlag..maxlag (FFT)."""
    n = a.size
    m = 1 << int(np.ceil(np.log2(2 * n)))
    c = np.fft.ifft(np.conj(np.fft.fft(a, m)) * np.fft.fft(b, m))
    lags = np.arange(-maxlag, maxlag + 1)
    out = c[lags % m]
    return out / np.sqrt(np.sum(np.abs(a) ** 2) * np.sum(np.abs(b) ** 2))


def _portmanteau(r: np.ndarray, sd: float, complex_: bool) -> dict[str, Any]:
    k = 2.0 if complex_ else 1.0
    Q = float(k * np.sum(np.abs(r) ** 2) / sd**2)
    dof = int(k * r.size)
    p = float(scipy.stats.chi2.sf(Q, dof))
    return {"Q": Q, "dof": dof, "p_value": p, "passed": bool(p >= 0.01)}


def whiteness(e: np.ndarray, maxlag: int) -> dict[str, Any]:
    """Autocorrelation test of ``e`` at lags 1..maxlag (module docstring)."""
    cx = np.iscomplexobj(e)
    e = np.asarray(e) - (0 if cx else np.mean(e))
    r = _xcorr(e, e, maxlag)[maxlag + 1:]
    sd = 1 / np.sqrt(e.size)
    worst = int(np.argmax(np.abs(r)))
    return {"lags": int(maxlag), "n": int(e.size), "bound_99": float(Z99 * sd), "max_abs_r": float(np.abs(r[worst])),
            "worst_lag": worst + 1, "n_outside": int(np.sum(np.abs(r) > Z99 * sd)), **_portmanteau(r, sd, cx),
            "r": [float(v) for v in np.abs(r)]}


def cross_independence(u: np.ndarray, e: np.ndarray, maxlag: int) -> dict[str, Any]:
    """Cross-correlation test of input ``u`` and residual ``e`` at lags -maxlag..maxlag (module docstring)."""
    cx = np.iscomplexobj(e) or np.iscomplexobj(u)
    u = np.asarray(u) - (0 if cx else np.mean(u))
    e = np.asarray(e) - (0 if cx else np.mean(e))
    r = _xcorr(u, e, maxlag)
    K = min(10 * maxlag, e.size - 1)
    re = _xcorr(e, e, K)
    ru = _xcorr(u, u, K)
    P = float(max(np.real(np.sum(re * np.conj(ru))), 1e-12))
    sd = float(np.sqrt(P / e.size))
    worst = int(np.argmax(np.abs(r)))
    return {"lags": int(maxlag), "n": int(e.size), "bound_99": float(Z99 * sd), "bartlett_P": P,
            "max_abs_r": float(np.abs(r[worst])), "worst_lag": worst - maxlag,
            "n_outside": int(np.sum(np.abs(r) > Z99 * sd)), **_portmanteau(r, sd, cx),
            "r": [float(v) for v in np.abs(r)]}


def _bands(f: np.ndarray, z: np.ndarray, rel: bool, nb: int = 4) -> list[dict[str, Any]]:
    edges = np.geomspace(f[0], f[-1] * (1 + 1e-12), nb + 1) if f[-1] > f[0] else np.array([f[0], f[0] * 1.000001])
    out = []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        m = (f >= lo) & ((f < hi) if i < nb - 1 else (f <= hi))
        if m.any():
            out.append({"f_lo_hz": float(f[m][0]), "f_hi_hz": float(f[m][-1]), "n_lines": int(m.sum()),
                        ("rms_rel_residual" if rel else "rms_normalised_residual"): float(np.sqrt(np.mean(np.abs(z[m]) ** 2)))})
    return out


def _model_at(name: str, m: FittedModel, w: np.ndarray, fs: float | None) -> np.ndarray:
    """Model response at the validation lines, through the fit's sampling when it had one."""
    if name == "Ga" and m.quality.get("sampling_hz") and fs:
        return zoh_frequency_response(m.tf, w, float(fs))
    return m.tf.freqresp(w) * np.exp(-1j * w * m.delay_s)


def _time_model(name: str, m: FittedModel) -> Rational:
    """What the time series measure: ``Ga~`` (u -> a) or the velocity object ``s Gp~`` (v -> w)."""
    if name == "Ga":
        return m.tf
    num, den = np.asarray(m.tf.num, float), np.asarray(m.tf.den, float)
    if den[-1] == 0:
        return Rational(num, den[:-1])   # s * K / (s D(s)) = K / D(s)
    return Rational(np.polymul(num, [1.0, 0.0]), den)


def _time_domain(name: str, m: FittedModel, e: Experiment, maxlag: int) -> dict[str, Any]:

    g = _time_model(name, m)
    with np.errstate(all="ignore"):
        yhat = zoh_filter(g, float(e.fs_hz), np.asarray(e.input, float))
    d = int(round(m.delay_s * float(e.fs_hz)))
    if d:
        yhat = np.concatenate([np.zeros(d), yhat[:-d]])
    y = np.asarray(e.output, float)
    res = y - yhat
    return {"fit_percent": fit_percent(y, yhat), "n_samples": int(y.size),
            "delay_samples": d, "whiteness": whiteness(res, maxlag), "independence": cross_independence(
                np.asarray(e.input, float), res, maxlag),
            "definition": "time series: output simulated from the measured input (zero initial state, ZOH at the "
                          "data's fs); residual e = y - y_hat"}


def validate(model: ModelFile, data: SweepFile, frfs: Mapping[str, FRFEstimate], *, maxlag: int = 25,
             source: str = "") -> dict[str, Any]:
    """Validate ``model`` on the data ``data`` (its FRF estimates ``frfs``); module docstring.

    Returns
    -------
    dict
        Per object (``"Ga"``, ``"Gp"``): ``frf`` (fit_percent, bands, whiteness, independence)
        and, when the data hold time series, ``time`` (the same from simulation); plus ``source``.

    Raises
    ------
    IdentificationError
        The validation data hold none of the experiments the model was fitted on.
    """
    pairs = [(n, getattr(model, n), x) for n, x in (("Ga", "acceleration"), ("Gp", "velocity"))
             if getattr(model, n) is not None]
    usable = [(n, m, x) for n, m, x in pairs if x in frfs]
    if not usable:
        fitted = ", ".join(x for _, _, x in pairs)
        held = ", ".join(frfs) or "nothing"
        raise IdentificationError.on(None, f"{{validate}} {source}: the validation data hold {held}, but the model was fitted "
                                            f"on {fitted}; validate on data of the same experiment (or pass {{experiment}})")
    out: dict[str, Any] = {"source": source, "maxlag": maxlag}
    for name, m, exp in usable:
        E = frfs[exp]
        fr = (velocity_to_position(E) if name == "Gp" else E).to_frfdata()
        f = np.asarray(fr.freq_hz, float)
        w = 2 * np.pi * f
        H = np.asarray(fr.H, complex)
        e = data.experiments.get(exp)
        G = _model_at(name, m, w, None if e is None else e.fs_hz)
        rel = fr.variance is None
        z = (H - G) / (np.abs(G) if rel else np.sqrt(np.maximum(np.asarray(fr.variance, float), 1e-300)))
        lag = max(1, min(10, f.size // 4))
        doc: dict[str, Any] = {
            "experiment": exp, "n_lines": int(f.size), "band_hz": [float(f[0]), float(f[-1])],
            "fit_percent": fit_percent(H, G), "bands": _bands(f, z, rel),
            "residual": "relative |H - G|/|G| (the data carry no variance)" if rel else "normalised (H - G)/sqrt(var)",
            "chi2_per_line": None if rel else float(np.mean(np.abs(z) ** 2)),
            "whiteness": whiteness(z, lag), "independence": cross_independence(G / np.abs(G), z, lag),
            "definition": "FRF lines: fit = 100 (1 - ||H - G|| / ||H - mean H||); whiteness over the line index of the "
                          "residual; independence of the residual from the model's phasor G/|G|"}
        if e is not None and e.input is not None and e.output is not None and e.fs_hz:
            doc["time"] = _time_domain(name, m, e, maxlag)
        out[name] = doc
    return clean_json(out)
