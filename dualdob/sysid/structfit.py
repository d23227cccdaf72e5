"""Weighted maximum-likelihood fit of a :class:`~dualdob.sysid.structures.Structure`, with its
intervals and Cramér–Rao bound (the noise model and the covariance of :mod:`dualdob.sysid.wls`).

Procedure: the starts of :func:`~dualdob.sysid.structures.start_points` (Sanathanan–Koerner
fit of the same orders, factored; for ``modes`` also the peaks and dips of ``|H|``), each refined
by :func:`~dualdob.sysid.wls.weighted_fit`; the smallest ``chi2`` is kept. Identifiability: a
frequency of a ``modes`` fit whose relative standard deviation exceeds ``max_rel_sd`` raises
:class:`IdentificationError` (the data do not show that mode); a damping, lag or dead time past it
keeps its estimate with a note and a warning. ``rational`` coefficients are reported as they are
(a coefficient near 0 is legitimate), with the largest relative sd in the quality record.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from typing import Any

import numpy as np

from dualdob.modelfile import FittedModel

from .errors import IdentificationError, warn_user
from .fit import clean_json, fit_quality, frf_used, make_param, select_lines, velocity_to_position
from .structures import (
    Structure,
    bounds,
    jacobian,
    rational_from_params,
    response,
    start_points,
    structure_form,
    structure_names,
    structure_units,
)
from .wls import WLSResult, fisher_covariance, stacked, weighted_fit

__all__ = ["fit_structure", "crb_structure", "physical_params"]


def physical_params(st: Structure, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Physical parameters of ``q`` (the fit's internal vector) and the diagonal map ``dp/dq``.

    Only ``rational`` coefficients differ: ``b_k = b'_k w_ref^(NP-k)``, ``a_k = a'_k w_ref^(NP-k)``.
    """
    d = np.ones(q.size)
    if st.kind == "rational":
        nb = st.n_zeros + 1
        d[:nb] = st.w_ref ** (st.n_poles - np.arange(nb))
        d[nb:nb + st.n_poles] = st.w_ref ** (st.n_poles - np.arange(st.n_poles))
    return q * d, d


