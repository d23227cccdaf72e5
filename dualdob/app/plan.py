"""Experiment planning: how precisely a designed excitation will measure the model's parameters,
and how many periods it takes to reach a target.

Two figures per parameter, both at the prior model's parameters with the per-line FRF variance
``v_k`` of the design under the stated output noise (:func:`dualdob.excite.noise.line_variance`):

* the **Cramer-Rao bound** ``(J^T J)^{-1}`` (:func:`dualdob.sysid.wls.fisher_covariance`, the
  stacked Jacobian of :mod:`dualdob.sysid.wls`): the precision of a fit that knew each ``v_k``;
* the **expected standard deviation of dualdob's fit**, which weights line ``k`` by a variance
  *estimated* from the spread of ``K_k`` repeated periods (multisine) or blocks (stepped sine,
  :func:`dualdob.sysid.frf.step_blocks`): ``v^_k = v_k chi2_nu / nu`` with ``nu_k = 2 (K_k - 1)``
  (:func:`line_dof`), independent of the line's mean for Gaussian noise. To first order the fit is
  ``dp = (J^T C J)^{-1} J^T C e`` with ``C = diag(v_k / v^_k)``, so its covariance is
  ``E_C[(J^T C J)^{-1} J^T C^2 J (J^T C J)^{-1}]`` (:func:`fit_covariance`, averaged over seeded
  draws of ``C``). Noisy weights cost precision where a line's variance rests on few degrees of
  freedom: the default stepped sine's 4 blocks below 10 Hz (``nu = 6``) put its ``wn`` and ``xi``
  13 % above the bound, which the time-domain Monte Carlo of ``bench_excite`` reproduces; a
  multisine of ``P`` periods gives every line ``nu = 2 (P - 1)``.

The bound scales as ``1/P`` with the periods ``P``; the fit's figure does too once ``nu`` is large,
and for a multisine the periods for a relative target ``r`` on parameter ``q`` are the fewest ``P``
whose expected standard deviation (with ``nu = 2 (P - 1)``) is at most ``r |q|``.

Experiments: ``acceleration`` plans the paper's ``Ga~`` (``Ka, wn, xi, Ta``) or a ``modes`` /
``rational`` structure, through the zero-order hold when the prior was fitted so, as the fit does;
``velocity`` plans ``Gp~`` of the lag form
(``T1, T2``, a double pole ``T``, or a single lag) or the resonant form (``wv, xv``), with ``K`` and
the dead time when the prior fitted them, or a ``rational`` structure of ``w/v``, from the velocity
object's lines ``w/v`` turned into
``theta/v`` as the fit does (:func:`dualdob.sysid.fit.velocity_to_position`: ``H / (j w)``,
variance ``/ w^2``).

:func:`d_optimal_weights` spreads the power of a multisine over candidate lines so as to maximise
the determinant of the Fisher information of the relative parameters (D-optimal design): the
convex program ``max log det F(w)``, ``F(w) = sum_k w_k J_k^T J_k``, over the simplex (cvxpy,
Clarabel), with ``F`` whitened by the flat design's information so that the program is well
scaled (``log det`` changes by a constant). At the optimum ``max_k d_k = n`` with
``d_k = trace(J_k F^{-1} J_k^T)`` (Kiefer-Wolfowitz). The multiplicative algorithm of Silvey,
Titterington and Torsney (1978), ``w_k <- w_k d_k / n``, reaches the same determinant
(D-efficiency 0.99976 after 3000 steps on the bench's prior) but not the same weights: near a
support point between grid lines its mass spreads over some twenty lines and moves only slowly,
so a drop threshold cuts a different number of them for a slightly different model. The convex
program's weights off the support are below 1e-4 of the largest (4 lines on that prior).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping

import cvxpy as cp
import numpy as np

from dualdob.errors import SpecificationError
from dualdob.excite.design import Excitation
from dualdob.excite.noise import line_variance
from dualdob.modelfile import FittedModel, ModelFile
from dualdob.sysid.forms import GA_PARAMS, ga_jacobian, ga_jacobian_zoh, gp_jacobian
from dualdob.sysid.frf import step_blocks, whole_periods
from dualdob.sysid.structfit import physical_params
from dualdob.sysid.structures import jacobian as structure_jacobian
from dualdob.sysid.structures import parse_structure, structure_names
from dualdob.sysid.wls import fisher_covariance, stacked

__all__ = ["ParameterPrediction", "ExperimentPlan", "plan_experiment", "line_dof", "fit_covariance",
           "d_optimal_weights", "WEIGHT_DRAWS", "SINGLE_PERIOD_DOF"]

#: Draws of the weights in :func:`fit_covariance`: the expected standard deviation it gives moved by
#: under 0.5 % between seeds on the reference designs (bench_excite), far inside the 10 % the
#: plan is held to.
WEIGHT_DRAWS = 2000
#: Degrees of freedom of a one-period multisine's line variance: the periodic estimator takes it
#: from the 6 nearest non-excited lines (:mod:`dualdob.sysid.frf`), 2 per complex line.
SINGLE_PERIOD_DOF = 12


@dataclass(frozen=True)
class ParameterPrediction:
    """Predicted precision of one parameter.

    Attributes
    ----------
    name, unit : str
    value : float
        The prior model's value.
    sd : float
        Expected standard deviation of dualdob's fit after the planned periods [unit] (weights
        from estimated variances, module docstring).
    crb_sd : float
        The Cramer-Rao bound's standard deviation [unit] (variances known).
    target_rel : float or None
        Relative standard deviation asked for.
    periods_for_target : int or None
        Periods (of the design's period) to reach ``target_rel``.
    """

    name: str
    unit: str
    value: float
    sd: float
    crb_sd: float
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
    model : str
        ``Ga`` or ``Gp``: the fitted object the parameters belong to.
    periods : int
        Periods the prediction is for (a stepped sine counts as one).
    period_s : float
        Length of one period (or of the whole stepped sine) [s].
    params : dict of str to ParameterPrediction
    n_lines : int
        Lines in the prior model's fit band that the prediction uses.
    noise : str
        The noise model, in words.
    min_dof : int
        Fewest degrees of freedom of a line's variance estimate.
    notes : tuple of str
    """

    experiment: str
    model: str
    periods: int
    period_s: float
    params: Mapping[str, ParameterPrediction]
    n_lines: int
    noise: str
    min_dof: int
    notes: tuple[str, ...] = field(default_factory=tuple)

    def to_json(self) -> dict[str, Any]:
        return {"experiment": self.experiment, "model": self.model, "periods": self.periods,
                "period_s": self.period_s, "measuring_time_s": self.periods * self.period_s,
                "n_lines": self.n_lines, "noise": self.noise, "min_dof": self.min_dof,
                "method": "expected sd of the weighted fit with variances estimated on 2 (K - 1) degrees of freedom "
                          "(K periods or blocks), and the Cramer-Rao bound, at the prior model; per-line variance "
                          "2 S(f) fs / (N A^2)",
                "params": {k: {"value": p.value, "unit": p.unit, "sd": p.sd, "crb_sd": p.crb_sd, "rel_sd": p.rel_sd,
                               "target_rel": p.target_rel, "periods_for_target": p.periods_for_target}
                           for k, p in self.params.items()},
                "notes": list(self.notes)}


def line_dof(e: Excitation, *, periods: int | None = None) -> np.ndarray:
    """Degrees of freedom of each line's variance estimate in dualdob's FRF estimator.

    Multisine: ``2 (P - 1)`` from the spread of ``P >= 2`` periods, :data:`SINGLE_PERIOD_DOF` for
    one period. Stepped sine: ``2 (K - 1)`` for the ``K`` blocks the step's window is cut into
    (:func:`dualdob.sysid.frf.step_blocks`).

    Examples
    --------
    >>> from dualdob.excite.design import stepped_sine
    >>> line_dof(stepped_sine(1.0, 100.0, 3, 1.0, 5000.0)).tolist()
    [6, 6, 38]
    """
    if e.grid is not None:
        P = e.periods if periods is None else int(periods)
        return np.full(e.grid.bins.size, 2 * (P - 1) if P >= 2 else SINGLE_PERIOD_DOF)
    if e.steps is not None:
        n = [whole_periods(int(b - a), e.fs_hz / f) for f, a, b in zip(e.steps.freq_hz, e.steps.start, e.steps.stop)]
        return np.array([2 * (step_blocks(k)[0] - 1) for k in n])
    raise ValueError(f"a {e.kind} has no lines")


def fit_covariance(J: np.ndarray, dof: np.ndarray, *, draws: int = WEIGHT_DRAWS, seed: int = 0) -> np.ndarray:
    """Expected covariance of the weighted fit whose line weights come from variances estimated on
    ``dof`` degrees of freedom (module docstring).

    Parameters
    ----------
    J : ndarray, shape (2 n, p)
        Stacked Jacobian of the residual at the true variances (:func:`dualdob.sysid.wls.stacked`:
        the real parts of the ``n`` lines, then the imaginary parts).
    dof : ndarray of int, shape (n,)
        Degrees of freedom of each line's variance estimate (>= 1).
    draws, seed : int
        Seeded draws of the weights.

    Examples
    --------
    >>> J = np.ones((2, 1))       # one line, one parameter: its weight cancels
    >>> round(float(fit_covariance(J, np.array([4]))[0, 0]), 12)
    0.5
    """
    J = np.asarray(J, float)
    nu = np.asarray(dof, float)
    n = nu.size
    rng = np.random.default_rng(int(seed))
    c = nu / rng.chisquare(nu, size=(int(draws), n))                 # true / estimated variance
    C = np.concatenate([c, c], axis=1)                               # the same weight on Re and Im
    outer = (J[:, :, None] * J[:, None, :]).reshape(2 * n, -1)       # per-row outer products
    p = J.shape[1]
    A = (C @ outer).reshape(-1, p, p)
    B = ((C * C) @ outer).reshape(-1, p, p)
    Ai = np.linalg.inv(A)
    return np.mean(Ai @ B @ Ai, axis=0)


@dataclass(frozen=True)
class _Sensitivity:
    """Complex sensitivities of the fitted lines to the planned parameters."""

    names: tuple[str, ...]
    values: np.ndarray
    units: tuple[str, ...]
    jac: Callable[[np.ndarray], np.ndarray]          # w [rad/s] -> (lines, params)
    to_lines: Callable[[np.ndarray, np.ndarray], np.ndarray]   # (f, var of the measured lines) -> fitted lines' var


def _structure_sensitivity(m: FittedModel, obj: str) -> _Sensitivity | None:
    """Sensitivities of a fit of a ``modes`` or ``rational`` structure (:mod:`dualdob.sysid.structures`),
    or None when ``m`` is not one."""
    spec = str(m.quality.get("ga_form" if obj == "Ga" else "gp_form", ""))
    if not spec.startswith(("modes:", "rational:")):
        return None
    st = parse_structure(spec)
    if obj == "Gp":                                 # as the Gp fit builds it: Gp~ = R / s, a dead time when fitted
        st = replace(st, integrator=True, delay=st.delay or "delay" in m.params)
    if st.kind == "rational":                       # the fit's coefficient scale: the band's geometric mean
        lo, hi = m.quality.get("fit_band_hz", (None, None))
        if lo is None:
            raise SpecificationError.on("model", f"the {obj} fit ({spec}) records no fit band; re-identify it")
        st = replace(st, w_ref=2 * math.pi * math.sqrt(float(lo) * float(hi)))
    names = structure_names(st)
    if set(names) != set(m.params):
        raise SpecificationError.on("model", f"the {obj} fit's parameters ({', '.join(m.params)}) are not those of its "
                                 f"structure {spec} ({', '.join(names)}); re-identify it")
    phys = np.array([m.params[n].value for n in names], float)
    _, d = physical_params(st, np.ones(len(names)))
    q = phys / d
    fs = m.quality.get("sampling_hz")

    def jac(w: np.ndarray) -> np.ndarray:
        # dG/dp_physical = dG/dq / d  (p = q d, :func:`physical_params`)
        return structure_jacobian(st, q, w, float(fs) if fs else None) / d

    to_lines = (lambda f, v: v) if obj == "Ga" else (lambda f, v: v / (2 * np.pi * f) ** 2)
    return _Sensitivity(tuple(names), phys, tuple(m.params[n].unit for n in names), jac, to_lines)


def _ga_sensitivity(ga: FittedModel) -> _Sensitivity:
    st = _structure_sensitivity(ga, "Ga")
    if st is not None:
        return st
    if not set(GA_PARAMS) <= set(ga.params):
        raise SpecificationError.on("model", f"the Ga fit is of the form {ga.form!r}; planning supports the paper's "
                                    f"form ({', '.join(GA_PARAMS)}) and the modes and rational structures: identify "
                                    "with {identify.ga_form} paper")
    free = [n for n in GA_PARAMS if ga.params[n].ci95 is not None]
    idx = [GA_PARAMS.index(n) for n in free]
    p = np.array([ga.params[n].value for n in GA_PARAMS], float)
    fs = ga.quality.get("sampling_hz")

    def jac(w: np.ndarray) -> np.ndarray:
        # the fit's own model: through the hold when the prior was fitted so
        return ga_jacobian(p, w)[:, idx] if not fs else ga_jacobian_zoh(p, w, float(fs), idx)

    return _Sensitivity(tuple(free), p[idx], tuple(ga.params[n].unit for n in free), jac, lambda f, v: v)


def _gp_sensitivity(gp: FittedModel) -> _Sensitivity:
    st = _structure_sensitivity(gp, "Gp")
    if st is not None:
        return st
    par = gp.params
    den = np.asarray(gp.tf.den, float)
    if {"wv", "xv"} <= set(par):
        form = "resonant"
    elif {"T1", "T2"} <= set(par):
        form = "lag2"
    else:
        raise SpecificationError.on("model", f"the Gp fit is of the form {gp.form!r} ({', '.join(par) or 'no parameter'}); "
                                 "planning supports the lag form (T1, T2), the resonant form (wv, xv) and the rational "
                                 "structures: identify with {identify.gp_form} lag2, resonant or rational:NP/NZ")
    if den.size != 4 or den[-1] != 0 or den[-2] == 0:
        raise SpecificationError.on("model", f"the Gp fit's denominator {den.tolist()} is not s (a2 s^2 + a1 s + 1)")
    a2, a1 = den[0] / den[2], den[1] / den[2]
    K = float(np.asarray(gp.tf.num, float)[-1] / den[2])
    delay = float(gp.delay_s)
    free_of = {n: q.ci95 is not None for n, q in par.items()}
    cols: list[tuple[str, Callable[[np.ndarray], np.ndarray]]] = []
    if free_of.get("K"):
        cols.append(("K", lambda J: J[:, 0]))
    if form == "resonant":
        wv, xv = par["wv"].value, par["xv"].value
        cols += [("wv", lambda J: J[:, 1] * (-2 * xv / wv**2) + J[:, 2] * (-2 / wv**3)),
                 ("xv", lambda J: J[:, 1] * (2 / wv))]
    else:
        T1, T2 = par["T1"].value, par["T2"].value
        if not free_of.get("T2"):                       # single lag, T2 = 0
            cols.append(("T1", lambda J: J[:, 1]))
        elif T1 == T2:                                  # double pole: one parameter T = T1 = T2
            cols.append(("T1", lambda J: 2 * J[:, 1] + 2 * T1 * J[:, 2]))
        else:
            cols += [("T1", lambda J: J[:, 1] + T2 * J[:, 2]), ("T2", lambda J: J[:, 1] + T1 * J[:, 2])]
    if free_of.get("delay"):
        cols.append(("delay", lambda J: J[:, 3]))
    names = tuple(n for n, _ in cols)

    def jac(w: np.ndarray) -> np.ndarray:
        Jf = gp_jacobian(K, a1, a2, w, delay)
        return np.column_stack([c(Jf) for _, c in cols])

    # the fit sees theta/v = (w/v) / (j w): the variance of a line divides by w^2
    return _Sensitivity(names, np.array([par[n].value for n in names], float), tuple(par[n].unit for n in names), jac,
                        lambda f, v: v / (2 * np.pi * f) ** 2)


def plan_experiment(e: Excitation, model: ModelFile, psd: Callable[[np.ndarray], np.ndarray], noise: str, *,
                    experiment: str = "acceleration", targets: Mapping[str, float] | None = None,
                    band_hz: tuple[float, float] | None = None, draws: int = WEIGHT_DRAWS,
                    seed: int = 0) -> ExperimentPlan:
    """Predict the parameter standard deviations of ``model``'s structure measured with ``e``.

    Parameters
    ----------
    e : Excitation
        A multisine or a stepped sine, with the periods to plan for.
    model : ModelFile
        The prior model: ``Ga`` for the acceleration experiment, ``Gp`` for the velocity one; its
        fixed parameters stay fixed.
    psd : callable
        One-sided PSD of the output noise [output unit^2/Hz] at given frequencies [Hz]: the
        accelerometer's (acceleration) or the gyro's (velocity).
    noise : str
        The noise model in words (recorded).
    experiment : {"acceleration", "velocity"}
    targets : mapping, optional
        Parameter name -> relative standard deviation wanted (``{"wn": 1e-3}``).
    band_hz : (float, float), optional
        Lines used by the fit [Hz]; default the prior model's fit band.
    draws, seed : int
        Draws of the estimated weights (:func:`fit_covariance`) and their seed.

    Raises
    ------
    SpecificationError
        No fit of the experiment's object in the model, a form that is not planned, an unknown
        target, too few design lines in the band, a chirp.

    Examples
    --------
    >>> from dualdob.excite.design import design_multisine
    >>> from dualdob.excite.lines import line_grid
    >>> from dualdob.lti import Rational
    >>> from dualdob.modelfile import Param
    >>> p = {"Ka": Param(0.002, "rad/s^2/V", (0.0019, 0.0021)), "wn": Param(41.5, "rad/s", (41, 42)),
    ...      "xi": Param(0.35, "1", (0.34, 0.36)), "Ta": Param(3.5e-4, "s", (3.4e-4, 3.6e-4))}
    >>> m = ModelFile(Ga=FittedModel("", p, Rational(np.array([1.0]), np.array([1.0])),
    ...                              quality={"fit_band_hz": [1.0, 1000.0]}), Gp=None)
    >>> e = design_multisine(line_grid((1.0, 1000.0), 5000.0, period_s=1.0, lines="log:60"), 1.0, periods=8)
    >>> plan = plan_experiment(e, m, lambda f: np.full(np.shape(f), 4e-6), "white")
    >>> all(1.0 <= q.sd / q.crb_sd < 1.1 for q in plan.params.values())     # nu = 14: a few % above
    True
    """
    if experiment not in ("acceleration", "velocity"):
        raise SpecificationError.on("model", f"experiment {experiment!r} is unknown; plan acceleration or velocity")
    obj = "Ga" if experiment == "acceleration" else "Gp"
    fit = model.Ga if experiment == "acceleration" else model.Gp
    if fit is None:
        raise SpecificationError.on("model", f"{model.path or 'the model'} holds no {obj} fit; identify the {experiment} "
                                 "experiment first")
    if e.grid is None and e.steps is None:
        raise SpecificationError.on("model", "a chirp has no lines to plan from; plan a multisine or a stepped sine")
    sens = _ga_sensitivity(fit) if obj == "Ga" else _gp_sensitivity(fit)
    f, var_meas = line_variance(e, psd)
    var = sens.to_lines(f, var_meas)
    dof = line_dof(e)
    band = band_hz or tuple(fit.quality.get("fit_band_hz", (f[0], f[-1])))
    keep = (f >= band[0] * (1 - 1e-9)) & (f <= band[1] * (1 + 1e-9))
    n_free = len(sens.names)
    if keep.sum() < n_free + 1:
        raise SpecificationError.on("model", f"only {int(keep.sum())} design lines in the model's fit band "
                                 f"{band[0]:g}-{band[1]:g} Hz; widen the design's band")
    targets = dict(targets or {})
    for t in targets:
        if t not in sens.names:
            raise SpecificationError.on(None, f"{{targets}} {t}: not a free parameter of the {obj} fit ({', '.join(sens.names)})")
    Jc = sens.jac(2 * np.pi * f[keep])
    v1 = var[keep] * e.periods                       # one period's line variance

    def sds(P: int) -> tuple[np.ndarray, np.ndarray]:
        """(fit sd, bound sd) after P periods (a stepped sine: its blocks' dof, whatever P)."""
        J = stacked(Jc, np.sqrt(v1 / P / 2))
        crb = np.sqrt(np.maximum(np.diag(fisher_covariance(J)[0]), 0.0))
        d = line_dof(e, periods=P)[keep] if e.grid is not None else dof[keep]
        return np.sqrt(np.maximum(np.diag(fit_covariance(J, d, draws=draws, seed=seed)), 0.0)), crb

    sd, crb = sds(e.periods)
    params = {}
    for i, n in enumerate(sens.names):
        r = targets.get(n)
        need = None
        if r is not None:
            goal = r * abs(sens.values[i])
            # the bound is a floor: start there, then raise P until the fit's sd meets the goal
            # (each step P <- P_bound * (sd/crb)^2 at P; sd/crb falls with P, so this climbs to the answer)
            need = max(1, math.ceil(e.periods * (crb[i] / goal) ** 2))
            if e.grid is None:
                need = max(1, math.ceil(e.periods * (sd[i] / goal) ** 2))
            else:
                for _ in range(30):
                    s_fit = sds(need)[0][i]
                    if s_fit <= goal:
                        break
                    need = max(need + 1, math.ceil(need * (s_fit / goal) ** 2))
        params[n] = ParameterPrediction(n, sens.units[i], float(sens.values[i]), float(sd[i]), float(crb[i]), r, need)
    period_s = (e.x.size / e.fs_hz)
    notes = []
    if e.grid is None:
        notes.append("stepped sine: one pass is one 'period'; repeat the whole sweep to average")
    if int(dof[keep].min()) <= 6:
        notes.append(f"some lines' variances rest on {int(dof[keep].min())} degrees of freedom: the fit's weights are "
                     "noisy and its sd exceeds the bound; more periods per step (or per multisine) bring it down")
    return ExperimentPlan(experiment, obj, e.periods, period_s, params, int(keep.sum()), noise, int(dof[keep].min()),
                          tuple(notes))


def d_optimal_weights(model: ModelFile, freq_hz: np.ndarray, psd: Callable[[np.ndarray], np.ndarray] | None = None, *,
                      drop: float = 1e-2, check_lines: int = 0,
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
        raise SpecificationError.on(None, "{shape_rule} d-optimal: the model holds no Ga fit; identify the acceleration "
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
    M = np.einsum("kij,kil->kjl", Jr, Jr)                          # each line's information
    refusal = ("{shape_rule} d-optimal: Ga's free parameters cannot all be told apart on these lines ({what}); "
               "widen the band or use {shape_rule} snr")
    try:
        L = np.linalg.cholesky(np.linalg.inv(M.mean(axis=0)))      # whitening by the flat design's
    except np.linalg.LinAlgError:
        raise SpecificationError.on(None, refusal.replace("{what}", "the flat design's information is singular")) from None
    Mw = np.einsum("ja,kjl,lb->kab", L, M, L).reshape(f.size, n * n)
    wv = cp.Variable(f.size, nonneg=True)
    F = cp.reshape(Mw.T @ wv, (n, n), order="F")
    prob = cp.Problem(cp.Maximize(cp.log_det((F + F.T) / 2)), [cp.sum(wv) == 1])
    prob.solve(solver=cp.CLARABEL)
    if wv.value is None:
        raise SpecificationError.on(None, refusal.replace("{what}", f"the design program ends {prob.status}"))
    w = np.maximum(np.asarray(wv.value, float), 0.0)
    w = np.where(w >= drop * w.max(), w, 0.0)
    w = w / w.sum()
    if check_lines:
        pick = np.unique(np.searchsorted(f, np.geomspace(f[0], f[-1], int(check_lines))).clip(0, f.size - 1))
        flat = np.zeros(f.size)
        flat[pick] = 1.0 / pick.size
        w = (1 - check_fraction) * w + check_fraction * flat
    return w
