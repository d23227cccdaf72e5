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

Further structures: ``rational:NP/NZ`` of the velocity object ``w/v`` (``Gp~ = R(s)/s``,
:mod:`dualdob.sysid.structures`), and ``derived``: ``Gp~`` computed from the fitted ``Ga~`` and the
platform's ``Ca``, ``Cv`` by the exact velocity-loop algebra (:func:`derived_gp`), no free
parameter, checked against the velocity lines when there are any and used when there are none.

``auto`` (the default) tries :data:`GP_AUTO_CANDIDATES` in order of size by the rule and the
criterion (BIC, or the validation residual) of :mod:`dualdob.sysid.criterion`; the decision, the
figures of every structure tried and the reason go in ``quality["form_choice"]``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Mapping, Sequence

import numpy as np

from dualdob.lti import Rational
from dualdob.modelfile import FittedModel
from dualdob.velocity import DERIVED_GP_FORM, derived_gp

from .errors import IdentificationError, warn_user
from .fit import clean_json, fit_gp, fit_quality, frf_used, make_param, select_lines, sk_fit, velocity_to_position
from .forms import gp_jacobian, gp_rational, gp_response
from .gaform import accept, choose_structure
from .structfit import fit_structure
from .structures import parse_structure
from .wls import weighted_fit

__all__ = ["GP_FORMS", "GP_AUTO_CANDIDATES", "RESONANT_FORM", "fit_gp_resonant", "fit_gp_form", "resonant_from_a",
           "derived_gp", "fit_gp_derived"]

GP_FORMS = ("lag2", "resonant", "derived", "auto")
#: Structures ``--gp-form auto`` tries, in order of their number of parameters (``rational`` of ``w/v``).
GP_AUTO_CANDIDATES = ("derived", "lag2", "resonant", "rational:3/1", "rational:4/2", "rational:5/3")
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
            raise IdentificationError.on(None, f"Gp fit (resonant): {n} is not identifiable in {f[0]:g}-{f[-1]:g} Hz "
                                         f"({val:.4g} +- {sd:.2g}); measure up to and beyond the velocity loop's "
                                         f"corner (about {wv / (2 * np.pi):.3g} Hz) or use {{gp_form}} lag2")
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


def fit_gp_derived(frf: Any, Ga: Rational, Ca: Rational, Cv: Rational, delay_s: float = 0.0, *,
                   band_hz: tuple[float, float] | None = None, from_velocity: bool = True, min_lines: int = 6) -> FittedModel:
    """The derived ``Gp~`` (:func:`derived_gp`, ``Ga~`` with its dead time ``delay_s`` [s]), with its
    residual on the velocity lines when ``frf`` is given (no free parameter: ``chi2`` has ``2 K``
    degrees of freedom) and without when it is None."""
    tf = derived_gp(Ga, Ca, Cv, delay_s)
    form = DERIVED_GP_FORM
    q: dict[str, Any] = {"gp_form": "derived", "n_params": 0, **({"Ga_delay_s": float(delay_s)} if delay_s else {})}
    if frf is None:
        q["note"] = "no velocity data: Gp~ derived from the fitted Ga~ and the platform's Ca, Cv, unchecked"
        return FittedModel(form=form, params={}, tf=tf, quality=clean_json(q))
    src = velocity_to_position(frf) if from_velocity else frf
    L = select_lines(src, band_hz, what="Gp fit", min_lines=min_lines)
    f = L.freq_hz
    G = tf.freqresp(2 * np.pi * f)
    chi2 = float(np.sum(np.abs(L.H - G) ** 2 / L.variance))
    dof = 2 * f.size
    q.update({"chi2": chi2, "dof": dof, "chi2_per_dof": chi2 / dof, "covariance_scaled": False,
              "variance_known": L.variance_known, "fit_band_hz": [float(f[0]), float(f[-1])],
              **fit_quality(f, L.H, G, L.variance)})
    return FittedModel(form=form, params={}, tf=tf, quality=clean_json(q), frf=frf_used(L),
                       lines_used=tuple(float(x) for x in f), lines_excluded=L.excluded)


