"""Fits of ``Ga~`` and ``Gp~`` in the paper's forms to a measured FRF, with uncertainty.

Procedure (both forms):

1. Linear start, Sanathanan–Koerner: with ``G = N/D`` and ``D(0) = 1``, the Levy equation
   ``N(j w_k) - H_k (D(j w_k) - 1) = H_k`` is linear in the coefficients; it is solved by
   weighted linear least squares (real and imaginary parts stacked, columns scaled) with the
   weight ``1 / (sd_k |D_prev(j w_k)|)``, repeated until the coefficients settle (the SK
   iteration removes Levy's ``|D|`` bias).
2. The coefficients are factored into the physical parameters and refined by weighted
   nonlinear least squares on the complex residual (:mod:`dualdob.sysid.wls`), i.e. the
   maximum-likelihood estimate for circular Gaussian per-line errors of known variance.
3. Covariance ``(J^T J)^{-1}`` (the inverse Fisher information at the estimate), 95 %
   intervals ``value +- 1.96 sd``.
4. Identifiability: a parameter whose relative standard deviation exceeds
   ``max_rel_sd`` (default 0.5: the 95 % interval would include 0), or that hits its bound,
   is refused: ``Ta`` and the dead time are then fixed (to 0 or the value given) with the
   reason in the parameter's ``note`` and in the warnings; an unresolved ``xi`` (a resonance
   narrower than the line spacing) keeps its estimate but only a one-sided interval
   ``[0, upper 95 % bound]``, with a note and a warning; ``Ka`` and ``wn`` cannot be fixed and
   raise :class:`IdentificationError`. ``Ta`` is also fixed when the band stops below
   ``ta_band_ratio`` (0.05) of its corner ``1/(2 pi Ta)``, whatever its interval says.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import scipy.signal

from dualdob.errors import Worded
from dualdob.lti import Rational
from dualdob.modelfile import FittedModel, Param
from dualdob.sweepfile import FRFData

from .errors import IdentificationError, warn_user
from .forms import (
    GA_FORM,
    GA_PARAMS,
    GA_UNITS,
    GP_FORM,
    ga_from_rational,
    ga_jacobian,
    ga_jacobian_zoh,
    ga_rational,
    ga_response,
    ga_response_zoh,
    gp_jacobian,
    gp_rational,
    gp_response,
)
from .wls import WLSResult, fisher_covariance, stacked, weighted_fit

__all__ = ["fit_ga", "fit_gp", "crb_ga", "crb_gp", "FitLines", "select_lines", "velocity_to_position", "frf_used", "make_param",
           "fit_quality", "sk_fit", "clean_json"]

Z95 = 1.959963984540054


@dataclass(frozen=True)
class FitLines:
    """Lines chosen for a fit."""

    freq_hz: np.ndarray
    H: np.ndarray
    variance: np.ndarray
    coherence: np.ndarray | None
    variance_known: bool
    excluded: tuple[dict[str, Any], ...]


def _as_frf(frf: Any) -> tuple[FRFData, tuple[dict[str, Any], ...]]:
    excluded = tuple(dict(e) for e in getattr(frf, "excluded", ()) or ())
    if hasattr(frf, "to_frfdata"):
        frf = frf.to_frfdata()
    if not isinstance(frf, FRFData):
        raise TypeError("frf must be an FRFData or an FRFEstimate")
    return frf, excluded


def select_lines(frf: Any, band_hz: tuple[float, float] | None, *, what: str, min_lines: int,
                 structure: str = "") -> FitLines:
    """Keep the lines inside ``band_hz`` [Hz]; list the others as excluded.

    ``structure`` (e.g. ``"rational:12/12"``) is named in the refusal, with the way out (a wider
    band, a lower order).

    Raises
    ------
    IdentificationError
        Fewer than ``min_lines`` usable lines.
    """
    nav = getattr(frf, "n_averages", None)
    data, excluded = _as_frf(frf)
    f = np.asarray(data.freq_hz, float)
    keep = np.ones(f.size, bool)
    ex = list(excluded)
    if band_hz is not None:
        lo, hi = float(band_hz[0]), float(band_hz[1])
        if not (0 < lo < hi) or not math.isfinite(hi):
            raise IdentificationError(f"{what}: band {lo:g}-{hi:g} Hz is not an increasing pair of positive frequencies")
        keep = (f >= lo) & (f <= hi)
        ex += [{"freq_hz": float(x), "reason": f"outside the fit band {lo:g}-{hi:g} Hz"} for x in f[~keep]]
    n = int(keep.sum())
    if n < min_lines:
        span = f"in {band_hz[0]:g}-{band_hz[1]:g} Hz" if band_hz is not None else "in the data"
        if structure:
            opt = "{band_gp_hz}" if what.startswith("Gp") else "{band_ga_hz}"
            lower = "" if structure in ("paper", "lag2", "resonant") else " or lower the order"
            raise IdentificationError.on(None, f"{what}: {structure} needs >= {min_lines} lines in the band; there are {n} usable "
                                         f"lines {span} ({len(excluded)} excluded for quality); "
                                         + (f"widen {opt}{lower}" if band_hz is not None else f"measure more lines{lower}"))
        raise IdentificationError(f"{what}: only {n} usable FRF lines {span} ({len(excluded)} excluded for quality); "
                                  f"the fit needs at least {min_lines}; widen the band or measure more lines")
    H = np.asarray(data.H, complex)[keep]
    if data.variance is not None:
        v = np.asarray(data.variance, float)[keep]
        v = np.maximum(v, (1e-13 * np.abs(H)) ** 2 + 1e-300)
        if nav is not None and np.size(nav) == f.size:
            # a variance estimated from K averages has K - 1 degrees of freedom and
            # E[1/v_hat] = (K - 1)/(K - 3) / v: scale it so the inverse-variance weights
            # (and the Fisher information built from them) are unbiased
            K = np.asarray(nav, float)[keep]
            v = np.where(K > 3, v * (K - 1) / np.maximum(K - 3, 1), v * 3.0)
        known = True
    else:
        v = np.abs(H) ** 2 + 1e-300
        known = False
    coh = None if data.coherence is None else np.asarray(data.coherence, float)[keep]
    return FitLines(f[keep], H, v, coh, known, tuple(ex))


def velocity_to_position(frf: Any) -> Any:
    """The FRF of ``Gp = (w/v)/s`` from the measured velocity object ``w/v``.

    ``H_p = H / (j w)``, ``var_p = var / w^2``; exclusions are carried over.
    """
    data, excluded = _as_frf(frf)
    w = 2 * np.pi * np.asarray(data.freq_hz, float)
    out = FRFData(data.freq_hz, np.asarray(data.H) / (1j * w), data.coherence,
                  None if data.variance is None else np.asarray(data.variance) / w**2)
    return _WithExcluded(out, excluded)


@dataclass(frozen=True)
class _WithExcluded:
    data: FRFData
    excluded: tuple[dict[str, Any], ...]

    def to_frfdata(self) -> FRFData:
        return self.data


#: A Ga fit from the linear start with chi2/dof up to this describes the data; above it (a stalled
#: start: Ta pinned at 0, the wrong sign of Ka) the other starts are tried too.
GOOD_FIT_CHI2_PER_DOF = 10.0


# ------------------------------------------------------------------------------ linear start
def sk_fit(w: np.ndarray, H: np.ndarray, sd: np.ndarray, num_pows: Sequence[int], den_pows: Sequence[int],
           iters: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Sanathanan–Koerner: ``N = sum b_i s^i`` (powers ``num_pows``), ``D = 1 + sum a_j s^j``.

    Returns ``(b, a)`` for the given powers.
    """
    s = 1j * w
    cols = [s**i for i in num_pows] + [-H * s**j for j in den_pows]
    A = np.column_stack(cols)
    Dprev = np.ones_like(H)
    x = np.zeros(A.shape[1])
    for _ in range(iters):
        wt = 1.0 / (sd * np.abs(Dprev))
        M = stacked(A * wt[:, None], np.ones_like(sd))
        rhs = stacked(H * wt, np.ones_like(sd))
        norms = np.linalg.norm(M, axis=0)
        norms[norms == 0] = 1
        xs, *_ = np.linalg.lstsq(M / norms, rhs, rcond=None)
        xn = xs / norms
        D = 1 + sum(xn[len(num_pows) + k] * s**j for k, j in enumerate(den_pows))
        done = np.allclose(xn, x, rtol=1e-12, atol=0)
        x, Dprev = xn, D
        if done:
            break
    return x[:len(num_pows)], x[len(num_pows):]


