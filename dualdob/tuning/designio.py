"""Inputs and outputs of ``dualdob tune``: models in, ``design.json`` out.

Models: ``--model model.json`` (``dualdob identify``) or ``--model platform`` (the platform's
own ``Ga_model``/``Gp_model``; also what happens without ``--model``). With a model file the
nominal plant *is* the fitted ``Ga~`` (the tuner knows nothing better) and the measured FRF
under ``Ga.frf`` is used for the data-based small-gain rows. The observer delay ``D~`` is the
platform's CCD latency model plus the fitted dead time of ``Gp`` (if any). A model file with
``Ga`` only (a rig with one experiment) gets the ``derived`` ``Gp~`` of the platform's ``Ca``,
``Cv`` (:func:`dualdob.velocity.derived_gp`), and the inputs say so in ``notes``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from dualdob import __version__
from dualdob.constraints import label_of, labelled
from dualdob.designdoc import DesignRecord
from dualdob.designfile import DESIGN_SCHEMA, DESIGN_VERSION
from dualdob.errors import DualdobWarning, ModelFileError, Worded
from dualdob.loops.algebra import LoopBlocks, frequency_grid, hz_to_rad, loop_response
from dualdob.loops.noise import noise_budget
from dualdob.modelfile import FittedModel, ModelFile, load_model, platform_stamp
from dualdob.platform import Platform, controllers_hash, reference_platform_path
from dualdob.synthetic import noisy_frf, paper_ga_model
from dualdob.velocity import DERIVED_GP_FORM, derived_gp

from .families import ga_form_params
from .goalsreport import goals_report
from .problem import REPORT_FREQS_HZ, dense_check
from .promises import promise_table
from .region import confidence_region

__all__ = ["ModelInputs", "resolve_models", "check_model_platform", "check_model_numbers", "MODEL_MAGNITUDE_RANGE",
           "synthetic_model_file", "design_document", "predicted_noise", "robust_set_record"]


@dataclass(frozen=True)
class ModelInputs:
    """The models the tuner designs on.

    Attributes
    ----------
    platform : Platform
        The platform with ``Ga`` (nominal plant), ``Ga_model`` and ``Gp_model`` replaced.
    model_delay_s : float
        Observer delay ``D~`` [s].
    frf_freq_hz, frf_H : ndarray or None
        Measured FRF of ``Ga`` (for the data small-gain rows).
    source : str
        ``"platform"`` or the model file path.
    data_range_hz : dict of str to (float, float)
        Frequency span [Hz] of the measured lines each model was fitted to (``Ga``, ``Gp``;
        empty with the platform's models).
    notes : tuple of str
        What the tuner supplied that the model file did not hold (one line each, printed by
        ``dualdob tune``): the derived ``Gp~``.
    frf_var : ndarray or None
        Variance ``E|dH|^2`` of each measured line (None: not recorded).
    confidence : ConfidenceRegion or None
        The confidence region of ``Ga~``'s covariance (:mod:`dualdob.tuning.region`); None with
        the platform's models or a model file without a (usable) covariance.
    covariance : str
        ``"none"`` (no covariance in the file), ``"used"``, or why a covariance was not usable.
    """

    platform: Platform
    model_delay_s: float
    frf_freq_hz: np.ndarray | None
    frf_H: np.ndarray | None
    source: str
    data_range_hz: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    frf_var: np.ndarray | None = None
    confidence: Any = None
    covariance: str = "none"

    def band_outside_data(self, band_hz: tuple[float, float], option: str = "{tune.band_hz}") -> Worded | None:
        """A warning when ``band_hz`` reaches outside the data of a model, else None.

        There the design rests on the fitted form alone, extrapolated beyond what was measured. The
        warning names the band's option as ``option`` (a template: by default the field, which the
        command line words with its flag).

        Examples
        --------
        >>> from dualdob.platform import load_platform
        >>> mi = ModelInputs(load_platform(), 0.025, None, None, "model.json", {"Ga": (1.0, 1000.0)})
        >>> w = mi.band_outside_data((0.001, 1.0))
        >>> print(w[:79])
        band_hz 0.001-1 Hz reaches outside the data of model.json: Ga was measured over
        >>> print(w.render({"tune.band_hz": "--band"}.get)[:20])
        --band 0.001-1 Hz re
        >>> mi.band_outside_data((1.0, 20.0)) is None
        True
        """
        out = [f"{k} was measured over {lo:g}-{hi:g} Hz" for k, (lo, hi) in self.data_range_hz.items()
               if band_hz[0] < lo * (1 - 1e-9) or band_hz[1] > hi * (1 + 1e-9)]
        if not out:
            return None
        return Worded(f"{option} {band_hz[0]:g}-{band_hz[1]:g} Hz reaches outside the data of {self.source}: "
                      f"{', '.join(out)} only; there the design rests on the fitted model alone: measure over the band "
                      f"or narrow {option}")


def resolve_models(platform: Platform, model: str | ModelFile | None) -> ModelInputs:
    """Models from ``--model`` (``None`` or ``"platform"``: the platform's own models).

    Raises
    ------
    ModelFileError
        Missing or invalid file, or one without a ``Ga`` model.
    """
    if model is None or (isinstance(model, str) and model == "platform"):
        return ModelInputs(platform, platform.model_delay_s, None, None, "platform")
    mf = load_model(model) if isinstance(model, str) else model
    src = mf.path or "model"
    if mf.Ga is None:
        raise ModelFileError.on(None, f"{src}: holds no Ga model; tuning needs one (run 'dualdob identify' on a sweep "
                                "with the acceleration experiment, or pass {model} platform)")
    notes: tuple[str, ...] = ()
    if mf.Gp is None:
        # one experiment: the velocity loop is the platform's Ca, Cv closed around Ga~ (exact algebra)
        gp = derived_gp(mf.Ga.tf, platform.Ca, platform.Cv, mf.Ga.dead_time_s)
        mf = replace(mf, Gp=FittedModel(form=DERIVED_GP_FORM, params={}, tf=gp, quality={"gp_form": "derived", "n_params": 0}))
        notes = (f"Gp~ derived from {src}'s Ga~ and platform '{platform.name}''s Ca, Cv ({src} holds no Gp model)",)
    # stability and range first: an unstable Ga~ is named as such (with its negative damping),
    # not as a pole pair the tuner's families cannot read
    check_model_numbers(mf, src, platform.rates.nyquist_hz)
    try:
        ga_form_params(mf.Ga.tf)
    except ValueError as exc:
        raise ModelFileError(f"{src}: Ga: {exc}") from None
    # after the model's own checks: a model that cannot be tuned is refused without a warning first
    check_model_platform(mf, platform, warn_unrecorded=isinstance(model, str))
    # the fitted dead time is the plant's: the loop sees Ga~ e^{-s tau}, the observer the rational Ga~
    p2 = platform.with_changes(Ga=mf.Ga.tf, Ga_model=mf.Ga.tf, Gp_model=mf.Gp.tf, Ga_delay_s=mf.Ga.dead_time_s)
    fr = H = var = None
    if mf.Ga.frf is not None:
        nyq = platform.rates.nyquist_hz
        keep = (mf.Ga.frf.freq_hz > 0) & (mf.Ga.frf.freq_hz < nyq)
        fr, H = mf.Ga.frf.freq_hz[keep], mf.Ga.frf.H[keep]
        var = None if mf.Ga.frf.variance is None else np.asarray(mf.Ga.frf.variance, float)[keep]
    span = {k: (float(fm.frf.freq_hz.min()), float(fm.frf.freq_hz.max())) for k, fm in (("Ga", mf.Ga), ("Gp", mf.Gp))
            if fm.frf is not None and fm.frf.freq_hz.size}
    region = confidence_region(mf.Ga)
    if region is not None:
        why = "used"
    elif mf.Ga.covariance is None:
        why = "none"
    else:
        why = (f"not usable: the form {mf.Ga.quality.get('ga_form') or mf.Ga.form!r} has no known parameter map, or its "
               "map does not reproduce num/den, or the covariance has rank 0")
    return ModelInputs(p2, platform.model_delay_s + float(mf.Gp.delay_s), fr, H, src, span, notes, var, region, why)


#: Largest and smallest magnitude of a model's response the tuner accepts. Its cone programs
#: square these responses and multiply them with the controllers' and each other (``Ga Ca Cv /
#: s^2``): each factor within 1e+-100 keeps three of them inside double precision (1e+-308).
#: SI models of a mirror actuator lie within 1e+-20 of 1.
MODEL_MAGNITUDE_RANGE = (1e-100, 1e100)


def check_model_numbers(mf: ModelFile, src: str, nyquist_hz: float) -> None:
    """Refuse models the tuner cannot design on: unstable, or with responses beyond double range.

    ``Ga~`` must be stable and ``Gp~`` stable apart from its integrator (the closed loops they
    model are); a model with negative damping is the fit's fault, not the tuner's. The responses
    over 0.01 Hz to ``nyquist_hz`` (``Gp~`` times ``s``, without the integrator) must be finite
    and inside :data:`MODEL_MAGNITUDE_RANGE`.

    Raises
    ------
    ModelFileError
    """
    lo, hi = MODEL_MAGNITUDE_RANGE
    w = hz_to_rad(frequency_grid(0.01, nyquist_hz, 400))
    for name, fm in (("Ga", mf.Ga), ("Gp", mf.Gp)):
        if fm is None:
            continue
        poles = fm.tf.poles()
        bad = poles[(poles.real > 0) & (np.abs(poles) > 1e-9)]
        if bad.size:
            xi = {k: p.value for k, p in fm.params.items() if k in ("xi", "xv") and p.value < 0}
            cause = "".join(f" ({k} = {v:.4g} < 0: negative damping)" for k, v in xi.items())
            raise ModelFileError(f"{src}: {name} is unstable: pole at {bad[0]:.4g} rad/s in the right half-plane{cause}; "
                                 f"a model of the platform's {'plant' if name == 'Ga' else 'velocity loop'} must be "
                                 "stable: identify it again (dualdob identify) or correct the file")
        with np.errstate(all="ignore"):
            mag = np.abs(fm.tf(1j * w) * (1j * w if name == "Gp" else 1.0))
        if np.all(np.isfinite(mag)) and lo <= mag.min() and mag.max() <= hi:
            continue
        fin = mag[np.isfinite(mag)]
        if fin.size and fin.max() > hi:
            reach = f"|{name}| = {fin.max():.3g}"
        elif fin.size and fin.min() < lo:
            reach = f"|{name}| = {fin.min():.3g}"
        else:
            reach = "a non-finite value"
        gains = ", ".join(f"{k} = {p.value:.4g}" for k, p in fm.params.items() if k in ("Ka", "K"))
        raise ModelFileError(f"{src}: {name}'s response reaches {reach} between 0.01 and {nyquist_hz:g} Hz"
                             f"{' (' + gains + ')' if gains else ''}, outside the {lo:g}-{hi:g} a physical model "
                             "gives and the tuner can compute with; check the units and the gain of num/den, or "
                             "identify again")


def check_model_platform(mf: ModelFile, platform: Platform, *, warn_unrecorded: bool = True) -> None:
    """Refuse a model identified with other controllers than ``platform``'s.

    The velocity experiment runs through the rig's Ca and Cv, so ``Gp~`` (and the cross-check of
    ``Ga~``) hold only with them; the model file records the platform's name and
    :func:`~dualdob.platform.controllers_hash`. A file without that record (written before it
    existed) is accepted with one warning line, since nothing can be checked.

    Raises
    ------
    ModelFileError
        Naming both platforms and the fix.
    """
    src = mf.path or "model"
    if mf.platform is None:
        if warn_unrecorded:
            warnings.warn(DualdobWarning.on(None, f"{src} does not record the platform it was identified on; it is taken "
                                                  f"to match platform '{platform.name}' (re-run 'dualdob identify "
                                                  "{identify.platform} FILE' to record it)"), stacklevel=3)
        return
    here = controllers_hash(platform)
    if mf.platform.get("controllers_hash") != here:
        theirs = f"{{platform}} {mf.platform.get('file')}" if mf.platform.get("file") else "{platform} with its platform file"
        try:
            if mf.platform.get("file") and Path(mf.platform["file"]).resolve() == reference_platform_path().resolve():
                theirs = "no {platform} (the bundled reference platform)"
        except OSError:
            pass
        raise ModelFileError.on(None, f"{src}: identified on platform '{mf.platform.get('name')}' (controllers "
                                f"{mf.platform.get('controllers_hash')}), not on platform '{platform.name}' (controllers "
                                f"{here}): the model holds only with the controllers it was measured through; pass "
                                f"{theirs}, or re-identify the rig's sweep with this {{platform}}")


def synthetic_model_file(platform: Platform, *, Ka: float | None = None, wn: float | None = None,
                         xi: float | None = None, Ta: float | None = None, noise: float = 0.02,
                         seed: int = 0, freqs_hz: np.ndarray | None = None) -> ModelFile:
    """A ``ModelFile`` built from the platform's ``Ga`` (optionally with changed parameters).

    The platform's Ga is factored into the paper's form (Ka, wn, xi, Ta); given values
    replace the factored ones (:func:`dualdob.synthetic.paper_ga_model`). The "measured" FRF is
    :func:`dualdob.synthetic.noisy_frf` of that ``Ga`` with ``relative_sd=noise``: the true
    response times ``(1 + noise * (e1 + j e2))``. ``Gp`` is the platform's ``Gp_model``.
    """
    f0 = ga_form_params(platform.Ga)
    given = {"Ka": Ka, "wn": wn, "xi": xi, "Ta": Ta}
    p = {k: f0[k] if v is None else v for k, v in given.items()}
    fr = frequency_grid(0.5, 400.0, 120) if freqs_hz is None else np.asarray(freqs_hz, float)
    ga_m = paper_ga_model(**p)
    ga_m = replace(ga_m, frf=noisy_frf(ga_m.tf, fr, relative_sd=noise, seed=seed))
    gp_m = FittedModel(form="1/(s (T1 s + 1)(T2 s + 1))", params={}, tf=platform.Gp_model)
    return ModelFile(Ga=ga_m, Gp=gp_m, source="synthetic", diagnostics={"seed": seed, "noise": noise}, path="synthetic",
                     platform=platform_stamp(platform))


def design_document(result: Any, ctx: Any, inputs: ModelInputs, platform: Platform, options: dict[str, Any],
                    paper: dict[str, Any] | None = None) -> DesignRecord:
    """The ``design.json`` record (schema ``dualdob.design`` v1) of a :class:`TuneResult`
    (``.to_json()`` is the file's object)."""
    fam = result.family
    phys = fam.physical(result.theta, result.x, result.y)
    d = result.design
    blocks = LoopBlocks.from_platform(inputs.platform, d)
    f = np.array(REPORT_FREQS_HZ)
    f = f[f < platform.rates.nyquist_hz]
    r = loop_response(blocks, hz_to_rad(f))

    def db(x: np.ndarray) -> list[float]:
        return [float(v) for v in 20 * np.log10(np.abs(x))]

    ev = result.evaluation
    inner = result.inner
    noise = predicted_noise(inputs.platform, d, platform.design("paper") if "paper" in platform.designs else None)
    dense = dense_check(ctx, result.theta, result.x, result.y)
    promises = promise_table(ctx, result.theta, result.x, result.y, ev.values, dense)
    return DesignRecord.from_json({
        "schema": DESIGN_SCHEMA, "version": DESIGN_VERSION,
        "name": d.name,
        "created_by": f"dualdob {__version__} tune",
        "family": fam.name if fam.name == "paper" else f"fixed-order-{fam.nx}",
        "Cfa": {**d.Cfa.to_dict(), **phys["Cfa"]},
        "Cfp": {**d.Cfp.to_dict(), **phys["Cfp"]},
        "models": {"Ga": inputs.platform.Ga_model.to_dict(), "Gp": inputs.platform.Gp_model.to_dict(),
                   "delay_s": float(inputs.model_delay_s), "source": inputs.source,
                   # the plant's own dead time the design was tuned on (not part of the observers)
                   **({"Ga_delay_s": float(inputs.platform.Ga_delay_s)} if inputs.platform.Ga_delay_s else {}),
                   **({"notes": list(inputs.notes)} if inputs.notes else {})},
        "parameters": {"theta": result.theta.to_dict(), "x": [float(v) for v in result.x],
                       "y": [float(v) for v in result.y]},
        "predicted_rejection": {"freq_hz": [float(v) for v in f], "E0_db": db(r.E0), "Eacc_db": db(r.Eacc),
                                "Edual_db": db(r.Edual),
                                "improvement_dual_db": [a - b for a, b in zip(db(r.Edual), db(r.E0))]},
        "objective": {"definition": "mean over 200 log-spaced in-band frequencies of 20 log10 |E_dual/E_0| [dB]",
                      "band_average_db": ev.band_average_db, "worst_inband_db": ev.worst_inband_db,
                      "minimised": ctx.spec.objective, "minimised_db": ev.cost_db,
                      "worst_inband_freq_hz": ev.worst_inband_hz, **({"paper_design": paper} if paper else {})},
        "predicted_noise": noise,
        "constraints": labelled(ev.values),
        "dense_check": {**dense, "values": labelled(dense["values"]),
                        "exceeded": [label_of(k) for k in dense["exceeded"]],
                        **(result.exchange.to_dict() if result.exchange is not None else {}),
                        "forced": bool(result.forced)},
        "active_constraints": result.active,
        "solver": {"name": "scipy SLSQP (refine); certificate: " + inner.method, "status": inner.status,
                   "mm_iterations": inner.iterations, "certificate": inner.method,
                   "solver_iterations": inner.solver_iterations, "cone_solve_time_s": inner.solve_time_s,
                   "outer_evaluations": result.outer_evaluations, "history_db": inner.history_db,
                   "time_s": result.time_s,
                   # the default certificate: one cone program's duals beside the KKT multipliers
                   "cone_certificate": inner.cone.to_dict() if inner.cone is not None else None,
                   "kkt_multipliers": inner.kkt.active if inner.kkt is not None else None},
        "optimality": result.kkt,
        "stability": result.stability,
        # the goals' own sections: disk_margins, fallback, firmware, notch_box_hz and (with a PSD) jitter
        **goals_report(inputs.platform, d, ctx.spec, result.stability,
                       platform.design("paper") if "paper" in platform.designs else None, ctx),
        "inputs": {"platform": platform.source, "model": inputs.source, "options": options},
        "promises": promises,
        "robust_set": robust_set_record(ctx, inputs),
    })


def robust_set_record(ctx: Any, inputs: ModelInputs) -> dict[str, Any]:
    """design.json's ``robust_set``: the confidence region used, or the fixed box (and why), with one ``line``."""
    sp = ctx.spec
    lat = {"ccd_latency_frames": sp.robust_latency_frames, "latency_plants": len(ctx.robust) if ctx.confidence is not None
           else None}
    if ctx.confidence is not None:
        return {**ctx.confidence.to_dict(), **lat, "line": ctx.confidence.describe()}
    why = {"none": f"{inputs.source} has no covariance of Ga", "used": ""}.get(inputs.covariance,
                                                                              f"{inputs.source}'s covariance is {inputs.covariance}")
    if inputs.source == "platform":
        why = "the platform's own models carry no covariance"
    line = (f"robust set: the fixed box Ka +-{100 * sp.robust_ka:g} %, wn +-{100 * sp.robust_wn:g} %, xi "
            f"+-{100 * sp.robust_xi:g} %, CCD latency +-{sp.robust_latency_frames} frame(s), small-gain rows only "
            f"({why}; tuned on the nominal model)")
    return {"kind": "box", "Ka": sp.robust_ka, "wn": sp.robust_wn, "xi": sp.robust_xi, **lat, "reason": why, "line": line}


def predicted_noise(platform: Platform, design: Any, paper: Any = None, *, record_s: float = 10.0) -> dict[str, Any]:
    """Noise-only line-of-sight RMS predicted by :func:`dualdob.loops.noise.noise_budget` for
    three loops, ``design`` and (optionally) the paper's design, on ``platform``'s models."""

    three = noise_budget(platform, None, record_s=record_s)
    tuned = noise_budget(platform, design, record_s=record_s)
    out: dict[str, Any] = {
        "definition": "RMS line-of-sight error from the sensors' white noise (accelerometer, gyro, CCD) over a "
                      "record of record_s: integral of |T_noise|^2 times the noise PSDs from 1/record_s to the fast "
                      "Nyquist frequency; sensor drift (bias random walks) not included",
        "record_s": record_s, "three_loops": three.to_dict(), "tuned": tuned.to_dict(),
        "increase_db": float(20 * np.log10(tuned.rms_rad / three.rms_rad)) if three.rms_rad > 0 else None}
    if paper is not None:
        out["paper_design"] = noise_budget(platform, paper, record_s=record_s).to_dict()
    return out

