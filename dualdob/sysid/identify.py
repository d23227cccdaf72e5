"""``identify``: FRFs of a sweep file, fits of ``Ga~`` and ``Gp~``, the velocity cross-check.

Cross-check: the velocity-loop object predicted from the fitted ``Ga~`` and the platform's
``Ca``, ``Cv``, ``w/v = (Ga~ Ca Cv / s) / (1 + Ga~ Ca + Ga~ Ca Cv / s)``, is compared with the
measured ``/velocity`` FRF on the lines whose own relative noise is below a third of the
tolerance. The statistic is the largest relative difference ``|pred - meas| / |meas|``; past
``crosscheck_tol`` (default 0.10: about 0.8 dB or 5.7 degrees) a warning says so. It tests
the acceleration fit against an independent experiment, and the platform file's controllers
against the hardware.

Nonlinear distortion: a periodic experiment over two or more periods whose design leaves bins of
its band empty (odd, odd-odd or sparse multisines) gets the levels at those bins against the noise
(:mod:`dualdob.sysid.distortion`) over the fit's band, as ``Identification.distortion`` (and in
model.json's ``diagnostics["frf"][name]["distortion"]``), and a warning when the distortion
dominates the noise.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from dualdob.errors import Worded, collect_warnings, template_of
from dualdob.modelfile import ModelFile
from dualdob.sweepfile import SweepFile
from dualdob.velocity import velocity_response

from .distortion import DistortionSummary, distortion_warning, summarise_distortion
from .errors import IdentificationError
from .fit import clean_json
from .frf import FRFEstimate, estimate_frf
from .gaform import AUTO_CANDIDATES, alternatives_hint, fit_ga_form
from .gpform import GP_AUTO_CANDIDATES, fit_gp_form
from .plausibility import LIKELY_CAUSE, implausibility
from .quantity import (
    EXPERIMENT_QUANTITY,
    OutputQuantity,
    accel_slopes,
    check_quantity,
    conversion_order,
    output_quantity,
    to_object,
    velocity_slopes,
)
from .sampling import ZOH_BAND_FRACTION, resolve_sampling

_log = logging.getLogger(__name__)

__all__ = ["Identification", "CrossCheck", "identify", "cross_check"]


@dataclass(frozen=True)
class CrossCheck:
    """Predicted vs measured velocity object.

    Attributes
    ----------
    freq_hz : ndarray
        Lines compared [Hz].
    predicted, measured : ndarray
    max_rel_error : float
    rms_rel_error : float
    worst_freq_hz : float
    tolerance : float
    ok : bool
    """

    freq_hz: np.ndarray
    predicted: np.ndarray
    measured: np.ndarray
    max_rel_error: float
    rms_rel_error: float
    worst_freq_hz: float
    tolerance: float
    ok: bool

    def to_json(self) -> dict[str, Any]:
        return {"max_rel_error": self.max_rel_error, "rms_rel_error": self.rms_rel_error,
                "worst_freq_hz": self.worst_freq_hz, "tolerance": self.tolerance, "ok": self.ok,
                "n_lines": int(self.freq_hz.size),
                "statistic": "max |pred - meas| / |meas| over velocity lines with relative noise < tol/3"}


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    model : ModelFile
        What ``model.json`` holds.
    frf : dict of str to FRFEstimate
        The nonparametric estimate of each experiment.
    warnings : list of str
    cross_check : CrossCheck or None
    truth_check : dict
        When the sweep carries ``/truth``: per ``Ga`` parameter the relative error and whether
        the 95 % interval covers the truth.
    distortion : dict of str to DistortionSummary
        Per periodic experiment with empty bins: the nonlinear-distortion levels against the
        noise over the fit's band (:mod:`dualdob.sysid.distortion`).
    """

    model: ModelFile
    frf: Mapping[str, FRFEstimate]
    warnings: list[str] = field(default_factory=list)
    cross_check: CrossCheck | None = None
    truth_check: Mapping[str, Any] = field(default_factory=dict)
    distortion: Mapping[str, DistortionSummary] = field(default_factory=dict)


