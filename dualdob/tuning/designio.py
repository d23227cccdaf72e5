"""Inputs and outputs of ``dualdob tune``: models in, ``design.json`` out.

Models: ``--model model.json`` (``dualdob identify``) or ``--model platform`` (the platform's
own ``Ga_model``/``Gp_model``; also what happens without ``--model``). With a model file the
nominal plant *is* the fitted ``Ga~`` (the tuner knows nothing better) and the measured FRF
under ``Ga.frf`` is used for the data-based small-gain rows. The observer delay ``D~`` is the
platform's CCD latency model plus the fitted dead time of ``Gp`` (if any).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dualdob import __version__
from dualdob.designfile import DESIGN_SCHEMA, DESIGN_VERSION
from dualdob.errors import ModelFileError
from dualdob.gaform import ga_rational
from dualdob.loops.algebra import LoopBlocks, frequency_grid, hz_to_rad, loop_response
from dualdob.loops.noise import noise_budget
from dualdob.modelfile import FittedModel, ModelFile, Param, load_model
from dualdob.platform import Platform
from dualdob.sweepfile import FRFData

from .families import ga_form_params
from .problem import REPORT_FREQS_HZ, dense_check

__all__ = ["ModelInputs", "resolve_models", "synthetic_model_file", "design_document", "predicted_noise"]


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
    """

    platform: Platform
    model_delay_s: float
    frf_freq_hz: np.ndarray | None
    frf_H: np.ndarray | None
    source: str


def resolve_models(platform: Platform, model: str | ModelFile | None) -> ModelInputs:
    """Models from ``--model`` (``None`` or ``"platform"``: the platform's own models).

    Raises
    ------
    ModelFileError
        Missing or invalid file, or one without a ``Ga`` / ``Gp`` model.
    """
    if model is None or (isinstance(model, str) and model == "platform"):
        return ModelInputs(platform, platform.model_delay_s, None, None, "platform")
    mf = load_model(model) if isinstance(model, str) else model
    src = mf.path or "model"
    if mf.Ga is None or mf.Gp is None:
        missing = "Ga" if mf.Ga is None else "Gp"
        raise ModelFileError(f"{src}: holds no {missing} model; tuning needs both (run 'dualdob identify' on a sweep "
                             "with both experiments, or pass --model platform)")
    try:
        ga_form_params(mf.Ga.tf)
    except ValueError as exc:
        raise ModelFileError(f"{src}: Ga: {exc}") from None
    p2 = platform.with_changes(Ga=mf.Ga.tf, Ga_model=mf.Ga.tf, Gp_model=mf.Gp.tf)
    fr = H = None
    if mf.Ga.frf is not None:
        nyq = platform.rates.nyquist_hz
        keep = (mf.Ga.frf.freq_hz > 0) & (mf.Ga.frf.freq_hz < nyq)
        fr, H = mf.Ga.frf.freq_hz[keep], mf.Ga.frf.H[keep]
    return ModelInputs(p2, platform.model_delay_s + float(mf.Gp.delay_s), fr, H, src)


def synthetic_model_file(platform: Platform, *, Ka: float | None = None, wn: float | None = None,
                         xi: float | None = None, Ta: float | None = None, noise: float = 0.02,
                         seed: int = 0, freqs_hz: np.ndarray | None = None) -> ModelFile:
    """A ``ModelFile`` built from the platform's ``Ga`` (optionally with changed parameters).

    The platform's Ga is factored into the paper's form (Ka, wn, xi, Ta); given values
    replace the factored ones. The "measured" FRF is the true response times
    ``(1 + noise * (e1 + j e2))`` with seeded standard normal ``e1, e2`` (a relative error of
    ``noise`` rms per component). ``Gp`` is the platform's ``Gp_model``.
    """
    f0 = ga_form_params(platform.Ga)
    Ka = f0["Ka"] if Ka is None else Ka
    wn = f0["wn"] if wn is None else wn
    xi = f0["xi"] if xi is None else xi
    Ta = f0["Ta"] if Ta is None else Ta
    ga = ga_rational(Ka, wn, xi, Ta if Ta > 0 else 0.0)
    fr = frequency_grid(0.5, 400.0, 120) if freqs_hz is None else np.asarray(freqs_hz, float)
    rng = np.random.default_rng(seed)
    H0 = ga(2j * np.pi * fr)
    H = H0 * (1 + noise * (rng.standard_normal(fr.size) + 1j * rng.standard_normal(fr.size)))
    var = (noise * np.abs(H0)) ** 2 * 2
    params = {"Ka": Param(Ka, "rad/s^2/V"), "wn": Param(wn, "rad/s"), "xi": Param(xi, "1"), "Ta": Param(Ta, "s")}
    ga_m = FittedModel(form="Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))", params=params, tf=ga,
                       frf=FRFData(fr, H, np.ones(fr.size), var))
    gp_m = FittedModel(form="1/(s (T1 s + 1)(T2 s + 1))", params={}, tf=platform.Gp_model)
    return ModelFile(Ga=ga_m, Gp=gp_m, source="synthetic", diagnostics={"seed": seed, "noise": noise}, path="synthetic")


def design_document(result: Any, ctx: Any, inputs: ModelInputs, platform: Platform, options: dict[str, Any],
                    paper: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``design.json`` object (schema ``dualdob.design`` v1) of a :class:`TuneResult`."""
    # deferred: the goal fields need the disk margins (scipy.optimize), and `dualdob --help` imports cmd_tune,
    # which imports this package
    from .goalsreport import goals_report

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
    return {
        "schema": DESIGN_SCHEMA, "version": DESIGN_VERSION,
        "name": d.name,
        "created_by": f"dualdob {__version__} tune",
        "family": fam.name if fam.name == "paper" else f"fixed-order-{fam.nx}",
        "Cfa": {**d.Cfa.to_dict(), **phys["Cfa"]},
        "Cfp": {**d.Cfp.to_dict(), **phys["Cfp"]},
        "models": {"Ga": inputs.platform.Ga_model.to_dict(), "Gp": inputs.platform.Gp_model.to_dict(),
                   "delay_s": float(inputs.model_delay_s), "source": inputs.source},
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
        "constraints": ev.values,
        "dense_check": dense,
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
        # the goal fields: disk_margins, fallback, firmware, notch_box_hz and (with a PSD) jitter
        **goals_report(inputs.platform, d, ctx.spec, result.stability,
                       platform.design("paper") if "paper" in platform.designs else None, ctx),
        "inputs": {"platform": platform.source, "model": inputs.source, "options": options},
    }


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

