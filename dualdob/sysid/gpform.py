r"""The resonant form of ``Gp~`` and the choice between it and the paper's lag form.

``resonant``: ``Gp~ = K e^{-s delay} / (s (s^2/wv^2 + 2 xv s/wv + 1))``. It is the same rational
family as the paper's ``lag2`` form ``K e^{-s delay} / (s (T1 s + 1)(T2 s + 1))`` with the real
poles freed: both are ``K / (s (a2 s^2 + a1 s + 1))``, with

    a2 = 1/wv^2 = T1 T2,    a1 = 2 xv / wv = T1 + T2,

so ``lag2`` is the resonant form restricted to ``xv >= 1``. The fit is done in ``(a1, a2)``
(well conditioned for every ``xv``, :mod:`dualdob.sysid.forms`) with ``a1, a2 > 0``, then
mapped to ``wv = a2^{-1/2}``, ``xv = a1 a2^{-1/2} / 2``; the covariance is carried by the
Jacobian of that map (delta method)::

    d wv/d a1 = 0,              d wv/d a2 = -a2^{-3/2} / 2
    d xv/d a1 = a2^{-1/2} / 2,  d xv/d a2 = -a1 a2^{-3/2} / 4

``auto`` fits both and keeps the one with the smaller Akaike criterion ``AIC = chi2 + 2 n_p``
(for Gaussian errors of known variance, ``-2 log L = chi2`` + const; with relative weights only,
``AIC = N log(chi2/N) + 2 n_p`` over the ``N`` real residuals). When the lag fit had to
fall back to a double pole (``T1 = T2``, one parameter fewer, a special case of the resonant
form at ``xv = 1``) the two are nested and the F-test on the two residuals,
``F = (chi2_lag - chi2_res) / (chi2_res / dof_res)`` with ``(1, dof_res)`` degrees of freedom,
is reported beside it. The decision and its figures go in ``quality["form_choice"]``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.stats

from dualdob.errors import collect_warnings
from dualdob.modelfile import FittedModel

from .errors import IdentificationError, warn_user
from .fit import clean_json, fit_gp, fit_quality, frf_used, make_param, select_lines, sk_fit, velocity_to_position
from .forms import gp_jacobian, gp_rational, gp_response
from .wls import weighted_fit

__all__ = ["GP_FORMS", "RESONANT_FORM", "fit_gp_resonant", "fit_gp_form", "resonant_from_a"]

GP_FORMS = ("lag2", "resonant", "auto")
RESONANT_FORM = "K exp(-s delay) / (s (s^2/wv^2 + 2 xv s/wv + 1))"


def resonant_from_a(a1: float, a2: float) -> tuple[float, float, np.ndarray]:
    """``(wv, xv)`` of ``a2 s^2 + a1 s + 1`` and the Jacobian ``d(wv, xv)/d(a1, a2)`` (module docstring)."""
    r = a2 ** -0.5
    return r, a1 * r / 2, np.array([[0.0, -0.5 * a2 ** -1.5], [0.5 * r, -0.25 * a1 * a2 ** -1.5]])


def fit_gp_resonant(frf: Any, *, fit_gain: bool = False, fit_delay: bool = False,
                    band_hz: tuple[float, float] | None = None, from_velocity: bool = True, min_lines: int = 6,
                    max_rel_sd: float = 0.5) -> FittedModel:
    """Fit ``Gp~ = K e^{-s delay} / (s (s^2/wv^2 + 2 xv s/wv + 1))`` (module docstring).

    Parameters are as for :func:`dualdob.sysid.fit.fit_gp`.

    Returns
    -------
    FittedModel
        ``params`` wv [rad/s], xv [1] (and K [1], delay [s] when fitted); ``covariance`` of
        ``(K?, wv, xv, delay?)``.

    Raises
    ------
    IdentificationError
        Too few lines, or ``wv`` / ``xv`` not identified (relative sd above ``max_rel_sd``).

    Examples
    --------
    >>> import numpy as np
    >>> from dualdob.sweepfile import FRFData
    >>> f = np.geomspace(1, 100, 30); w = 2 * np.pi * f
    >>> H = gp_response(1.0, 2 * 0.4 / 300, 1 / 300**2, w)
    >>> m = fit_gp_resonant(FRFData(f, H, None, np.full(30, 1e-20)), from_velocity=False)
    >>> round(m.params["wv"].value, 6), round(m.params["xv"].value, 6)
    (300.0, 0.4)
    """
    src = velocity_to_position(frf) if from_velocity else frf
    L = select_lines(src, band_hz, what="Gp fit", min_lines=min_lines)
    f = L.freq_hz
    w = 2 * np.pi * f
    H, v = L.H, L.variance
    s = 1j * w
    b, a = sk_fit(w, H * s, np.sqrt(v) * w, [0], [1, 2])
    K0 = float(b[0]) if fit_gain and np.isfinite(b[0]) and b[0] > 0 else 1.0
    a1_0 = float(abs(a[0])) if np.isfinite(a[0]) and a[0] != 0 else 1.0 / w[-1]
    a2_0 = float(abs(a[1])) if np.isfinite(a[1]) and a[1] != 0 else (a1_0 / 2) ** 2
    names = (["K"] if fit_gain else []) + ["a1", "a2"]

    def unpack(q: np.ndarray, nm: list[str]) -> tuple[float, float, float, float]:
        d = dict(zip(nm, q))
        return d.get("K", 1.0), d["a1"], d["a2"], d.get("delay", 0.0)

    def run(nm: list[str], start: list[float]) -> Any:
        col = {"K": 0, "a1": 1, "a2": 2, "delay": 3}

        def model(q: np.ndarray) -> np.ndarray:
            K, a1, a2, dl = unpack(q, nm)
            return gp_response(K, a1, a2, w, dl)

        def jac(q: np.ndarray) -> np.ndarray:
            K, a1, a2, dl = unpack(q, nm)
            return gp_jacobian(K, a1, a2, w, dl)[:, [col[n] for n in nm]]

        lo = np.array([0.0] * len(nm))
        lo[[i for i, n in enumerate(nm) if n in ("a1", "a2")]] = 1e-300
        return weighted_fit(model, jac, H, v, np.array(start, float), lower=lo, upper=np.full(len(nm), np.inf),
                            variance_known=L.variance_known)

    start = ([K0] if fit_gain else []) + [a1_0, a2_0]
    r = run(names, start)
    notes: dict[str, str] = {}
    delay_free = False
    if fit_delay:
        K, a1, a2, _ = unpack(r.p, names)
        ph = np.unwrap(np.angle(H / gp_response(K, a1, a2, w)))
        tau0 = max(float(-(w @ ph) / (w @ w)), 1e-6 / w[-1])
        r2 = run(names + ["delay"], list(r.p) + [tau0])
        sd_t = math.sqrt(max(r2.cov[-1, -1], 0.0))
        if r2.p[-1] <= 0 or sd_t > max_rel_sd * r2.p[-1]:
            msg = (f"Gp fit: the dead time is not identifiable in {f[0]:g}-{f[-1]:g} Hz ({r2.p[-1]:.3g} +- "
                   f"{sd_t:.2g} s); fixed at 0 s")
            warn_user(msg)
            notes["delay"] = msg
        else:
            r, names, delay_free = r2, names + ["delay"], True
    K, a1, a2, dl = unpack(r.p, names)
    wv, xv, Jm = resonant_from_a(a1, a2)
    # covariance in (K?, wv, xv, delay?): the map is the identity on K and delay
    T = np.eye(len(names))
    i1, i2 = names.index("a1"), names.index("a2")
    T[np.ix_([i1, i2], [i1, i2])] = Jm
    cov = T @ r.cov @ T.T
    out_names = [{"a1": "wv", "a2": "xv"}.get(n, n) for n in names]
    sds = np.sqrt(np.maximum(np.diag(cov), 0.0))
    for n, val in (("wv", wv), ("xv", xv)):
        sd = sds[out_names.index(n)]
        if not np.isfinite(sd) or sd > max_rel_sd * abs(val):
            raise IdentificationError(f"Gp fit (resonant): {n} is not identifiable in {f[0]:g}-{f[-1]:g} Hz "
                                      f"({val:.4g} +- {sd:.2g}); measure up to and beyond the velocity loop's "
                                      f"corner (about {wv / (2 * np.pi):.3g} Hz) or use --gp-form lag2")
    if r.scaled and L.variance_known:
        warn_user(f"Gp fit: residual exceeds the stated noise (chi2/dof = {r.chi2 / r.dof:.3g}); "
                    f"intervals widened by {math.sqrt(r.chi2 / r.dof):.3g}x (model error or under-estimated variance)")
    sd_of = dict(zip(out_names, sds))
    params = {"wv": make_param(wv, sd_of["wv"], "rad/s"), "xv": make_param(xv, sd_of["xv"], "1")}
    if fit_gain:
        params["K"] = make_param(K, sd_of["K"], "1")
    if fit_delay:
        params["delay"] = make_param(dl, sd_of.get("delay") if delay_free else None, "s", notes.get("delay", ""))
    G = gp_response(K, a1, a2, w, dl)
    quality = {"chi2": r.chi2, "dof": r.dof, "chi2_per_dof": r.chi2 / r.dof, "covariance_scaled": r.scaled,
               "variance_known": L.variance_known, "nfev": r.nfev, "jacobian_condition": r.cond, "gp_form": "resonant",
               "parametrisation": "fitted in a1 = 2 xv/wv, a2 = 1/wv^2; covariance mapped by the delta method",
               "n_params": len(names), "fit_band_hz": [float(f[0]), float(f[-1])], **fit_quality(f, H, G, v)}
    return FittedModel(form=RESONANT_FORM if (fit_gain or fit_delay) else "1 / (s (s^2/wv^2 + 2 xv s/wv + 1))",
                       params=params, tf=gp_rational(K, a1, a2), delay_s=float(dl), covariance=cov,
                       covariance_params=tuple(out_names), frf=frf_used(L), quality=clean_json(quality),
                       lines_used=tuple(float(x) for x in f), lines_excluded=L.excluded)


def _n_params(m: FittedModel) -> int:
    return len(m.covariance_params)


def fit_gp_form(frf: Any, *, form: str = "lag2", **kw: Any) -> FittedModel:
    """Fit ``Gp~`` in ``form`` (``lag2``, ``resonant`` or ``auto``; module docstring).

    ``auto`` returns the chosen fit with ``quality["form_choice"]``: both forms' chi2, number of
    parameters, AIC, the F-test when nested, the decision and a sentence saying why; the
    warnings (:class:`DualdobWarning`) of the form not chosen are dropped (they are about a model
    not kept); those of the chosen one are raised.

    Raises
    ------
    IdentificationError
        Unknown form, or the chosen fit(s) failing.
    """
    if form not in GP_FORMS:
        raise IdentificationError(f"--gp-form must be one of {', '.join(GP_FORMS)}, not {form!r}")
    if form == "lag2":
        m = fit_gp(frf, **kw)
        return _with_quality(m, {"gp_form": "lag2", "n_params": _n_params(m)})
    if form == "resonant":
        return fit_gp_resonant(frf, **kw)
    with collect_warnings() as w_lag:   # held back: only the kept form's are raised
        lag = fit_gp(frf, **kw)
    try:
        with collect_warnings() as w_res:
            res = fit_gp_resonant(frf, **kw)
    except IdentificationError as exc:
        _raise_all(w_lag)
        why = f"kept lag2: the resonant form is not identifiable here ({exc})"
        return _with_quality(lag, {"gp_form": "lag2", "n_params": _n_params(lag), "form_choice": {
            "criterion": "AIC = chi2 + 2 n_params", "chosen": "lag2", "why": why}})
    # chi2 of the unscaled fits (the AIC needs the likelihood, not the widened intervals)
    c_l, c_r = float(lag.quality["chi2"]), float(res.quality["chi2"])
    n_l, n_r = _n_params(lag), _n_params(res)
    if res.quality.get("variance_known", True):
        aic_l, aic_r = c_l + 2 * n_l, c_r + 2 * n_r
        crit = "AIC = chi2 + 2 n_params (Gaussian line errors of the stated variance)"
    else:
        # relative weights only: the noise level is a parameter too, -2 log L = N log(chi2/N) + const
        N = 2 * len(res.lines_used)
        aic_l, aic_r = N * math.log(c_l / N) + 2 * n_l, N * math.log(c_r / N) + 2 * n_r
        crit = "AIC = N log(chi2/N) + 2 n_params (lines weighted relatively; noise level estimated, N = 2 x lines)"
    choice: dict[str, Any] = {"criterion": crit,
                              "lag2": {"chi2": c_l, "n_params": n_l, "aic": aic_l,
                                       "chi2_per_dof": lag.quality["chi2_per_dof"],
                                       "parametrisation": lag.quality.get("parametrisation")},
                              "resonant": {"chi2": c_r, "n_params": n_r, "aic": aic_r,
                                           "chi2_per_dof": res.quality["chi2_per_dof"]}}
    ftxt = ""
    if n_r > n_l:
        dof = int(res.quality["dof"])
        F = max(c_l - c_r, 0.0) / (n_r - n_l) / (c_r / dof)
        p = float(scipy.stats.f.sf(F, n_r - n_l, dof))
        choice["f_test"] = {"F": F, "dof": [n_r - n_l, dof], "p_value": p,
                            "definition": "F = ((chi2_lag2 - chi2_resonant)/(n_res - n_lag)) / (chi2_resonant/dof_resonant)"}
        ftxt = f"; F-test of the nested forms F = {F:.3g}, p = {p:.2g}"
    chosen = "resonant" if aic_r < aic_l else "lag2"
    choice["chosen"] = chosen
    choice["why"] = (f"{chosen}: AIC {min(aic_l, aic_r):.4g} against {max(aic_l, aic_r):.4g} "
                     f"({'lag2' if chosen == 'resonant' else 'resonant'}); chi2/dof "
                     f"{lag.quality['chi2_per_dof']:.3g} (lag2, {lag.quality.get('parametrisation')}) vs "
                     f"{res.quality['chi2_per_dof']:.3g} (resonant){ftxt}")
    m = res if chosen == "resonant" else lag
    _raise_all(w_res if chosen == "resonant" else w_lag)
    return _with_quality(m, {"gp_form": chosen, "n_params": _n_params(m), "form_choice": choice})


def _raise_all(messages: list[str]) -> None:
    for msg in messages:
        warn_user(msg)


def _with_quality(m: FittedModel, extra: dict[str, Any]) -> FittedModel:

    return replace(m, quality=clean_json({**dict(m.quality), **extra}))
