"""Experiment planning (dualdob.app.plan): the fit's expected standard deviation with estimated
weights, and the velocity experiment's Gp plan against a Monte Carlo of the estimator and fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualdob.app.plan import _gp_sensitivity, fit_covariance, line_dof, plan_experiment
from dualdob.excite.design import design_multisine, stepped_sine
from dualdob.excite.lines import line_grid
from dualdob.modelfile import FittedModel, ModelFile, Param
from dualdob.sweepfile import Experiment
from dualdob.sysid import estimate_frf
from dualdob.sysid.forms import gp_rational, gp_response
from dualdob.sysid.frf import MAX_BLOCKS
from dualdob.sysid.gpform import fit_gp_form

FS = 5000.0
# the reference platform's velocity-loop object: Gp~ = 1 / (s (1.8e-6 s^2 + 3.6e-3 s + 1)), T1 = 3 ms, T2 = 0.6 ms
A1, A2 = 3.6e-3, 1.8e-6
T1, T2 = 3e-3, 6e-4


def _gp_prior(form: str = "lag2") -> ModelFile:
    if form == "lag2":
        params = {"T1": Param(T1, "s", (0.9 * T1, 1.1 * T1)), "T2": Param(T2, "s", (0.9 * T2, 1.1 * T2))}
    else:
        wv, xv = A2 ** -0.5, A1 * A2 ** -0.5 / 2
        params = {"wv": Param(wv, "rad/s", (0.9 * wv, 1.1 * wv)), "xv": Param(xv, "1", (0.9 * xv, 1.1 * xv))}
    gp = FittedModel("1 / (s (T1 s + 1)(T2 s + 1))", params, gp_rational(1.0, A1, A2), quality={"fit_band_hz": [1.0, 300.0]})
    return ModelFile(Ga=None, Gp=gp)


def test_one_line_one_parameter_the_weight_cancels_and_many_equal_lines_follow_the_inverse_chi2_moments() -> None:
    # n equal lines, one parameter: the weighted mean of the lines with weights c_k; its variance
    # E[sum c^2 / (sum c)^2] tends, for many lines, to E[c^2]/(n E[c]^2) = (nu - 2) / (n (nu - 4))
    # (moments of nu / chi2_nu). 400 lines, nu = 10: 8/6 of the bound; the finite-n correction is O(1/n)
    J = np.ones((800, 1))
    cov = fit_covariance(J, np.full(400, 10), draws=4000)[0, 0]
    bound = 1 / 800
    # draws' error: the conditional variance over 4000 draws has a spread of ~1 % of its mean; 5 % is > 5 sd
    assert cov / bound == pytest.approx(8 / 6, rel=0.05)


def test_line_dof_follows_the_estimators_blocks() -> None:
    e = stepped_sine(1.0, 1000.0, 30, 1.0, FS, settle_s=0.5)
    dof = line_dof(e)
    # 1 Hz: max(4 periods, 0.4 s) = 4 periods, 4 blocks; 1000 Hz: 400 periods in blocks of 400 // 16 = 25
    assert dof[0] == 6 and dof[-1] == 2 * (400 // 25 - 1) and dof.max() <= 2 * (2 * MAX_BLOCKS - 1)
    ms = design_multisine(line_grid((5.0, 100.0), FS, period_s=0.2), 1.0, periods=5, optimise=False)
    assert set(line_dof(ms).tolist()) == {8}


@pytest.mark.parametrize("form", ["lag2", "resonant"])
def test_gp_sensitivities_are_the_derivatives_of_the_response(form: str) -> None:
    # oracle: central differences of gp_response in the physical parameters
    s = _gp_sensitivity(_gp_prior(form).Gp)
    w = 2 * np.pi * np.geomspace(1, 300, 20)

    def G(q: np.ndarray) -> np.ndarray:
        if form == "lag2":
            a1, a2 = q[0] + q[1], q[0] * q[1]
        else:
            a1, a2 = 2 * q[1] / q[0], 1 / q[0] ** 2
        return gp_response(1.0, a1, a2, w)

    J = s.jac(w)
    for i in range(2):
        h = 1e-6 * s.values[i]
        d = np.zeros(2)
        d[i] = h
        fd = (G(s.values + d) - G(s.values - d)) / (2 * h)
        # truncation ~ (h/q)^2 = 1e-12 of the value, rounding ~ eps |G| / h: measured at most 1.4e-8
        # of the column (lag2's T2, a column small beside |G| / T2), so atol widened from 1e-7 to
        # 2e-7 of the column, 15x
        assert np.allclose(J[:, i], fd, rtol=0, atol=2e-7 * np.abs(fd).max())


# 4 periods give each line's variance 6 degrees of freedom: chi2/dof runs above 1 (E[nu/chi2_nu] = 1.5) and the fit
# warns on some seeds; the warning is right and not what this test is about
@pytest.mark.filterwarnings("ignore::dualdob.errors.DualdobWarning")
def test_velocity_plan_agrees_with_a_monte_carlo_of_the_estimator_and_the_fit() -> None:
    # Ground truth: a 4-period multisine v [rad/s] through the velocity object w/v = s Gp~ in steady state (each
    # line's exact response), white output noise on w; each seed: estimate_frf (periodic) + fit_gp_form lag2.
    # The plan of the same design must give the sample sd of T1 and T2.
    g = line_grid((1.0, 300.0), FS, period_s=1.0, lines="log:40")
    e = design_multisine(g, 1.0, periods=4)
    density = 2e-3                                   # rad/s/sqrt(Hz): sd per sample sqrt(S fs / 2)
    sd = density * math.sqrt(FS / 2)
    n = np.arange(g.period_samples * e.periods)
    w_k = 2 * np.pi * g.freq_hz
    H = gp_response(1.0, A1, A2, w_k) * 1j * w_k     # w/v
    y0 = sum(a * abs(h) * np.cos(2 * np.pi * k * n / g.period_samples + ph + np.angle(h))
             for a, h, k, ph in zip(e.amplitudes, H, g.bins, e.phases))
    R = 300
    est = []
    for seed in range(R):
        y = y0 + sd * np.random.default_rng(seed).normal(size=y0.size)
        ex = Experiment("velocity", FS, "multisine", e.signal, y, period_samples=g.period_samples, excited_bins=g.bins)
        m = fit_gp_form(estimate_frf(ex), form="lag2")
        est.append([m.params["T1"].value, m.params["T2"].value])
    mc = np.std(est, axis=0, ddof=1)
    plan = plan_experiment(e, _gp_prior(), lambda f: np.full(np.shape(f), density**2), "white", experiment="velocity")
    pred = np.array([plan.params["T1"].sd, plan.params["T2"].sd])
    crb = np.array([plan.params["T1"].crb_sd, plan.params["T2"].crb_sd])
    # the sample sd of R = 300 seeds has a relative standard error 1/sqrt(2 (R - 1)) = 4.1 %; 15 % is 3.7 of them
    assert np.all(np.abs(mc / pred - 1) < 0.15), (mc, pred)
    # with 4 periods (nu = 6) the estimated weights cost precision: the prediction sits well above the bound
    # (1.27x measured), and the Monte Carlo with it (1.12 is 3 standard errors above 1)
    assert np.all(pred / crb > 1.15) and np.all(mc / crb > 1.12)


def test_rational_gp_plan_bound_is_the_fits_own_covariance_on_exact_lines() -> None:
    # oracle: sysid's rational fit of w/v (Gp~ = R/s) on noise-free lines carrying the design's variances reports
    # (J^T J)^-1 at its estimate (chi2 = 0, so unscaled): the plan's bound for the same lines must be that
    from dualdob.excite.noise import line_variance
    from dualdob.sweepfile import FRFData

    g = line_grid((1.0, 300.0), FS, period_s=1.0, lines="log:40")
    e = design_multisine(g, 1.0, periods=4, optimise=False)
    psd = lambda f: np.full(np.shape(f), 4e-6)  # noqa: E731
    f, v = line_variance(e, psd)
    w = 2 * np.pi * f
    H = gp_response(1.0, A1, A2, w) * 1j * w
    m = fit_gp_form(FRFData(f, H, None, v), form="rational:2/0")
    prior = ModelFile(Ga=None, Gp=m)
    plan = plan_experiment(e, prior, psd, "white", experiment="velocity")
    sd_fit = np.sqrt(np.diag(m.covariance))
    bound = np.array([plan.params[n].crb_sd for n in m.covariance_params])
    # the same bound by two paths (sysid's fit at its estimate, the plan at the prior's values = the estimate):
    # they differ only by the estimate's rounding in the model file and the SVD's rounding, < 1e-6 relative
    assert np.allclose(bound, sd_fit, rtol=1e-6)


def _ga_prior() -> ModelFile:
    """Eq. 34 of the paper, fitted through the hold at FS (as bench/bench_excite.py section 3)."""
    from dualdob.lti import Rational
    from dualdob.sysid.forms import GA_PARAMS, GA_UNITS, ga_from_rational

    eq34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))
    p = ga_from_rational(eq34)
    params = {n: Param(float(v), GA_UNITS[n], (0.9 * v, 1.1 * v)) for n, v in zip(GA_PARAMS, p)}
    return ModelFile(Ga=FittedModel("Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))", params, eq34,
                                    quality={"fit_band_hz": [1.0, 1000.0], "sampling_hz": FS}), Gp=None)


def test_default_multisine_is_no_worse_than_the_default_stepped_sine() -> None:
    # same measuring time and peak (1 V), white noise: excite's default lines and period for
    # 1-1000 Hz (one period dropped as the transient) against simulate's 30-step stepped sine.
    # The plan is the oracle here; bench_excite section 3 checks it against a Monte Carlo of the
    # fit (within 7.5 % over 400 seeds), so each ratio must hold with a 10 % margin.
    from dualdob.excite.lines import DEFAULT_LINES

    psd = lambda f: np.full(np.shape(f), 4e-6)  # noqa: E731
    ss = stepped_sine(1.0, 1000.0, 30, 1.0, FS, settle_s=0.5)
    g = line_grid((1.0, 1000.0), FS, period_s=1.0, lines=DEFAULT_LINES)
    ms = design_multisine(g, 1.0, periods=int(ss.duration_s // g.period_s) - 1)
    a, b = (plan_experiment(e, _ga_prior(), psd, "white") for e in (ss, ms))
    ratio = {k: b.params[k].sd / a.params[k].sd for k in a.params}
    assert set(ratio) == {"Ka", "wn", "xi", "Ta"}
    # the 10 % margin over the plan's 7.5 % Monte Carlo agreement (above)
    assert all(r * 1.10 <= 1.0 for r in ratio.values()), ratio
