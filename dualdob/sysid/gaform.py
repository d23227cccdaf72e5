"""``--ga-form``: the structure of ``Ga~`` (paper, ``modes:N``, ``rational:NP/NZ``, ``auto``), its fit,
and the acceptance figures of that fit.

``paper`` is :func:`dualdob.sysid.fit.fit_ga`; the others are
:func:`dualdob.sysid.structfit.fit_structure` (:mod:`dualdob.sysid.structures`). Every fit gets
``quality["ga_form"]`` and ``quality["acceptance"]`` (:mod:`dualdob.sysid.acceptance`), computed
on the fitted lines with the response the fit used (through the hold when it was fitted so).
``auto`` tries :data:`AUTO_CANDIDATES` by the rule of :mod:`dualdob.sysid.criterion` and writes
its choice, the figures of every structure tried and the reason in ``quality["form_choice"]``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from dualdob.discretize import zoh_frequency_response
from dualdob.errors import Worded, collect_warnings, template_of
from dualdob.lti import unstable_poles
from dualdob.modelfile import FittedModel
from dualdob.sweepfile import FRFData

from .acceptance import Acceptance, assess
from .criterion import bic, consistent_with_noise, validation_chi2
from .errors import IdentificationError, warn_user
from .fit import clean_json, fit_ga
from .structfit import fit_structure
from .structures import parse_structure

__all__ = ["fewer_zeros", "fit_ga_form", "rhp_poles", "AUTO_CANDIDATES", "DERIVED_AS_WELL", "model_response",
           "accept", "alternatives_hint", "choose", "adequate", "spanning_zero"]

#: Structures ``--ga-form auto`` tries, in order of their number of parameters (4, 5, 5, 6, 6, 6, 8, 9,
#: 9, 10); at equal size the physical structure first. ``rational:2/2`` holds the rigid body with one
#: pair (``modes:1``), ``rational:3/2`` the paper's form and ``modes:1+lag``, ``rational:4/4`` two pairs.
AUTO_CANDIDATES = ("paper", "modes:1", "rational:2/2", "modes:1+lag", "modes:1+delay", "rational:3/2",
                   "modes:1+spring+lag", "modes:2", "rational:4/4", "modes:2+lag")
#: ``derived`` (the velocity loop from ``Ga~`` and the platform's ``Ca``, ``Cv``: no free parameter)
#: fits the velocity data as well as a fitted structure when it is accepted and its median relative
#: residual is at most this many times the smallest of the accepted fitted structures'.
DERIVED_AS_WELL = 2.0


def model_response(m: FittedModel, freq_hz: np.ndarray) -> np.ndarray:
    """The response of a fitted model at ``freq_hz`` [Hz] as its fit saw it: through the zero-order
    hold when ``quality["sampling_hz"]`` is set, times the fitted and the known dead time."""
    w = 2 * np.pi * np.asarray(freq_hz, float)
    fs = m.quality.get("sampling_hz")
    G = m.tf.freqresp(w) if not fs else zoh_frequency_response(m.tf, w, float(fs))
    delay = m.dead_time_s
    return G * np.exp(-1j * w * delay) if delay else G


def accept(m: FittedModel, name: str) -> tuple[FittedModel, Acceptance]:
    """``m`` with ``quality["acceptance"]`` (:func:`~dualdob.sysid.acceptance.assess` on its lines)."""
    spec = str(m.quality.get("ga_form" if name == "Ga" else "gp_form", ""))
    if m.frf is None:
        a = Acceptance(float("nan"), float("nan"), float("nan"), True, ())
    else:
        a = assess(m.frf.H, model_response(m, m.frf.freq_hz), name=name, structure=spec)
    bad = rhp_poles(m, name)
    if bad.size:
        why = (f"{name} fit ({spec}): unstable, a pole at {complex(bad[0]):.4g} rad/s in the right half-plane; "
               f"the {'plant' if name == 'Ga' else 'velocity loop'} is stable: choose another structure")
        a = replace(a, accepted=False, reasons=a.reasons + (why,))
    return replace(m, quality=clean_json({**dict(m.quality), "acceptance": a.to_json()})), a


def rhp_poles(m: FittedModel, name: str) -> np.ndarray:
    """The poles of ``m`` [rad/s] in the right half-plane (``Gp``: the integrator at 0 allowed).

    The objects are stable closed loops or plants (``Gp~`` with its integrator): a free rational can
    place a pole in the right half-plane and then describes no such object. The other structures
    are stable by their bounds; their roots are not recomputed from expanded coefficients.
    """
    spec = str(m.quality.get("ga_form" if name == "Ga" else "gp_form", ""))
    return unstable_poles(m.tf, allow_origin=(name == "Gp")) if spec.startswith("rational") else np.zeros(0)


def _fit_one(frf: Any, spec: str, kw: Mapping[str, Any]) -> FittedModel:
    if spec == "paper":
        m = fit_ga(frf, **kw)
        return replace(m, quality={**dict(m.quality), "ga_form": "paper", "n_params": len(m.covariance_params)})
    kw2 = {k: v for k, v in kw.items() if k in ("band_hz", "sampling_hz", "known_delay_s", "min_lines", "max_rel_sd")}
    return fit_structure(frf, parse_structure(spec), **kw2)


def spanning_zero(m: FittedModel) -> list[str]:
    """The fitted parameters of ``m`` whose 95 % interval holds 0: the data do not tell them from
    zero (an over-parameterised structure, e.g. a ``rational`` fit with a near pole-zero cancellation).
    Parameters carrying a note (fixed, one-sided, already warned about) are not counted.

    Examples
    --------
    >>> from dualdob.lti import Rational
    >>> from dualdob.modelfile import Param
    >>> m = FittedModel("f", {"b0": Param(1.0, "1", (-0.5, 2.5)), "a0": Param(2.0, "1", (1.0, 3.0))}, Rational([1.0], [1.0]))
    >>> spanning_zero(m)
    ['b0']
    """
    return [k for k, p in m.params.items() if not p.note and p.ci95 is not None and p.ci95[0] < 0 < p.ci95[1]]


def choose(fits: Sequence[tuple[str, FittedModel, Acceptance]], validation: FRFData | None,
           name: str, stopped: bool = False) -> tuple[int, dict[str, Any]]:
    """Index of the chosen fit among ``fits`` and the ``form_choice`` record (criterion module).

    ``stopped``: the search stopped at the last of ``fits``, accepted and within the noise.
    Among the accepted structures those with parameters whose intervals hold 0
    (:func:`spanning_zero`) are passed over while another is accepted; by BIC, ``derived`` is kept
    when it fits as well (:data:`DERIVED_AS_WELL`).
    """
    rows = []
    for spec, m, a in fits:
        q = m.quality
        n_real = 2 * len(m.lines_used)
        crit = bic(float(q["chi2"]), int(q.get("n_params", len(m.covariance_params))), n_real,
                   bool(q.get("variance_known", True)))
        row = {"structure": spec, "chi2": q["chi2"], "chi2_per_dof": q["chi2_per_dof"],
               "n_params": q.get("n_params"), "bic": crit, "fit_percent": a.fit_percent,
               "median_rel_error": a.median_rel_error, "runs_p_value": a.runs_p_value, "accepted": a.accepted,
               "spanning_zero": spanning_zero(m), "stable": not rhp_poles(m, name).size}
        if validation is not None and m.frf is not None:
            f = np.asarray(validation.freq_hz, float)
            lo, hi = m.quality["fit_band_hz"]
            keep = (f >= lo) & (f <= hi)
            if keep.any():
                Hv = np.asarray(validation.H)[keep] / ((2j * np.pi * f[keep]) if name == "Gp" else 1.0)
                vv = None if validation.variance is None else np.asarray(validation.variance)[keep] / (
                    (2 * np.pi * f[keep]) ** 2 if name == "Gp" else 1.0)
                row["validation_chi2"] = validation_chi2(Hv, model_response(m, f[keep]), vv)
        rows.append(row)
    key = "validation_chi2" if rows and all("validation_chi2" in r for r in rows) else "bic"
    ok = [i for i, r in enumerate(rows) if r["accepted"]]
    firm = [i for i in ok if not rows[i]["spanning_zero"]]
    # an unstable fit describes no plant: never chosen while a stable one was fitted
    stable = [i for i, r in enumerate(rows) if r["stable"]]
    pool = firm or ok or stable or list(range(len(rows)))
    k = len(rows) - 1 if (stopped and key == "bic") else min(pool, key=lambda i: rows[i][key])
    as_well = _derived_as_well(rows, pool) if key == "bic" else None
    crit = (Worded("validation chi2 = sum |H_val - G|^2 / v_val on the {identify.validation} lines in the band")
            if key == "validation_chi2" else "BIC = chi2 + n_params log(2 x lines) (relative weights: 2L log(chi2/2L) + n_params log(2L))")
    last = rows[-1]
    passed = [r["structure"] for i, r in enumerate(rows) if i in ok and i not in pool]
    over = ("; passed over for parameters whose 95 % intervals hold 0: "
            + ", ".join(f"{r['structure']} ({', '.join(r['spanning_zero'])})" for r in rows if r["structure"] in passed)
            if passed else "")
    if as_well is not None:
        d, best = as_well
        k = d
        why = (f"derived: accepted (fit {rows[d]['fit_percent']:.4g} %), no free parameter, and it fits the velocity data "
               f"as well as the fitted structures: median relative residual {rows[d]['median_rel_error']:.3g} <= "
               f"{DERIVED_AS_WELL:g} x {rows[best]['median_rel_error']:.3g} ({rows[best]['structure']}, the smallest among "
               f"the accepted fitted structures)")
    elif stopped and key == "bic":
        why = (f"{last['structure']}: the first structure, in order of size, that is accepted (fit "
               f"{last['fit_percent']:.4g} %) with a residual within the noise (chi2/dof {last['chi2_per_dof']:.3g})")
    else:
        others = ", ".join(f"{r['structure']} {r[key]:.5g}" for i, r in enumerate(rows) if i != k)
        among = "accepted " if ok else ("stable " if stable and len(stable) < len(rows) else "")
        unstable = [r["structure"] for r in rows if not r["stable"]]
        why = (f"{rows[k]['structure']}: smallest {key.replace('_', ' ')} {rows[k][key]:.5g} among the "
               f"{among}structures tried (others: {others or 'none'})"
               + (f"; unstable, passed over: {', '.join(unstable)}" if unstable else ""))
    return k, {"criterion": crit, "rule": "in order of size; stop at the first accepted fit within the noise "
               "(P(chi2) >= 0.001) whose parameters' 95 % intervals exclude 0, else the smallest criterion among the "
               "accepted (those with parameters whose intervals hold 0 only when no other is accepted); by BIC, derived "
               f"(Gp) when accepted with a median relative residual <= {DERIVED_AS_WELL:g}x the best accepted fitted one",
               "tried": rows, "chosen": rows[k]["structure"], "why": why + over}


def _derived_as_well(rows: Sequence[Mapping[str, Any]], pool: Sequence[int]) -> tuple[int, int] | None:
    """``(index of derived, index of the best fitted)`` when ``derived`` fits as well
    (:data:`DERIVED_AS_WELL`), else None."""
    d = next((i for i, r in enumerate(rows) if r["structure"] == "derived"), None)
    if d is None or not rows[d]["accepted"]:
        return None
    fitted = [i for i in pool if i != d]
    if not fitted:
        return None
    best = min(fitted, key=lambda i: rows[i]["median_rel_error"])
    if rows[d]["median_rel_error"] <= DERIVED_AS_WELL * rows[best]["median_rel_error"]:
        return d, best
    return None


def adequate(m: FittedModel) -> bool:
    """Whether the fit's residual is within the stated noise (:func:`~dualdob.sysid.criterion.consistent_with_noise`)."""
    q = m.quality
    return consistent_with_noise(float(q["chi2"]), int(q["dof"]), bool(q.get("variance_known", True)))