def _ga_start(w: np.ndarray, H: np.ndarray, sd: np.ndarray, Ta_fixed: float | None) -> np.ndarray:
    """``(Ka, wn, xi, Ta)`` to start the weighted fit from: the linear (Sanathanan-Koerner) fit's,
    or the peak of ``|H|`` [rad/s] with moderate damping when that has no stable resonant pair."""
    try:
        if Ta_fixed is None:
            b, a = sk_fit(w, H, sd, [2], [1, 2, 3])
            p = ga_from_rational(Rational(np.array([b[0], 0.0, 0.0]), np.array([a[2], a[1], a[0], 1.0])))
        else:
            Hq = H * (1 + 1j * w * Ta_fixed)
            b, a = sk_fit(w, Hq, sd * np.abs(1 + 1j * w * Ta_fixed), [2], [1, 2])
            if a[1] <= 0:
                raise ValueError
            wn = 1 / np.sqrt(a[1])
            p = np.array([b[0], wn, a[0] * wn / 2, Ta_fixed])
        if np.all(np.isfinite(p)) and p[1] > 0 and p[2] > 0 and p[3] >= 0 and p[0] != 0:
            return p
    except (ValueError, np.linalg.LinAlgError):
        # a linear fit of a distorted or noisy record can have a cubic with no stable resonant
        # pair (e.g. real poles of opposite signs, wn^2 < 0): factor_ga refuses it, so the start
        # is not a NaN but the peak below
        pass
    # fallback: resonance at the peak of |H / w^2| ... of |H|, moderate damping
    k = int(np.argmax(np.abs(H)))
    wn = w[k]
    hi = np.abs(H[-1])
    return np.array([hi / wn**2, wn, 0.3, 0.0 if Ta_fixed is None else Ta_fixed])