def fit_structure(frf: Any, st: Structure, *, band_hz: tuple[float, float] | None = None,
                  sampling_hz: float | None = None, known_delay_s: float = 0.0, what: str = "Ga fit",
                  gain_unit: str = "rad/s^2/V", min_lines: int = 8, max_rel_sd: float = 0.5,
                  from_velocity: bool = False) -> FittedModel:
    """Fit the structure ``st`` to a measured FRF by weighted least squares (maximum likelihood).

    Parameters
    ----------
    frf : FRFEstimate or FRFData
        Measured response with per-line variance (relative weights when it has none).
    st : Structure
        From :func:`~dualdob.sysid.structures.parse_structure`.
    band_hz : (float, float), optional
        Fit band [Hz].
    sampling_hz : float, optional
        Fit the zero-order-hold sampled response at this rate [Hz].
    known_delay_s : float
        Dead time [s] divided out of the data first (not part of the model).
    what : str
        Name in messages (``"Ga fit"``, ``"Gp fit"``).
    gain_unit : str
        Unit of the response (for the parameters' units).
    min_lines, max_rel_sd : see :func:`dualdob.sysid.fit.fit_ga`.
    from_velocity : bool
        The data are the velocity object ``w/v``: the lines are divided by ``j w`` (``Gp~ =
        (w/v)/s``; give ``st`` with ``integrator=True`` for a ``rational`` fit of ``w/v``).

    Returns
    -------
    FittedModel
        ``params`` by :func:`~dualdob.sysid.structures.structure_names` with units and 95 %
        intervals, ``covariance`` of the same, ``quality["ga_form"]`` (or ``gp_form``) the spec.

    Raises
    ------
    IdentificationError
        Fewer lines than ``min_lines`` or than the structure needs (``2 L > n_params``), every start failing, or a mode
        frequency that the data do not identify.

    Examples
    --------
    >>> import numpy as np
    >>> from dualdob.sweepfile import FRFData
    >>> from dualdob.sysid.structures import parse_structure, response
    >>> st = parse_structure("modes:1")
    >>> f = np.geomspace(1, 100, 60); p = np.array([50.0, 2 * np.pi * 20, 0.05, 2 * np.pi * 35, 0.04])
    >>> m = fit_structure(FRFData(f, response(st, p, 2 * np.pi * f), None, np.full(60, 1e-12)), st)
    >>> round(m.params["wz1"].value / (2 * np.pi), 6), round(m.params["wp1"].value / (2 * np.pi), 6)
    (20.0, 35.0)
    """
    src = velocity_to_position(frf) if from_velocity else frf
    n_p = st.n_params
    # each line gives two real values: n_p parameters need 2 L > n_p
    L = select_lines(src, band_hz, what=what, min_lines=max(min_lines, n_p // 2 + 1), structure=st.spec)
    f = L.freq_hz
    w = 2 * np.pi * f
    if st.kind == "rational":
        st = replace(st, w_ref=float(np.sqrt(w[0] * w[-1])))
    H = L.H * np.exp(1j * w * known_delay_s) if known_delay_s else L.H
    v = L.variance
    sd = np.sqrt(v)

    def model(q: np.ndarray) -> np.ndarray:
        return response(st, q, w, sampling_hz)

    def jac(q: np.ndarray) -> np.ndarray:
        return jacobian(st, q, w, sampling_hz)

    best: WLSResult | None = None
    for q0 in start_points(st, w, H, sd, sampling_hz):
        lo, hi = bounds(st, q0)
        try:
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                r = weighted_fit(model, jac, H, v, q0, lower=lo, upper=hi, variance_known=L.variance_known,
                                 max_nfev=400)
        except (np.linalg.LinAlgError, ValueError):
            continue
        if np.isfinite(r.chi2) and (best is None or r.chi2 < best.chi2):
            best = r
    if best is None:
        raise IdentificationError(f"{what}: the weighted fit of {st.spec} failed from every start; check the data's "
                                  "units and band, or choose another structure")
    r = best
    names = structure_names(st)
    units = structure_units(st, gain_unit)
    p, dmap = physical_params(st, r.p)
    cov = r.cov * np.outer(dmap, dmap)
    sds = np.sqrt(np.maximum(np.diag(cov), 0.0))
    notes: dict[str, str] = {}
    for i, n in enumerate(names):
        rel = sds[i] / abs(p[i]) if p[i] != 0 else np.inf
        if st.kind != "modes" or (np.isfinite(rel) and rel <= max_rel_sd):
            continue
        if n[0] == "w":
            raise IdentificationError(f"{what}: {n} of {st.spec} is not identifiable from these lines "
                                      f"({p[i]:.4g} +- {sds[i]:.2g} rad/s); the data do not show that mode: "
                                      "choose fewer modes or measure more lines around it")
        msg = (f"{what}: {n} of {st.spec} is poorly determined by these lines ({p[i]:.3g} +- {sds[i]:.2g} "
               f"{units[n]}); its interval is wide")
        warn_user(msg)
        notes[n] = msg
    if r.scaled and L.variance_known:
        warn_user(f"{what}: residual exceeds the stated noise (chi2/dof = {r.chi2 / r.dof:.3g}); "
                  f"intervals widened by {math.sqrt(r.chi2 / r.dof):.3g}x (model error or under-estimated variance)")
    params = {n: make_param(p[i], float(sds[i]), units[n], notes.get(n, "")) for i, n in enumerate(names)}
    G = model(r.p)
    key = "gp_form" if st.integrator else "ga_form"
    quality = {"chi2": r.chi2, "dof": r.dof, "chi2_per_dof": r.chi2 / r.dof, "covariance_scaled": r.scaled,
               "variance_known": L.variance_known, "nfev": r.nfev, "jacobian_condition": r.cond,
               key: st.spec, "n_params": n_p, "known_delay_s": float(known_delay_s),
               "sampling": "none" if sampling_hz is None else f"zoh at {sampling_hz:g} Hz",
               "sampling_hz": None if sampling_hz is None else float(sampling_hz),
               "fit_band_hz": [float(f[0]), float(f[-1])], **fit_quality(f, H, G, v)}
    if st.kind == "rational":
        quality["max_rel_sd"] = float(np.max(sds / np.maximum(np.abs(p), 1e-300)))
        span = [n for i, n in enumerate(names) if abs(p[i]) < 1.96 * sds[i]]
        if span:
            quality["spanning_zero"] = span
            warn_user(f"{what}: {st.spec}: the 95 % intervals of {', '.join(span)} hold 0: the data do not tell them "
                      "from zero (more poles and zeros than the data show, e.g. a near pole-zero cancellation); "
                      "a lower order describes the same response")
    return FittedModel(form=structure_form(st), params=params, tf=rational_from_params(st, r.p),
                       delay_s=float(r.p[-1]) if st.delay else 0.0, covariance=cov, covariance_params=names,
                       frf=frf_used(L), quality=clean_json(quality), lines_used=tuple(float(x) for x in f),
                       lines_excluded=L.excluded)


def crb_structure(st: Structure, p_internal: np.ndarray, freq_hz: np.ndarray, variance: np.ndarray, *,
                  sampling_hz: float | None = None) -> np.ndarray:
    """Cramér–Rao bound of the physical parameters of ``st`` at the internal vector ``p_internal``.

    Same noise model as :mod:`dualdob.sysid.wls`: ``(J^T J)^{-1}`` with ``J`` the Jacobian of the
    stacked residual, mapped to the physical parameters by :func:`physical_params`. For
    ``rational`` structures ``st.w_ref`` must be the one the fit uses (the geometric mean of the
    band's first and last line, in rad/s).
    """
    w = 2 * np.pi * np.asarray(freq_hz, float)
    J = stacked(jacobian(st, np.asarray(p_internal, float), w, sampling_hz), np.sqrt(np.asarray(variance, float) / 2))
    cov = fisher_covariance(J)[0]
    _, d = physical_params(st, np.asarray(p_internal, float))
    return cov * np.outer(d, d)