def fewer_zeros(spec: str, spanning: Sequence[str]) -> str | None:
    """The structure to try after ``rational:NP/NZ`` whose leading numerator coefficient ``bNZ`` the
    data do not tell from 0 (its 95 % interval holds 0): the same poles with one zero fewer,
    ``rational:NP/(NZ-1)`` (and the same suffix); None for any other structure or coefficient.

    Passing over such a fit (:func:`choose`) without trying the structure it points to leaves
    ``auto`` with the next smaller structure that is not over-parameterised, which may miss the
    lines (the velocity record of docs/experiment.md, step 7: ``resonant`` at chi2/dof 571 without
    this step, ``rational:4/1`` at 0.761 with it).

    Examples
    --------
    >>> fewer_zeros("rational:4/2", ["b2"]), fewer_zeros("rational:4/2", ["a1"]), fewer_zeros("lag2", ["K"])
    ('rational:4/1', None, None)
    >>> fewer_zeros("rational:3/1+delay", ["b1", "b0"])
    'rational:3/0+delay'
    """
    if not spec.startswith("rational:"):
        return None
    st = parse_structure(spec)
    if st.n_zeros < 1 or f"b{st.n_zeros}" not in spanning:
        return None
    return replace(st, n_zeros=st.n_zeros - 1).spec