def cross_check(Ga: Any, Ca: Any, Cv: Any, velocity: FRFEstimate, *, tol: float = 0.10,
                delay_s: float = 0.0) -> CrossCheck | None:
    """Compare the velocity object predicted from ``Ga`` (a Rational, with its dead time ``delay_s`` [s])
    with the measured one."""
    f = np.asarray(velocity.freq_hz, float)
    H = np.asarray(velocity.H, complex)
    if velocity.variance is not None:
        good = np.sqrt(velocity.variance) / np.abs(H) < tol / 3
    else:
        good = np.ones(f.size, bool)
    if not good.any():
        return None
    pred = velocity_response(Ga, Ca, Cv, 2 * np.pi * f[good], delay_s)
    rel = np.abs(pred - H[good]) / np.abs(H[good])
    k = int(np.argmax(rel))
    return CrossCheck(f[good], pred, H[good], float(rel[k]), float(np.sqrt(np.mean(rel**2))), float(f[good][k]),
                      float(tol), bool(rel[k] <= tol))


def _quantity_tests(frfs: Mapping[str, FRFEstimate], outputs: Mapping[str, OutputQuantity],
                    band_ga_hz: tuple[float, float] | None, band_gp_hz: tuple[float, float] | None, sampled: bool,
                    force: bool, ga_form: str = "paper") -> tuple[dict[str, Any], list[str]]:
    """The slope test of every experiment's lines in its band (:func:`~dualdob.sysid.quantity.check_quantity`),
    with the slopes ``ga_form`` allows for the acceleration object: its record per experiment, and the
    refusals that ``force`` turned into warnings."""
    bands = {"acceleration": band_ga_hz, "velocity": band_gp_hz}
    doc: dict[str, Any] = {}
    forced: list[str] = []
    for name, E in frfs.items():
        target = EXPERIMENT_QUANTITY.get(name, name)
        oq = outputs.get(name) or output_quantity(target)
        f, H = np.asarray(E.freq_hz, float), np.asarray(E.H)
        band = bands.get(name)
        if band is not None:
            m = (f >= band[0]) & (f <= band[1])
            f, H = f[m], H[m]
        if name == "acceleration":
            def slopes(below: bool) -> tuple[float, ...]:
                return accel_slopes(ga_form, below_resonance=below, sampled=sampled)
        else:
            def slopes(below: bool) -> tuple[float, ...]:
                return velocity_slopes(below_resonance=below)
        try:
            st = check_quantity(f, H, oq.quantity, slopes, target=target,
                                structure="the paper's form" if name == "acceleration" else "a closed velocity loop")
        except IdentificationError as exc:
            if not force:
                raise IdentificationError.on(None, f"{exc.template}; {{force}} fits it anyway") from None
            forced.append(Worded(template_of(exc, of='identify')))
            st = None
        doc[name] = {**oq.to_json(), "slope_test": None if st is None else st.to_json()}
    return doc, forced


