"""Experiment planning: how precisely a designed excitation will measure the model's parameters,
and how many periods it takes to reach a target.

The prediction is the Cramer-Rao bound of the fit (:func:`dualdob.sysid.fit.crb_ga`) at the prior
model's parameters, with the per-line FRF variance of the design under the stated output noise
(:func:`dualdob.excite.noise.line_variance`). Both scale as ``1/P`` with the periods measured, so
the standard deviation after ``P`` periods is ``sd_1 / sqrt(P)`` and a relative target ``r`` on
parameter ``q`` needs ``P = ceil((sd_1 / (r |q|))^2)`` periods.

:func:`d_optimal_weights` spreads the power of a multisine over candidate lines so as to maximise
the determinant of the Fisher information of the relative parameters (D-optimal design), by the
multiplicative algorithm of Silvey, Titterington and Torsney (1978): ``w_k <- w_k d_k / n`` with
``d_k = trace(J_k F^{-1} J_k^T)`` the sensitivity of line ``k`` and ``n`` the number of parameters; at the
optimum ``max_k d_k = n`` (Kiefer-Wolfowitz), which the iteration approaches monotonically.

The bound is that of the continuous ``Ga~`` form; the fit of a sampled record goes through the
zero-order hold, whose sensitivities differ from the continuous ones by the hold's ``sinc`` (under
2 % at 1 kHz at 5 kHz), within the spread of any Monte Carlo check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from dualdob.errors import SpecificationError
from dualdob.excite.design import Excitation
from dualdob.excite.noise import line_variance
from dualdob.modelfile import ModelFile
from dualdob.sysid.fit import crb_ga
from dualdob.sysid.forms import GA_PARAMS, ga_jacobian

__all__ = ["ParameterPrediction", "ExperimentPlan", "plan_experiment", "d_optimal_weights"]


@dataclass(frozen=True)
class ParameterPrediction:
    """Predicted precision of one parameter.

    Attributes
    ----------
    name, unit : str
    value : float
        The prior model's value.
    sd : float
        Standard deviation after the planned periods [unit].
    target_rel : float or None
        Relative standard deviation asked for.
    periods_for_target : int or None
        Periods (of the design's period) to reach ``target_rel``.
    """

    name: str
    unit: str
    value: float
    sd: float
    target_rel: float | None = None
    periods_for_target: int | None = None

    @property
    def rel_sd(self) -> float:
        """``sd / |value|`` [1]."""
        return self.sd / abs(self.value) if self.value else math.inf


@dataclass(frozen=True)
class ExperimentPlan:
    """Result of :func:`plan_experiment`.

    Attributes
    ----------
    experiment : str
    periods : int
        Periods the prediction is for (a stepped sine counts as one).
    period_s : float
        Length of one period (or of the whole stepped sine) [s].
    params : dict of str to ParameterPrediction
    n_lines : int
        Lines in the prior model's fit band that the prediction uses.
    noise : str
        The noise model, in words.
    """

    experiment: str
    periods: int
    period_s: float
    params: Mapping[str, ParameterPrediction]
    n_lines: int
    noise: str
    notes: tuple[str, ...] = field(default_factory=tuple)

    def to_json(self) -> dict[str, Any]:
        return {"experiment": self.experiment, "periods": self.periods, "period_s": self.period_s,
                "measuring_time_s": self.periods * self.period_s, "n_lines": self.n_lines, "noise": self.noise,
                "method": "Cramer-Rao bound of the fit at the prior model, per-line variance 2 S(f) fs / (N A^2)",
                "params": {k: {"value": p.value, "unit": p.unit, "sd": p.sd, "rel_sd": p.rel_sd,
                               "target_rel": p.target_rel, "periods_for_target": p.periods_for_target}
                           for k, p in self.params.items()},
                "notes": list(self.notes)}


def plan_experiment(e: Excitation, model: ModelFile, psd: Callable[[np.ndarray], np.ndarray], noise: str, *,
                    experiment: str = "acceleration", targets: Mapping[str, float] | None = None,
                    band_hz: tuple[float, float] | None = None) -> ExperimentPlan:
    """Predict the parameter standard deviations of ``model``'s structure measured with ``e``.

    Parameters
    ----------
    e : Excitation
        A multisine or a stepped sine, with the periods to plan for.
    model : ModelFile
        The prior model (``Ga`` for the acceleration experiment); its fixed parameters stay fixed.
    psd : callable
        One-sided PSD of the output noise [output unit^2/Hz] at given frequencies [Hz].
    noise : str
        The noise model in words (recorded).
    experiment : {"acceleration"}
    targets : mapping, optional
        Parameter name -> relative standard deviation wanted (``{"wn": 1e-3}``).
    band_hz : (float, float), optional
        Lines used by the fit [Hz]; default the prior model's fit band.

    Raises
    ------
    SpecificationError
        No ``Ga`` in the model, an unknown target, no design line in the band, a chirp.
    """
    if experiment != "acceleration":
        raise SpecificationError(f"--plan: planning the {experiment} experiment is not supported yet; plan the "
                                 "acceleration experiment (--experiment acceleration)")
    if model.Ga is None:
        raise SpecificationError(f"--plan: {model.path or 'the model'} holds no Ga fit; identify the acceleration "
                                 "experiment first")
    if e.grid is None and e.steps is None:
        raise SpecificationError("--plan: a chirp has no lines to plan from; plan a multisine or a stepped sine")
    ga = model.Ga
    free = [n for n in GA_PARAMS if ga.params[n].ci95 is not None]
    p = np.array([ga.params[n].value for n in GA_PARAMS], float)
    f, var = line_variance(e, psd)
    band = band_hz or tuple(ga.quality.get("fit_band_hz", (f[0], f[-1])))
    keep = (f >= band[0] * (1 - 1e-9)) & (f <= band[1] * (1 + 1e-9))
    if keep.sum() < len(free) + 1:
        raise SpecificationError(f"--plan: only {int(keep.sum())} design lines in the model's fit band "
                                 f"{band[0]:g}-{band[1]:g} Hz; widen the design's band")
    cov = crb_ga(p, f[keep], var[keep], free=free)
    sds = np.sqrt(np.maximum(np.diag(cov), 0.0))
    targets = dict(targets or {})
    for t in targets:
        if t not in free:
            raise SpecificationError(f"--target {t}: not a free parameter of the Ga fit ({', '.join(free)})")
    params = {}
    for i, n in enumerate(free):
        sd1 = sds[i] * math.sqrt(e.periods)          # one period
        r = targets.get(n)
        need = None if r is None else max(1, math.ceil((sd1 / (r * abs(p[GA_PARAMS.index(n)]))) ** 2))
        params[n] = ParameterPrediction(n, ga.params[n].unit, float(p[GA_PARAMS.index(n)]), float(sds[i]), r, need)
    period_s = (e.x.size / e.fs_hz)
    notes = []
    if e.grid is None:
        notes.append("stepped sine: one pass is one 'period'; repeat the whole sweep to average")
    return ExperimentPlan(experiment, e.periods, period_s, params, int(keep.sum()), noise, tuple(notes))


def d_optimal_weights(model: ModelFile, freq_hz: np.ndarray, psd: Callable[[np.ndarray], np.ndarray] | None = None, *,
                      iterations: int = 3000, drop: float = 1e-2, check_lines: int = 0,
                      check_fraction: float = 0.1) -> np.ndarray:
    """Power weights (summing to 1) of candidate lines ``freq_hz`` [Hz] for the D-optimal design of
    the prior ``Ga``'s free parameters; weights below ``drop`` times the largest are set to 0.

    With an output-noise PSD, line ``k``'s information is divided by ``S(f_k)``. With
    ``check_lines``, a fraction ``check_fraction`` of the power goes, evenly, to that many
    log-spaced candidate lines: a D-optimal design has only a few lines (about as many as the
    parameters), too few for the fit's minimum and for checking the model across the band.

    Examples
    --------
    >>> from dualdob.lti import Rational
    >>> from dualdob.modelfile import FittedModel, Param
    >>> p = {"Ka": Param(0.002, "", (0.0019, 0.0021)), "wn": Param(41.5, "", (41, 42)),
    ...      "xi": Param(0.35, "", (0.34, 0.36)), "Ta": Param(3.5e-4, "", (3.4e-4, 3.6e-4))}
    >>> m = ModelFile(Ga=FittedModel("", p, Rational(np.array([1.0]), np.array([1.0]))), Gp=None)
    >>> w = d_optimal_weights(m, np.geomspace(1, 1000, 100))
    >>> bool(abs(w.sum() - 1) < 1e-12), int((w > 0).sum()) <= 10
    (True, True)
    """
    if model.Ga is None:
        raise SpecificationError("--shape-rule d-optimal: the model holds no Ga fit; identify the acceleration "
                                 "experiment first")
    ga = model.Ga
    free = [GA_PARAMS.index(n) for n in GA_PARAMS if ga.params[n].ci95 is not None]
    th = np.array([ga.params[n].value for n in GA_PARAMS], float)
    f = np.asarray(freq_hz, float)
    J = (ga_jacobian(th, 2 * np.pi * f) * th)[:, free]          # relative sensitivities, lines x params
    if psd is not None:
        J = J / np.sqrt(np.asarray(psd(f), float))[:, None]
    Jr = np.stack([J.real, J.imag], axis=1)                       # lines x 2 x params
    n = len(free)
    w = np.full(f.size, 1.0 / f.size)
    for _ in range(int(iterations)):
        F = np.einsum("k,kij,kil->jl", w, Jr, Jr)
        d = np.einsum("kij,jl,kil->k", Jr, np.linalg.inv(F), Jr)
        w = w * d / n
        w /= w.sum()
    w = np.where(w >= drop * w.max(), w, 0.0)
    w = w / w.sum()
    if check_lines:
        pick = np.unique(np.searchsorted(f, np.geomspace(f[0], f[-1], int(check_lines))).clip(0, f.size - 1))
        flat = np.zeros(f.size)
        flat[pick] = 1.0 / pick.size
        w = (1 - check_fraction) * w + check_fraction * flat
    return w