def choose_structure(candidates: Sequence[str], fit_one: Callable[[str], FittedModel], name: str,
                     validation: FRFData | None, *, reduce_zeros: bool = False) -> FittedModel:
    """``auto``: fit the candidate structures in order, stop at the first accepted one that is
    within the noise (without a validation set), and keep the one :func:`choose` picks, with its
    record in ``quality["form_choice"]``; only the chosen fit's warnings are raised.

    ``reduce_zeros``: without a validation set, after a ``rational`` fit whose leading numerator
    coefficient spans 0, try :func:`fewer_zeros`'s structure next (once each).

    Raises
    ------
    IdentificationError
        No candidate could be fitted.
    """
    fits: list[tuple[str, FittedModel, Acceptance]] = []
    held: list[list[str]] = []
    errors: list[str] = []
    stopped = False
    queue = list(candidates)
    for spec in queue:      # the loop sees what reduce_zeros inserts after the current structure
        try:
            with collect_warnings() as got:
                m, a = accept(fit_one(spec), name)
        except IdentificationError as exc:
            errors.append(Worded(f"{spec}: {template_of(exc, of='identify')}"))
            continue
        fits.append((spec, m, a))
        held.append(list(got))
        if a.accepted and adequate(m) and validation is None and not spanning_zero(m):
            stopped = True
            break
        # not with a validation set: its criterion has no price on size, and each structure added is
        # one more chance for the noise to pick a larger one (docs/identification.md's validated Gp:
        # rational:4/1 30.6 against derived 33.3, where the chi2's sampling sd on 40 dof is about 9)
        fewer = fewer_zeros(spec, spanning_zero(m)) if reduce_zeros and validation is None else None
        if fewer is not None and fewer not in queue:
            queue.insert(queue.index(spec) + 1, fewer)
    if not fits:
        raise IdentificationError.on(None, f"{name} fit ({{identify.{name.lower()}_form}} auto): no structure could be "
                                     "fitted: " + "; ".join(template_of(e) for e in errors))
    k, choice = choose(fits, validation, name, stopped)
    if errors:
        choice["not_fitted"] = errors
    for msg in held[k]:
        warn_user(msg)
    m = fits[k][1]
    return replace(m, quality=clean_json({**dict(m.quality), "form_choice": choice}))