def _fit_gp_one(frf: Any, form: str, derived: tuple[Any, ...] | None, kw: Mapping[str, Any]) -> FittedModel:
    if form == "lag2":
        m = fit_gp(frf, **kw)
        return _with_quality(m, {"gp_form": "lag2", "n_params": _n_params(m)})
    if form == "resonant":
        m = fit_gp_resonant(frf, **kw)
        return _with_quality(m, {"n_params": _n_params(m)})
    if form == "derived":
        if derived is None:
            raise IdentificationError.on(None, "{gp_form} derived needs a Ga~ fit and the platform's Ca, Cv (an acceleration "
                                                "experiment and {platform})")
        return fit_gp_derived(frf, *derived, **{k: kw[k] for k in ("band_hz", "from_velocity") if k in kw})
    st = parse_structure(form, option="gp_form")          # its gain is free: fit_gain changes nothing
    st = replace(st, integrator=True, delay=st.delay or bool(kw.get("fit_delay")))
    return fit_structure(frf, st, band_hz=kw.get("band_hz"), what="Gp fit", gain_unit="1",
                         from_velocity=kw.get("from_velocity", True), min_lines=kw.get("min_lines", 6))


def fit_gp_form(frf: Any, *, form: str = "auto", derived: tuple[Any, ...] | None = None,
                validation: Any = None, candidates: Sequence[str] = GP_AUTO_CANDIDATES, **kw: Any) -> FittedModel:
    """Fit ``Gp~`` in ``form``: ``lag2``, ``resonant``, ``rational:NP/NZ`` (of the velocity object ``w/v``,
    ``Gp~ = R/s``), ``derived`` or ``auto``.

    Parameters
    ----------
    frf : FRFEstimate or FRFData or None
        The velocity experiment (None: only ``derived`` is possible, and ``auto`` gives it).
    form : str
    derived : (Ga, Ca, Cv) or (Ga, Ca, Cv, delay_s), optional
        The fitted ``Ga~`` (with its dead time [s]) and the platform's controllers, for ``derived``
        (:func:`derived_gp`).
    validation : FRFData, optional
        A second velocity measurement: ``auto`` then chooses by its residual.
    candidates : sequence of str
        What ``auto`` tries (``derived`` only when ``derived`` is given), in this order.
    **kw
        ``fit_gain``, ``fit_delay``, ``band_hz``, ``from_velocity``, ``min_lines``, ``max_rel_sd``
        (:func:`dualdob.sysid.fit.fit_gp`).

    Returns
    -------
    FittedModel
        With ``quality["gp_form"]``, ``quality["acceptance"]`` and (``auto``) ``quality["form_choice"]``:
        every structure tried with its chi2, BIC, fit % and acceptance, the choice and why
        (the rule of :mod:`dualdob.sysid.criterion`). Warnings of the structures not chosen are dropped.

    Raises
    ------
    IdentificationError
        Unknown form, or the fit(s) failing.
    """
    if form not in GP_FORMS and not form.startswith("rational:"):
        raise IdentificationError.on(None, f"{{gp_form}} must be one of {', '.join(GP_FORMS)} or rational:NP/NZ, not {form!r}")
    if frf is None:
        if form not in ("auto", "derived") or derived is None:
            raise IdentificationError.on(None, f"{{gp_form}} {form}: no velocity data; without them only {{gp_form}} derived (from "
                                         "Ga~ and the platform's Ca, Cv) gives Gp~")
        return _fit_gp_one(None, "derived", derived, kw)
    if form != "auto":
        return accept(_fit_gp_one(frf, form, derived, kw), "Gp")[0]
    usable = [c for c in candidates if c != "derived" or derived is not None]
    return choose_structure(usable, lambda spec: _fit_gp_one(frf, spec, derived, kw), "Gp", validation,
                            reduce_zeros=True)


def _with_quality(m: FittedModel, extra: dict[str, Any]) -> FittedModel:
    return replace(m, quality=clean_json({**dict(m.quality), **extra}))