# ------------------------------------------------------------------------------ helpers
def make_param(value: float, sd: float | None, unit: str, note: str = "") -> Param:
    """A fitted parameter with its 95 % interval ``value +- 1.96 sd`` (none when ``sd`` is None)."""
    ci = None if sd is None else (float(value - Z95 * sd), float(value + Z95 * sd))
    return Param(float(value), unit, ci, note)


def fit_quality(f: np.ndarray, H: np.ndarray, G: np.ndarray, v: np.ndarray, nb: int = 4) -> dict[str, Any]:
    """Fit quality of ``G`` against ``H`` (line variance ``v``) at ``f`` [Hz] in up to ``nb`` log-equal bands:
    rms/max relative error, dB, degrees, chi2/line."""
    edges = np.geomspace(f[0], f[-1] * (1 + 1e-12), nb + 1) if f[-1] > f[0] else np.array([f[0], f[0] * 1.000001])
    bands = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (f >= lo) & (f < hi) if hi < edges[-1] else (f >= lo) & (f <= hi)
        if not np.any(m):
            continue
        rel = np.abs(H[m] - G[m]) / np.abs(G[m])
        ddb = 20 * np.log10(np.abs(H[m]) / np.abs(G[m]))
        dph = np.degrees(np.angle(H[m] / G[m]))
        bands.append({"f_lo_hz": float(f[m][0]), "f_hi_hz": float(f[m][-1]), "n_lines": int(m.sum()),
                      "rms_rel_error": float(np.sqrt(np.mean(rel**2))), "max_rel_error": float(rel.max()),
                      "rms_mag_error_db": float(np.sqrt(np.mean(ddb**2))),
                      "rms_phase_error_deg": float(np.sqrt(np.mean(dph**2))),
                      "chi2_per_line": float(np.mean(np.abs(H[m] - G[m]) ** 2 / v[m]))})
    return {"bands": bands}