def fit_ga_form(frf: Any, *, form: str = "paper", validation: FRFData | None = None,
                candidates: Sequence[str] = AUTO_CANDIDATES, **kw: Any) -> FittedModel:
    """Fit ``Ga~`` in ``form`` (``paper``, ``modes:...``, ``rational:...`` or ``auto``).

    Parameters
    ----------
    frf : FRFEstimate or FRFData
        Measured ``a/u`` [rad/s^2/V].
    form : str
        The structure (module docstring of :mod:`dualdob.sysid.structures`).
    validation : FRFData, optional
        A second measurement of the same object: ``auto`` then chooses by its residual.
    candidates : sequence of str
        What ``auto`` tries, in this order.
    **kw
        ``band_hz``, ``fixed``, ``known_delay_s``, ``sampling_hz``, ``min_lines``, ``max_rel_sd``
        as for :func:`dualdob.sysid.fit.fit_ga` (``fixed`` applies to ``paper`` only).

    Returns
    -------
    FittedModel
        With ``quality["ga_form"]``, ``quality["acceptance"]`` and, for ``auto``,
        ``quality["form_choice"]``.

    Raises
    ------
    IdentificationError
        An unknown structure, or the fit failing (for ``auto``: every structure failing).
    """
    if form != "auto":
        if form != "paper":
            parse_structure(form)
        m, _ = accept(_fit_one(frf, form, kw), "Ga")
        return m
    return choose_structure(candidates, lambda spec: _fit_one(frf, spec, kw), "Ga", validation)


def alternatives_hint(frf: Any, refused: str, name: str, fit_other: Any, candidates: Sequence[str]) -> str:
    """``"; ... {ga_form} modes:1 fits with 99.2 %"`` naming the first of ``candidates`` (in order of
    size) that is accepted, else ``""``: a piece of a message template (the option as its field,
    :meth:`dualdob.errors.DualdobInputError.on`).

    ``fit_other(spec)`` fits one structure (warnings are dropped: the hint is a suggestion).
    """
    best: tuple[float, str] | None = None
    for spec in candidates:                   # in order of size: the smallest structure that is accepted
        if spec == refused:
            continue
        try:
            with collect_warnings():
                m = fit_other(spec)
        except IdentificationError:
            continue
        a = m.quality.get("acceptance", {})
        if a.get("accepted") and not rhp_poles(m, name).size:
            best = (float(a["fit_percent"]), spec)
            break
    if best is None:
        return ""
    opt = "{ga_form}" if name == "Ga" else "{gp_form}"          # a template's field (DualdobInputError.on)
    return f"; the structure may be the cause: {opt} {best[1]} fits with {best[0]:.1f} %"