def identify(sweep: SweepFile, *, platform: Any = None, band_ga_hz: tuple[float, float] | None = None,
             band_gp_hz: tuple[float, float] | None = None, fit_gain: bool = False, fit_delay: bool = False,
             fix_ta_s: float | None = None, sampling: str = "auto", coherence_min: float = 0.5,
             period_samples: int | None = None, crosscheck_tol: float = 0.10, nperseg: int | None = None,
             assumptions: Mapping[str, Any] | None = None, gp_form: str = "auto", force: bool = False,
             frfs: Mapping[str, FRFEstimate] | None = None, outputs: Mapping[str, OutputQuantity] | None = None,
             hold_known: bool = True, ga_form: str = "paper", validation_frfs: Mapping[str, Any] | None = None,
             derive_gp: bool = False) -> Identification:
    """Identify ``Ga~`` (from ``/acceleration``) and ``Gp~`` (from ``/velocity``) of a sweep.

    Parameters
    ----------
    sweep : SweepFile
        From :func:`dualdob.sweepfile.read_sweep` or a reader of this package.
    platform : Platform, optional
        Gives ``Ca``, ``Cv`` for the cross-check.
    band_ga_hz, band_gp_hz : (float, float), optional
        Fit bands [Hz].
    fit_gain, fit_delay : bool
        Fit ``K`` and a dead time in ``Gp~``.
    fix_ta_s : float, optional
        Fix ``Ta`` [s].
    sampling : {"auto", "zoh", "none"}
        ``zoh``: fit the zero-order-hold sampled response of ``Ga~`` at the experiment's ``fs``
        (DAC-driven plant, sampled accelerometer); ``none``: the continuous ``Ga~(j w)``;
        ``auto``: :func:`~dualdob.sysid.sampling.resolve_sampling` (``zoh`` for time series whose
        hold is known, and whenever the fit band reaches a tenth of the Nyquist rate; the choice
        and its reason go to ``diagnostics["sampling"]``).
    coherence_min, period_samples, nperseg : see :func:`estimate_frf`.
    crosscheck_tol : float
        Largest relative disagreement of the cross-check before a warning.
    assumptions : mapping, optional
        Recorded in ``diagnostics`` (e.g. an assumed sample rate).
    gp_form : str
        Structure of ``Gp~``: ``auto`` (default), ``lag2``, ``resonant``, ``rational:NP/NZ``,
        ``derived`` (:mod:`dualdob.sysid.gpform`).
    force : bool
        Keep a fit that the acceptance test (:mod:`dualdob.sysid.acceptance`) or
        :func:`~dualdob.sysid.plausibility.implausibility` refuses, with its reasons as warnings
        (``diagnostics["forced"]``).
    frfs : mapping, optional
        FRF estimates to fit instead of estimating them from ``sweep`` (e.g. merged experiments,
        :func:`dualdob.sysid.merge.merge_frfs`); ``sweep`` then only gives the sampling rate,
        truth and source.
    outputs : mapping of str to OutputQuantity, optional
        What the output of an experiment measures when it is not the experiment's own quantity
        (``--output-quantity``, ``--output-unit``): its lines are converted to the object's
        (:func:`dualdob.sysid.quantity.to_object`; through a zero-order hold the hold is divided
        out and ``Ga~`` fitted as continuous). Every experiment's lines pass the slope test
        (:func:`~dualdob.sysid.quantity.check_quantity`) first.
    hold_known : bool
        The time series were recorded with a DAC-held input (a sweep file); False for files
        that do not say (UFF, MAT, text).
    ga_form : str
        Structure of ``Ga~``: ``paper`` (default), ``modes:N[+spring][+lag][+delay]``,
        ``rational:NP/NZ[+delay]`` or ``auto`` (:mod:`dualdob.sysid.gaform`).
    validation_frfs : mapping, optional
        FRFs of a second data set by experiment: ``auto`` structures are chosen by their
        residual on it (:mod:`dualdob.sysid.criterion`).
    derive_gp : bool
        Without velocity data, give ``Gp~`` derived from ``Ga~`` and ``platform``'s ``Ca``, ``Cv``
        (``gp_form`` ``auto`` or ``derived``); the caller says whether the platform is the rig's.

    Raises
    ------
    IdentificationError
        No experiment to fit, a fit that the data cannot support, or (without ``force``) an
        implausible fit, with the likely cause.
    """
    if sampling not in ("auto", "zoh", "none"):
        raise IdentificationError(f"sampling must be auto, zoh or none, not {sampling!r}")
    warns: list[str] = []
    if frfs is None:
        frfs = {}
        for name, e in sweep.experiments.items():
            frfs[name] = estimate_frf(e, coherence_min=coherence_min, period_samples=period_samples, nperseg=nperseg)
            _log.info("%s: %s FRF, %d lines, %d excluded", name, frfs[name].method, frfs[name].freq_hz.size,
                      len(frfs[name].excluded))
    frfs = dict(frfs)
    if not frfs:
        raise IdentificationError(f"{sweep.source}: no experiment to identify")
    ga = gp = None
    diag: dict[str, Any] = {"frf": {}, "assumptions": dict(assumptions or {})}
    for name, E in frfs.items():
        diag["frf"][name] = {"method": E.method, "n_lines": int(E.freq_hz.size), "n_excluded": len(E.excluded),
                             "notes": list(E.notes)}
    use_zoh, e = False, None
    if "acceleration" in frfs:
        e = sweep.experiments["acceleration"]
        from_ts = e.input is not None and e.fs_hz is not None and frfs["acceleration"].method not in ("file", "merged")
        fa = np.asarray(frfs["acceleration"].freq_hz, float)
        top = float(band_ga_hz[1]) if band_ga_hz is not None else (float(fa.max()) if fa.size else 0.0)
        use_zoh, zoh_why = resolve_sampling(sampling, from_ts=from_ts, hold_known=hold_known, fs_hz=e.fs_hz,
                                            band_top_hz=top)
        diag["sampling"] = {"zoh": use_zoh, "requested": sampling, "hold_known": bool(hold_known and from_ts),
                            "why": zoh_why}
    # data with a rate may be held and sampled: their aliases count in the slope test
    sampled = bool(e is not None and e.fs_hz)
    diag["output_quantity"], quantity_forced = _quantity_tests(frfs, outputs or {}, band_ga_hz, band_gp_hz, sampled,
                                                               force, ga_form)
    if "acceleration" in frfs:
        assert e is not None
        oq = (outputs or {}).get("acceleration")
        if oq is not None:
            # through a hold, a converted output leaves the continuous object (sysid.quantity)
            dehold = use_zoh and conversion_order("acceleration", oq.quantity) != 0
            frfs["acceleration"] = to_object(frfs["acceleration"], oq, "acceleration",
                                             hold_fs_hz=float(e.fs_hz) if dehold else None)
            if dehold:
                use_zoh = False
                diag["sampling"]["hold_divided"] = True
                diag["sampling"]["why"] = Worded(f"{template_of(diag['sampling']['why'])}; the {oq.quantity} lines, "
                                                 "converted, were divided by the hold kernel and fitted as continuous")
        vfa = (validation_frfs or {}).get("acceleration")
        ga_kw: dict[str, Any] = dict(band_hz=band_ga_hz, sampling_hz=float(e.fs_hz) if use_zoh else None)
        try:
            with collect_warnings() as got:
                ga = fit_ga_form(frfs["acceleration"], form=ga_form, fixed=None if fix_ta_s is None else {"Ta": fix_ta_s},
                                 validation=None if vfa is None else _frfdata(vfa), **ga_kw)
        except IdentificationError as exc:
            if ga_form == "auto":
                raise
            hint = alternatives_hint(frfs["acceleration"], ga_form, "Ga",
                                     lambda sp: fit_ga_form(frfs["acceleration"], form=sp, **ga_kw), AUTO_CANDIDATES)
            raise IdentificationError.on(None, f"{exc.template}{hint}") from None
        warns += got
    if ga is not None:
        _log.info("Ga fit: %s", ", ".join(f"{k}={p.value:.6g}" for k, p in ga.params.items()))
    if "velocity" in frfs and (outputs or {}).get("velocity") is not None:
        frfs["velocity"] = to_object(frfs["velocity"], outputs["velocity"], "velocity")
    derived = None if (ga is None or platform is None) else (ga.tf, platform.Ca, platform.Cv, ga.dead_time_s)
    gpkw: dict[str, Any] = dict(fit_gain=fit_gain, fit_delay=fit_delay, band_hz=band_gp_hz)
    if "velocity" in frfs:
        vfv = (validation_frfs or {}).get("velocity")
        with collect_warnings() as got:
            gp = fit_gp_form(frfs["velocity"], form=gp_form, derived=derived,
                             validation=None if vfv is None else _frfdata(vfv), **gpkw)
        warns += got
    elif derived is not None and (gp_form == "derived" or (gp_form == "auto" and derive_gp)):
        gp = fit_gp_form(None, form="derived", derived=derived)
        warns.append("Gp~ derived from the fitted Ga~ and the platform's Ca, Cv (no velocity data to check it)")
    dist = _distortion(frfs, ga, gp)
    for name, ds in dist.items():
        diag["frf"][name]["distortion"] = ds.to_json()
        w = distortion_warning(name, ds)
        if w:
            warns.append(w)
    forced: list[str] = list(quantity_forced)
    for nm, m, exp in (("Ga", ga, "acceleration"), ("Gp", gp, "velocity")):
        if m is None:
            continue
        why = list(m.quality.get("acceptance", {}).get("reasons", [])) + implausibility(nm, m, exp)
        if why and not force:
            hint = _structure_hint(nm, m, frfs, ga_form if nm == "Ga" else gp_form, derived, ga_kw=dict(
                band_hz=band_ga_hz, sampling_hz=m.quality.get("sampling_hz")), gp_kw=gpkw)
            hint += _data_hints(nm, m, exp, frfs, diag, sweep.experiments["acceleration"].fs_hz if nm == "Ga" else None,
                                dist.get(exp), has_hint=bool(hint))
            likely = _likely_cause(diag, exp)
            cause = f"{hint}; else {likely}" if hint and likely else hint or (f"; {likely}" if likely else "")
            raise IdentificationError.on(None, f"{'; '.join(map(template_of, why))}{cause}; {{force}} writes the model anyway")
        forced += why
    if forced:
        cause = f"; {LIKELY_CAUSE.template}" if _slope_unconfirmed(diag) else ""
        warns.extend(Worded(f"{template_of(w)} (written because of {{identify.force}}{cause})") for w in forced)
        diag["forced"] = forced
    cc = None
    if platform is not None and ga is not None and "velocity" in frfs:
        cc = cross_check(ga.tf, platform.Ca, platform.Cv, frfs["velocity"], tol=crosscheck_tol, delay_s=ga.dead_time_s)
        if cc is not None and not cc.ok:
            warns.append(f"cross-check: the velocity object predicted from Ga~ and the platform's Ca, Cv differs from the "
                         f"measured one by {100 * cc.max_rel_error:.1f} % at {cc.worst_freq_hz:.3g} Hz "
                         f"(tolerance {100 * crosscheck_tol:.0f} %); check the platform file's controllers or the Ga fit")
        if cc is not None:
            diag["cross_check"] = cc.to_json()
    truth: dict[str, Any] = {}
    if ga is not None and sweep.truth:
        for k in ("Ka", "wn", "xi", "Ta"):
            if k in sweep.truth and k in ga.params and isinstance(sweep.truth[k], (int, float)):
                t = float(sweep.truth[k])
                p = ga.params[k]
                truth[k] = {"truth": t, "estimate": p.value, "rel_error": (p.value - t) / t if t else None,
                            "covered": None if p.ci95 is None else bool(p.ci95[0] <= t <= p.ci95[1])}
        if truth:
            diag["truth_check"] = truth
    diag["warnings"] = list(warns)
    model = ModelFile(Ga=ga, Gp=gp, source=sweep.source, diagnostics=clean_json(diag))
    return Identification(model=model, frf=frfs, warnings=warns, cross_check=cc, truth_check=truth, distortion=dist)