def clean_json(x: Any) -> Any:
    """``x`` with numpy scalars made Python and non-finite floats made ``None`` (model.json is strict JSON)."""
    if isinstance(x, dict):
        return {k: clean_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean_json(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def frf_used(L: FitLines) -> FRFData:
    """The lines a fit used, as the FRF stored in model.json."""
    return FRFData(L.freq_hz, L.H, L.coherence, L.variance if L.variance_known else None)


# ------------------------------------------------------------------------------ both fits
@dataclass(frozen=True)
class _Lines:
    """The data a weighted fit works on: lines ``f`` [Hz], ``w`` [rad/s], values ``H``, variance ``v``."""

    f: np.ndarray
    w: np.ndarray
    H: np.ndarray
    v: np.ndarray
    variance_known: bool

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(self.v)


def _lines(L: FitLines, H: np.ndarray | None = None) -> _Lines:
    return _Lines(L.freq_hz, 2 * np.pi * L.freq_hz, L.H if H is None else H, L.variance, L.variance_known)


def _warn_if_scaled(what: str, r: WLSResult, known: bool) -> None:
    """Say so when the residual exceeds the stated noise and the intervals were widened for it."""
    if r.scaled and known:
        warn_user(f"{what}: residual exceeds the stated noise (chi2/dof = {r.chi2 / r.dof:.3g}); "
                  f"intervals widened by {math.sqrt(r.chi2 / r.dof):.3g}x (model error or under-estimated variance)")


def _quality(r: WLSResult, d: _Lines, G: np.ndarray, extra: Mapping[str, Any]) -> dict[str, Any]:
    """The ``quality`` of a fitted model: the weighted fit's figures, ``extra``, the band and :func:`fit_quality`."""
    return {"chi2": r.chi2, "dof": r.dof, "chi2_per_dof": r.chi2 / r.dof, "covariance_scaled": r.scaled,
            "variance_known": d.variance_known, "nfev": r.nfev, "jacobian_condition": r.cond, **extra,
            "fit_band_hz": [float(d.f[0]), float(d.f[-1])], **fit_quality(d.f, d.H, G, d.v)}


# ------------------------------------------------------------------------------ Ga
def _ga_model(p: np.ndarray, w: np.ndarray, sampling_hz: float | None) -> np.ndarray:
    return ga_response(p, w) if sampling_hz is None else ga_response_zoh(p, w, sampling_hz)


def _ga_starts(d: _Lines, Ta_fixed: float | None, sampling_hz: float | None) -> list[np.ndarray]:
    """The starts of the weighted Ga fit: the linear start, and the ones that get past its known stalls."""
    p0 = _ga_start(d.w, d.H, d.sd, Ta_fixed)
    starts = [p0]
    if Ta_fixed is None and p0[3] <= 0:
        # a linear start at Ta = 0 sits on the bound, where the weighted fit can stall (few
        # lines, or the hold's phase lag): also start from a corner at half the top line
        p1 = p0.copy()
        p1[3] = 1.0 / (2 * np.pi * d.f[-1] / 2)
        starts.append(p1)
    if sampling_hz is not None:
        # through the hold the linear start can take the sign of Ka wrongly, and the sign's box
        # then pins Ka near 0: start from both signs
        starts += [np.concatenate([[-q[0]], q[1:]]) for q in list(starts)]
    return starts


def _ga_fit_from(d: _Lines, p0: np.ndarray, Ta_fixed: float | None,
                 sampling_hz: float | None) -> tuple[np.ndarray, WLSResult, list[int]]:
    """The weighted Ga fit from ``p0``, with ``Ka`` kept on the sign of its start."""
    free = [0, 1, 2] if Ta_fixed is not None else [0, 1, 2, 3]
    full0 = p0.copy()
    lo = np.array([-np.inf, 1e-9, 1e-6, 0.0])[free]
    hi = np.array([np.inf, np.inf, 50.0, np.inf])[free]
    if full0[0] < 0:
        lo[0], hi[0] = -np.inf, 0.0
    else:
        lo[0] = 0.0

    last: list[tuple[np.ndarray, np.ndarray]] = []     # the latest (q, model(q)): jac reuses it

    def model(q: np.ndarray) -> np.ndarray:
        pf = full0.copy()
        pf[free] = q
        G = _ga_model(pf, d.w, sampling_hz)
        last[:] = [(q.copy(), G)]
        return G

    def jac(q: np.ndarray) -> np.ndarray:
        pf = full0.copy()
        pf[free] = q
        if sampling_hz is None:
            return ga_jacobian(pf, d.w)[:, free]
        G = last[0][1] if last and np.array_equal(last[0][0], q) else None
        return ga_jacobian_zoh(pf, d.w, sampling_hz, free, response=G)

    r = weighted_fit(model, jac, d.H, d.v, full0[free], lower=lo, upper=hi, variance_known=d.variance_known)
    pf = full0.copy()
    pf[free] = r.p
    return pf, r, free


def _ga_best_fit(d: _Lines, Ta_fixed: float | None, sampling_hz: float | None) -> tuple[np.ndarray, WLSResult, list[int]]:
    """The fit of least chi2 over :func:`_ga_starts` (stopping at the first that describes the data)."""
    best = None
    for q in _ga_starts(d, Ta_fixed, sampling_hz):
        if best is not None and best[1].chi2 <= GOOD_FIT_CHI2_PER_DOF * best[1].dof:
            break          # the linear start led to a fit that describes the data: keep it
        try:
            # iterates may pass through unstable or repeated poles on their way: that numerical
            # noise is not the user's business, the chi2 of where each start ends decides
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
                cand = _ga_fit_from(d, q, Ta_fixed, sampling_hz)
        except (np.linalg.LinAlgError, ValueError):
            continue
        if not np.isfinite(cand[1].chi2):
            continue
        if best is None or cand[1].chi2 < best[1].chi2:
            best = cand
    if best is None:
        raise IdentificationError("Ga fit: the weighted fit failed from every start; check the data's units and band")
    return best


def _ta_refusal(p: np.ndarray, r: WLSResult, f: np.ndarray, max_rel_sd: float, ta_band_ratio: float) -> str | None:
    """Why a free ``Ta`` is to be fixed at 0 (not identifiable, or its corner far above the band); None to keep it.
    The way out names identify's option by field (a :class:`~dualdob.errors.Worded`)."""
    sd_ta = math.sqrt(max(r.cov[3, 3], 0.0))
    if p[3] <= 0 or sd_ta > max_rel_sd * p[3]:
        return Worded(f"Ta not identifiable from {f[0]:g}-{f[-1]:g} Hz (estimate {p[3]:.3g} +- {sd_ta:.2g} s); "
                      "fixed at 0 s: measure up to 1/(2 pi Ta) or pass {identify.fix_ta_s} (e.g. {identify.fix_ta_s} 0.35ms)")
    if 2 * np.pi * f[-1] * p[3] < ta_band_ratio:
        return (f"Ta fixed at 0 s: the band stops at {f[-1]:g} Hz, far below the corner 1/(2 pi Ta) = "
                f"{1 / (2 * np.pi * p[3]):.4g} Hz of the estimate {p[3]:.3g} s")
    return None


def _ga_intervals(p: np.ndarray, r: WLSResult, free: list[int], f: np.ndarray, max_rel_sd: float,
                  notes: dict[str, str]) -> tuple[np.ndarray, dict[str, tuple[float, float]]]:
    """Standard deviations of the free parameters, after checking the resonance and ``Ka, wn, xi``.

    An unresolved ``xi`` gets a one-sided interval (returned, with a note added to ``notes``).

    Raises
    ------
    IdentificationError
        ``wn`` outside the band, or ``Ka`` / ``wn`` / ``xi`` not identifiable.
    """
    wn_hz = p[1] / (2 * np.pi)
    if not (f[0] <= wn_hz <= f[-1]):
        raise IdentificationError.on(None, f"Ga fit: no resonance inside the band {f[0]:g}-{f[-1]:g} Hz (the fit puts wn at "
                                     f"{wn_hz:.4g} Hz); data of the velocity experiment (swapped experiments) look "
                                     "like this; else widen the fit band (identify {identify.band_ga_hz}) to include the resonance peak")
    sds = np.sqrt(np.maximum(np.diag(r.cov), 0.0))
    one_sided: dict[str, tuple[float, float]] = {}
    for i, k in enumerate(free):
        name = GA_PARAMS[k]
        if name == "Ta" or (np.isfinite(sds[i]) and sds[i] <= max_rel_sd * abs(p[k])):
            continue
        if name == "xi" and np.isfinite(sds[i]):
            hi_b = float(p[k] + Z95 * sds[i])
            msg = (f"Ga fit: xi not resolved by these lines ({p[k]:.3g} +- {sds[i]:.2g}; the resonance is narrower "
                   f"than the line spacing near wn); only the bound xi < {hi_b:.3g} (95 %) is supported, ci95 is one-sided")
            warn_user(msg)
            notes["xi"] = msg
            one_sided["xi"] = (0.0, hi_b)
            continue
        raise IdentificationError(f"Ga fit: {name} is not identifiable from these lines ({p[k]:.4g} +- {sds[i]:.2g}); "
                                  "measure more lines around the resonance or lower the noise")
    return sds, one_sided


def fit_ga(frf: Any, *, band_hz: tuple[float, float] | None = None, fixed: Mapping[str, float] | None = None,
           known_delay_s: float = 0.0, sampling_hz: float | None = None, min_lines: int = 8, max_rel_sd: float = 0.5,
           ta_band_ratio: float = 0.05) -> FittedModel:
    """Fit ``Ga~ = Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))`` to the acceleration FRF.

    Parameters
    ----------
    frf : FRFEstimate or FRFData
        Measured ``a/u`` [rad/s^2/V] with per-line variance (if ``variance`` is None the lines
        are weighted relatively and the covariance comes from the residual).
    band_hz : (float, float), optional
        Fit band [Hz]; default all lines.
    fixed : mapping, optional
        ``{"Ta": value_s}`` to fix ``Ta`` (the only parameter that may be fixed).
    known_delay_s : float
        A known dead time [s] (e.g. the DAC hold, ``0.5/fs``) divided out of the data before
        fitting; it is not part of ``Ga~``.
    sampling_hz : float, optional
        When the data are sampled time series driven through a zero-order hold at this rate
        [Hz], fit the exactly sampled response of ``Ga~`` (:func:`~dualdob.sysid.forms.ga_response_zoh`)
        instead of ``Ga~(j w)``: with ``Ga~`` of relative degree 1 the aliases shift the phase
        by about ``w T / 12`` near 100 Hz at 5 kHz, which would otherwise bias ``Ta``.
    min_lines : int
        Fewest lines accepted.
    max_rel_sd : float
        Largest relative standard deviation accepted for a free parameter.
    ta_band_ratio : float
        ``Ta`` is fixed when ``f_max < ta_band_ratio / (2 pi Ta)``.

    Returns
    -------
    FittedModel
        ``params`` Ka [rad/s^2/V], wn [rad/s], xi [1], Ta [s] with 95 % intervals (``None`` for
        a fixed parameter, whose ``note`` says why).

    Raises
    ------
    IdentificationError
        Too few lines; no resonance inside the band; ``Ka``/``wn``/``xi`` not identifiable.

    Examples
    --------
    >>> from dualdob.gaform import ga_rational
    >>> from dualdob.synthetic import noisy_frf
    >>> frf = noisy_frf(ga_rational(2e-3, 41.5, 0.35, 3.5e-4), np.geomspace(1, 300, 30), relative_sd=0.01, seed=1)
    >>> m = fit_ga(frf)
    >>> lo, hi = m.params["wn"].ci95                 # the 95 % interval holds the true wn [rad/s]
    >>> bool(lo < 41.5 < hi), m.params["Ta"].unit
    (True, 's')
    """
    fixed = dict(fixed or {})
    bad = set(fixed) - {"Ta"}
    if bad:
        raise IdentificationError(f"fit_ga: only Ta may be fixed, not {', '.join(sorted(bad))}")
    L = select_lines(frf, band_hz, what="Ga fit", min_lines=min_lines, structure="paper")
    w = 2 * np.pi * L.freq_hz
    d = _lines(L, L.H * np.exp(1j * w * known_delay_s) if known_delay_s else L.H)
    notes: dict[str, str] = {}
    Ta_fix = fixed.get("Ta")
    if Ta_fix is not None:
        notes["Ta"] = f"fixed at {Ta_fix:g} s by the caller"
    p, r, free = _ga_best_fit(d, Ta_fix, sampling_hz)
    reason = None if Ta_fix is not None else _ta_refusal(p, r, d.f, max_rel_sd, ta_band_ratio)
    if reason:
        warn_user(reason)
        notes["Ta"] = reason
        p, r, free = _ga_best_fit(d, 0.0, sampling_hz)
    sds, one_sided = _ga_intervals(p, r, free, d.f, max_rel_sd, notes)
    _warn_if_scaled("Ga fit", r, d.variance_known)
    sd_of = {GA_PARAMS[k]: float(sds[i]) for i, k in enumerate(free)}
    params = {n: make_param(p[i], sd_of.get(n), GA_UNITS[n], notes.get(n, "")) for i, n in enumerate(GA_PARAMS)}
    for n, ci in one_sided.items():
        params[n] = Param(params[n].value, params[n].unit, ci, params[n].note)
    quality = _quality(r, d, _ga_model(p, d.w, sampling_hz), {
        "known_delay_s": float(known_delay_s), "sampling": "none" if sampling_hz is None else f"zoh at {sampling_hz:g} Hz",
        "sampling_hz": None if sampling_hz is None else float(sampling_hz)})
    return FittedModel(form=GA_FORM, params=params, tf=ga_rational(p), delay_s=0.0,
                       covariance=r.cov, covariance_params=tuple(GA_PARAMS[k] for k in free),
                       frf=frf_used(L), quality=clean_json(quality), lines_used=tuple(float(x) for x in d.f),
                       lines_excluded=L.excluded)


def crb_ga(p: Sequence[float], freq_hz: np.ndarray, variance: np.ndarray, *, free: Sequence[str] = GA_PARAMS) -> np.ndarray:
    """Cramér–Rao bound of the ``Ga~`` parameters ``free`` for lines ``freq_hz`` [Hz].

    Noise model: circular complex Gaussian per line with ``E|e_k|^2 = variance_k``
    (:mod:`dualdob.sysid.wls`); the bound is ``(J^T J)^{-1}`` at the true ``p``.
    """
    w = 2 * np.pi * np.asarray(freq_hz, float)
    idx = [GA_PARAMS.index(n) for n in free]
    J = stacked(ga_jacobian(np.asarray(p, float), w)[:, idx], np.sqrt(np.asarray(variance, float) / 2))
    return fisher_covariance(J)[0]


# ------------------------------------------------------------------------------ Gp
#: Parametrisations of the Gp fit's lags: the two coefficients, a double pole, a single lag.
_GP_LAGS = {"a": ["a1", "a2"], "double": ["T"], "single": ["T1"]}
_GP_PARAMETRISATION = {"a": "a1 = T1 + T2, a2 = T1 T2", "double": "T1 = T2 = T", "single": "T2 = 0"}


@dataclass(frozen=True)
class _GpFit:
    """One weighted Gp fit: the parametrisation ``mode``, values by name, the fit."""

    mode: str
    values: dict[str, float]
    r: WLSResult
    names: list[str]

    def sd(self, key: str) -> float:
        i = self.names.index(key)
        return math.sqrt(max(self.r.cov[i, i], 0.0))


def _gp_names(mode: str, fit_gain: bool, delay_free: bool) -> list[str]:
    return (["K"] if fit_gain else []) + _GP_LAGS[mode] + (["delay"] if delay_free else [])


def _gp_unpack(mode: str, d: Mapping[str, float]) -> tuple[float, float, float, float]:
    """``(K, a1, a2, delay)`` of the values ``d`` of parametrisation ``mode``."""
    if mode == "a":
        a1, a2 = d["a1"], d["a2"]
    elif mode == "double":
        a1, a2 = 2 * d["T"], d["T"] ** 2
    else:
        a1, a2 = d["T1"], 0.0
    return d.get("K", 1.0), a1, a2, d.get("delay", 0.0)


def _gp_run(data: _Lines, mode: str, fit_gain: bool, delay_free: bool, start: np.ndarray) -> _GpFit:
    """The weighted Gp fit in parametrisation ``mode`` from ``start``."""
    names = _gp_names(mode, fit_gain, delay_free)
    w = data.w

    def model(q: np.ndarray) -> np.ndarray:
        K, a1, a2, dl = _gp_unpack(mode, dict(zip(names, q)))
        return gp_response(K, a1, a2, w, dl)

    def jac(q: np.ndarray) -> np.ndarray:
        d = dict(zip(names, q))
        Jf = gp_jacobian(*_gp_unpack(mode, d)[:3], w, d.get("delay", 0.0))
        column = {"K": lambda: Jf[:, 0], "a1": lambda: Jf[:, 1], "a2": lambda: Jf[:, 2],
                  "T": lambda: Jf[:, 1] * 2 + Jf[:, 2] * 2 * d["T"], "T1": lambda: Jf[:, 1], "delay": lambda: Jf[:, 3]}
        return np.column_stack([column[n]() for n in names])

    lo = np.array([-np.inf if n == "K" else 0.0 for n in names])
    hi = np.full(len(names), np.inf)
    r = weighted_fit(model, jac, data.H, data.v, start[:len(names)], lower=lo, upper=hi,
                     variance_known=data.variance_known)
    return _GpFit(mode, dict(zip(names, r.p)), r, names)


def _gp_linear_start(data: _Lines, fit_gain: bool) -> tuple[float, float, float]:
    """``(K0, a1_0, a2_0)`` from the linear fit ``K - H s (a2 s^2 + a1 s) = H s``."""
    s = 1j * data.w
    b, a = sk_fit(data.w, data.H * s, data.sd * data.w, [0], [1, 2])
    K0 = float(b[0]) if fit_gain else 1.0
    a1_0, a2_0 = float(abs(a[0])), float(abs(a[1]))
    if not (np.isfinite(a1_0) and a1_0 > 0):
        a1_0 = 1.0 / data.w[-1]
    a2_0 = a2_0 if np.isfinite(a2_0) and a2_0 > 0 else (a1_0 / 2) ** 2
    return K0, a1_0, a2_0


def _gp_start(start0: tuple[float, float, float], mode: str, fit_gain: bool, delay0: float | None) -> np.ndarray:
    K0, a1_0, a2_0 = start0
    st = [K0] if fit_gain else []
    st += {"a": [a1_0, a2_0], "double": [a1_0 / 2], "single": [a1_0]}[mode]
    if delay0 is not None:
        st.append(delay0)
    return np.array(st, float)


def _gp_with_delay(data: _Lines, fit: _GpFit, fit_gain: bool, max_rel_sd: float,
                   notes: dict[str, str]) -> tuple[_GpFit, bool]:
    """The fit with a free dead time (started from the phase slope), or ``fit`` when the delay is not identifiable."""
    K, a1, a2, _ = _gp_unpack("a", fit.values)
    w = data.w
    ph = np.unwrap(np.angle(data.H / gp_response(K, a1, a2, w)))
    tau0 = max(float(-(w @ ph) / (w @ w)), 1e-6 / w[-1])
    fit2 = _gp_run(data, "a", fit_gain, True, np.array(list(fit.values.values()) + [tau0]))
    sd_t = fit2.sd("delay")
    if fit2.values["delay"] <= 0 or sd_t > max_rel_sd * fit2.values["delay"]:
        f = data.f
        msg = (f"Gp fit: the dead time is not identifiable in {f[0]:g}-{f[-1]:g} Hz ({fit2.values['delay']:.3g} +- "
               f"{sd_t:.2g} s, not separable from T1 + T2); fixed at 0 s")
        warn_user(msg)
        notes["delay"] = msg
        return fit, False
    return fit2, True


def _gp_lag_mode(fit: _GpFit, f: np.ndarray, max_rel_sd: float) -> tuple[str, str]:
    """The parametrisation the data support (``a``, ``double`` or ``single``) and why."""
    a1, a2 = fit.values["a1"], fit.values["a2"]
    ia1, ia2 = fit.names.index("a1"), fit.names.index("a2")
    C = fit.r.cov[np.ix_([ia1, ia2], [ia1, ia2])]
    disc = a1**2 - 4 * a2
    gdisc = np.array([2 * a1, -4.0])
    sd_disc = math.sqrt(max(gdisc @ C @ gdisc, 0.0))
    sd_a2 = math.sqrt(max(C[1, 1], 0.0))
    if a2 <= 0 or sd_a2 > max_rel_sd * a2:
        return "single", (f"Gp fit: T2 not identifiable in {f[0]:g}-{f[-1]:g} Hz (T1 T2 = {a2:.3g} +- {sd_a2:.2g} s^2); "
                          "fixed at 0 s (single lag): measure to higher frequency to resolve it")
    if disc <= 2 * sd_disc:
        why = ("the data prefer complex poles, which the form's real T1, T2 cannot give" if disc < 0
               else "the data cannot tell them apart")
        return "double", (f"Gp fit: T1 and T2 are not separable (a1^2 - 4 a2 = {disc:.3g} +- {sd_disc:.2g} s^2: {why}); "
                          "fitted as a double pole T1 = T2")
    return "a", ""


def _gp_time_constants(fit: _GpFit, cov: np.ndarray, names: tuple[str, ...]
                       ) -> tuple[float, float, float | None, float | None]:
    """``T1, T2`` and their standard deviations, from the fit's values and its covariance carried to
    the reported parameters (:func:`_gp_param_covariance`; a single lag's ``T2 = 0`` has none)."""
    _, a1, a2, _ = _gp_unpack(fit.mode, fit.values)
    sq = math.sqrt(max(a1**2 - 4 * a2, 0.0))
    sd = {k: math.sqrt(max(cov[i, i], 0.0)) for i, k in enumerate(names)}
    return (a1 + sq) / 2, (a1 - sq) / 2, sd["T1"], sd.get("T2")


def _gp_param_covariance(fit: _GpFit) -> tuple[np.ndarray, tuple[str, ...]]:
    """The fit's covariance carried to the reported parameters (``T1``, ``T2``, ``K``, ``delay``).

    The fit runs in ``(a1, a2)``, ``T`` (double pole) or ``T1`` (single lag); the model file's
    covariance is named by its ``params``, so the first-order map ``J C J^T`` takes it there:
    ``T1,2 = (a1 +- sqrt(a1^2 - 4 a2)) / 2``; a double pole gives ``T1 = T2 = T`` (a rank-one
    block); a single lag's ``T2 = 0`` is fixed and left out.
    """
    names = fit.names
    rows: list[tuple[str, np.ndarray]] = []

    def unit(k: str) -> np.ndarray:
        e = np.zeros(len(names))
        e[names.index(k)] = 1.0
        return e

    if fit.mode == "a":
        a1, a2 = fit.values["a1"], fit.values["a2"]
        sq = math.sqrt(a1**2 - 4 * a2)      # mode "a" holds only separable real poles (_gp_lag_mode)
        i1, i2 = names.index("a1"), names.index("a2")
        for k, g in (("T1", ((1 + a1 / sq) / 2, -1 / sq)), ("T2", ((1 - a1 / sq) / 2, 1 / sq))):
            e = np.zeros(len(names))
            e[i1], e[i2] = g
            rows.append((k, e))
    elif fit.mode == "double":
        rows += [("T1", unit("T")), ("T2", unit("T"))]
    else:
        rows.append(("T1", unit("T1")))
    rows += [(k, unit(k)) for k in ("K", "delay") if k in names]
    J = np.array([e for _, e in rows])
    return J @ fit.r.cov @ J.T, tuple(k for k, _ in rows)


def fit_gp(frf: Any, *, fit_gain: bool = False, fit_delay: bool = False, band_hz: tuple[float, float] | None = None,
           from_velocity: bool = True, min_lines: int = 6, max_rel_sd: float = 0.5,
           ) -> FittedModel:
    """Fit ``Gp~ = K e^{-s delay} / (s (T1 s + 1)(T2 s + 1))``.

    Parameters
    ----------
    frf : FRFEstimate or FRFData
        The measured velocity object ``w/v`` [1] (``from_velocity=True``, the sweep file's
        ``/velocity``) or already ``theta/v`` [s] (``from_velocity=False``).
    fit_gain, fit_delay : bool
        Fit ``K`` (else 1) and the dead time [s] (else 0).
    band_hz : (float, float), optional
    min_lines, max_rel_sd : see :func:`fit_ga`.

    Returns
    -------
    FittedModel
        ``params`` T1 >= T2 [s] (and K [1], delay [s] when fitted); ``frf`` holds ``theta/v``.
        When ``T1`` and ``T2`` cannot be separated (``a1^2 - 4 a2`` within 2 sd of 0, or complex)
        the fit is redone with a double pole ``T1 = T2`` and says so; when ``T2`` is not
        identifiable it is fixed at 0; an unidentifiable delay is fixed at 0.

    Examples
    --------
    >>> from dualdob.sysid.forms import gp_rational
    >>> from dualdob.synthetic import noisy_frf
    >>> frf = noisy_frf(gp_rational(1.0, 0.0066, 0.006 * 0.0006), np.geomspace(1, 200, 30), relative_sd=0.005, seed=2)
    >>> m = fit_gp(frf, from_velocity=False)
    >>> [bool(m.params[k].ci95[0] < t < m.params[k].ci95[1]) for k, t in (("T1", 0.006), ("T2", 0.0006))]
    [True, True]
    """
    L = select_lines(velocity_to_position(frf) if from_velocity else frf, band_hz, what="Gp fit", min_lines=min_lines)
    data = _lines(L)
    notes: dict[str, str] = {}
    start0 = _gp_linear_start(data, fit_gain)
    fit = _gp_run(data, "a", fit_gain, False, _gp_start(start0, "a", fit_gain, None))
    delay_free = False
    if fit_delay:
        fit, delay_free = _gp_with_delay(data, fit, fit_gain, max_rel_sd, notes)
    mode, msg = _gp_lag_mode(fit, data.f, max_rel_sd)
    if mode != "a":
        warn_user(msg)
        notes["T2" if mode == "single" else "T1"] = msg
        if mode == "double":
            notes["T2"] = msg
        fit = _gp_run(data, mode, fit_gain, delay_free,
                      _gp_start(start0, mode, fit_gain, fit.values.get("delay") if delay_free else None))
    cov, cov_names = _gp_param_covariance(fit)
    T1, T2, sdT1, sdT2 = _gp_time_constants(fit, cov, cov_names)
    K_, a1, a2, dl = _gp_unpack(fit.mode, fit.values)
    _warn_if_scaled("Gp fit", fit.r, data.variance_known)
    params: dict[str, Param] = {"T1": make_param(T1, sdT1, "s", notes.get("T1", "")),
                                "T2": make_param(T2, sdT2, "s", notes.get("T2", ""))}
    if fit_gain:
        params["K"] = make_param(K_, fit.sd("K"), "1")
    if fit_delay:
        params["delay"] = make_param(dl, fit.sd("delay") if delay_free else None, "s", notes.get("delay", ""))
    quality = _quality(fit.r, data, gp_response(K_, a1, a2, data.w, dl), {"parametrisation": _GP_PARAMETRISATION[mode]})
    return FittedModel(form=GP_FORM if (fit_gain or fit_delay) else "1 / (s (T1 s + 1)(T2 s + 1))", params=params,
                       tf=gp_rational(K_, a1, a2), delay_s=float(dl), covariance=cov, covariance_params=cov_names,
                       frf=frf_used(L), quality=clean_json(quality),
                       lines_used=tuple(float(x) for x in data.f), lines_excluded=L.excluded)


def crb_gp(K: float, T1: float, T2: float, freq_hz: np.ndarray, variance: np.ndarray, *, fit_gain: bool = False,
           delay_s: float = 0.0, fit_delay: bool = False) -> np.ndarray:
    """Cramér–Rao bound of ``(K?, a1, a2, delay?)`` of ``Gp~`` (``theta/v`` lines, same noise model)."""
    w = 2 * np.pi * np.asarray(freq_hz, float)
    J = gp_jacobian(K, T1 + T2, T1 * T2, w, delay_s)
    idx = ([0] if fit_gain else []) + [1, 2] + ([3] if fit_delay else [])
    return fisher_covariance(stacked(J[:, idx], np.sqrt(np.asarray(variance, float) / 2)))[0]