def _distortion(frfs: Mapping[str, Any], ga: Any, gp: Any) -> dict[str, DistortionSummary]:
    """The distortion summary of each periodic experiment with empty bins, over its fit's band
    (the whole record's band when that experiment was not fitted)."""
    out = {}
    for name, E in frfs.items():
        if getattr(E, "distortion", None) is not None:
            fit = ga if name == "acceleration" else gp
            band = None if fit is None or "fit_band_hz" not in fit.quality else tuple(fit.quality["fit_band_hz"])
            out[name] = summarise_distortion(E.distortion, band)
    return out


def _frfdata(E: Any) -> Any:
    return E.to_frfdata() if hasattr(E, "to_frfdata") else E


def _structure_hint(name: str, m: Any, frfs: Mapping[str, Any], form: str, derived: Any, *, ga_kw: Mapping[str, Any],
                    gp_kw: Mapping[str, Any]) -> str:
    """``"; the structure may be the cause: {ga_form} modes:1 fits with 99.2 %"`` (a template) when another structure is accepted."""
    spec = str(m.quality.get("ga_form" if name == "Ga" else "gp_form", form))
    if name == "Ga":
        return alternatives_hint(frfs["acceleration"], spec, "Ga",
                                 lambda sp: fit_ga_form(frfs["acceleration"], form=sp, **ga_kw), AUTO_CANDIDATES)
    return alternatives_hint(frfs["velocity"], spec, "Gp",
                             lambda sp: fit_gp_form(frfs["velocity"], form=sp, derived=derived, **gp_kw),
                             GP_AUTO_CANDIDATES)


def _slope_confirmed(diag: Mapping[str, Any], exp: str) -> bool:
    """The slope test on ``exp``'s lines ran and found the declared quantity."""
    st = diag.get("output_quantity", {}).get(exp, {}).get("slope_test")
    return bool(st and st.get("ok"))


def _slope_unconfirmed(diag: Mapping[str, Any]) -> bool:
    """Some experiment's declared quantity is not confirmed by its slope test."""
    return not all(_slope_confirmed(diag, x) for x in diag.get("output_quantity", {}))


def _likely_cause(diag: Mapping[str, Any], exp: str) -> str:
    """:data:`LIKELY_CAUSE` (its template) unless the slope test confirmed ``exp``'s declared quantity: other
    columns, the other experiment or a quantity in other units change the slope, a scale alone no residual."""
    return "" if _slope_confirmed(diag, exp) else LIKELY_CAUSE.template


def _data_hints(name: str, m: Any, exp: str, frfs: Mapping[str, Any], diag: Mapping[str, Any], fs: float | None,
                dist: DistortionSummary | None, *, has_hint: bool) -> str:
    """What the data may be telling, each only when its premise holds: the hold (not fitted through,
    or divided out of converted lines), nonlinear distortion (measured, or unseen by a record whose
    every line in the band is excited). A piece of a message template: options as ``{field}``."""
    out = ""
    samp = diag.get("sampling", {})
    top = float(m.quality.get("fit_band_hz", (0.0, 0.0))[1])
    if name == "Ga" and samp.get("hold_divided"):
        # the conversion took the hold's kernel out, assuming a DAC-held input; a measured input has no hold
        out += ("; the lines were divided by the hold's kernel (a DAC-held input assumed): if the input is a "
                "measured signal, not held by a DAC, fit them undivided: {sampling} none")
    elif fs and not m.quality.get("sampling_hz") and (not has_hint or top >= ZOH_BAND_FRACTION * fs):
        # the hold is named beside a structure that fits when the band reaches the hold's region
        # (sysid.sampling): there a continuous rational of higher order mimics the hold's phase
        out += ("; if the data are right and were sampled with the input held by a DAC, fit through the hold: "
                "{sampling} zoh")
    if dist is not None and dist.dominates:
        out += f"; or nonlinear distortion: {distortion_warning(exp, dist)}"
    E = frfs.get(exp)
    systematic = any("systematic residuals" in r for r in m.quality.get("acceptance", {}).get("reasons", []))
    if systematic and dist is None and E is not None and E.method == "periodic" and E.n_averages is not None and np.min(E.n_averages) >= 2:
        out += ("; or nonlinear distortion, which this record cannot show: the lines' variance is their spread over "
                "the periods and leaves out distortion (the same in every period), and every line of the band is "
                "excited: an odd-odd multisine measures it at the lines it leaves empty (dualdob excite odd-odd), and "
                "several random-phase realisations (dualdob excite {excite.seed}) put it in the variance")
    return out
