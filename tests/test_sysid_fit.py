"""Fits of Ga~ and Gp~: exact recovery, Jacobians, CRB, coverage, identifiability refusals."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from dualdob.errors import collect_warnings
from dualdob.lti import Rational
from dualdob.sweepfile import FRFData
from dualdob.sysid import IdentificationError, crb_ga, crb_gp, fit_ga, fit_gp
from dualdob.sysid.forms import ga_from_rational, ga_jacobian, ga_response, gp_jacobian, gp_response, zoh_response

EQ34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))
P34 = ga_from_rational(EQ34)
NAMES = ("Ka", "wn", "xi", "Ta")


def test_eq34_factorisation_matches_poles():
    # independent oracle: the poles of Eq. 34 from numpy.roots
    Ka, wn, xi, Ta = P34
    poles = np.sort_complex(EQ34.poles())
    assert np.isclose(Ka, 3.439 / 1720, rtol=1e-12)
    assert np.isclose(-1 / Ta, poles[0].real, rtol=1e-9)            # -2857 rad/s
    pair = poles[1]
    assert np.isclose(wn, abs(pair), rtol=1e-9) and np.isclose(xi, -pair.real / abs(pair), rtol=1e-9)


def test_noise_free_eq34_recovered_to_1e6():
    f = np.geomspace(0.5, 300, 50)
    H = EQ34.freqresp(2 * np.pi * f)
    m = fit_ga(FRFData(f, H, None, np.full(f.size, 1e-24)))
    got = np.array([m.params[k].value for k in NAMES])
    assert np.max(np.abs(got / P34 - 1)) < 1e-6
    assert np.allclose(m.tf.freqresp(2 * np.pi * f), H, rtol=1e-6)


def test_jacobians_match_finite_differences():
    w = 2 * np.pi * np.geomspace(1, 300, 20)
    J = ga_jacobian(P34, w)
    for i in range(4):
        h = 1e-6 * P34[i]
        dp = np.zeros(4)
        dp[i] = h
        fd = (ga_response(P34 + dp, w) - ga_response(P34 - dp, w)) / (2 * h)
        assert np.allclose(J[:, i], fd, rtol=1e-6, atol=1e-12 * np.abs(fd).max())
    Jp = gp_jacobian(1.2, 0.004, 2e-6, w, 3e-4)
    for i, (dK, da1, da2, dd) in enumerate(np.eye(4) * np.array([1e-6, 1e-9, 1e-12, 1e-10])):
        fd = (gp_response(1.2 + dK, 0.004 + da1, 2e-6 + da2, w, 3e-4 + dd) -
              gp_response(1.2 - dK, 0.004 - da1, 2e-6 - da2, w, 3e-4 - dd)) / (2 * (dK + da1 + da2 + dd))
        assert np.allclose(Jp[:, i], fd, rtol=1e-5)


def test_zoh_response_matches_scipy_cont2discrete():
    # oracle: scipy's exact ZOH discretisation evaluated with freqz
    f = np.array([0.5, 5, 50, 500, 2000])
    num, den, _ = scipy.signal.cont2discrete((EQ34.num, EQ34.den), 1 / 5000, method="zoh")
    ref = scipy.signal.freqz(np.squeeze(num), den, worN=f, fs=5000)[1]
    assert np.allclose(zoh_response(EQ34.num, EQ34.den, 2 * np.pi * f, 5000), ref, rtol=1e-7)


def test_zoh_fit_recovers_continuous_parameters():
    f = np.geomspace(0.5, 400, 40)
    H = zoh_response(EQ34.num, EQ34.den, 2 * np.pi * f, 5000)
    m = fit_ga(FRFData(f, H, None, np.full(f.size, 1e-24)), sampling_hz=5000)
    got = np.array([m.params[k].value for k in NAMES])
    assert np.max(np.abs(got / P34 - 1)) < 1e-6
    # fitting the same data as continuous biases Ta (the aliases): the option matters
    m2 = fit_ga(FRFData(f, H, None, np.full(f.size, 1e-24)), known_delay_s=1e-4)
    lo, hi = m2.params["Ta"].ci95
    assert abs(m2.params["Ta"].value / P34[3] - 1) > 0.01 and not (lo <= P34[3] <= hi)


def _mc_lines():
    f = np.geomspace(1, 300, 30)
    G = EQ34.freqresp(2 * np.pi * f)
    var = (0.01 * np.abs(G)) ** 2          # 1 % complex noise per line
    return f, G, var


def test_coverage_and_efficiency_against_crb():
    """FRF-level Monte Carlo, 100 seeds: 95 % CIs cover in 90-99 %, sd within 1.2x sqrt(CRB)."""
    f, G, var = _mc_lines()
    crb = np.sqrt(np.diag(crb_ga(P34, f, var)))
    est, cover = [], []
    for seed in range(100):
        rng = np.random.default_rng(seed)
        e = np.sqrt(var / 2) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
        m = fit_ga(FRFData(f, G + e, None, var))
        est.append([m.params[k].value for k in NAMES])
        cover.append([m.params[k].ci95[0] <= t <= m.params[k].ci95[1] for k, t in zip(NAMES, P34)])
    est, cover = np.array(est), np.array(cover)
    rate = cover.mean(axis=0)
    ratio = est.std(axis=0, ddof=1) / crb
    assert np.all((rate >= 0.90) & (rate <= 0.99)), dict(zip(NAMES, rate))
    assert np.all(ratio <= 1.2) and np.all(ratio >= 0.8), dict(zip(NAMES, ratio))
    assert np.all(np.abs(est.mean(axis=0) - P34) < 3 * crb / np.sqrt(100) + 1e-15)   # unbiased


def test_crb_is_inverse_fisher_by_brute_force():
    # oracle: Fisher information from numerical second differences of the log-likelihood's mean
    f, G, var = _mc_lines()
    w = 2 * np.pi * f
    J = np.empty((2 * f.size, 4))
    for i in range(4):
        h = 1e-7 * P34[i]
        dp = np.zeros(4)
        dp[i] = h
        d = (ga_response(P34 + dp, w) - ga_response(P34 - dp, w)) / (2 * h) / np.sqrt(var / 2)
        J[:, i] = np.concatenate([d.real, d.imag])
    assert np.allclose(crb_ga(P34, f, var), np.linalg.inv(J.T @ J), rtol=1e-4)


def test_ta_fixed_when_band_stops_far_below_its_corner():
    f = np.geomspace(0.5, 20, 30)
    H = EQ34.freqresp(2 * np.pi * f)
    with collect_warnings() as warns:
        m = fit_ga(FRFData(f, H, None, (0.002 * np.abs(H)) ** 2))
    ta = m.params["Ta"]
    assert ta.value == 0.0 and ta.ci95 is None and "Ta" in ta.note and "fixed" in ta.note
    assert any("Ta" in w for w in warns)
    assert m.covariance_params == ("Ka", "wn", "xi")
    # caller-fixed Ta is honoured and stated
    m2 = fit_ga(FRFData(f, H, None, (0.002 * np.abs(H)) ** 2), fixed={"Ta": P34[3]})
    assert m2.params["Ta"].value == P34[3] and "caller" in m2.params["Ta"].note
    assert abs(m2.params["wn"].value / P34[1] - 1) < 1e-6


def test_no_resonance_in_band_and_too_few_lines_refused():
    f = np.geomspace(30, 300, 30)
    H = EQ34.freqresp(2 * np.pi * f)
    rng = np.random.default_rng(0)
    Hn = H * (1 + 0.01 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)))
    with pytest.raises(IdentificationError, match="resonance|not identifiable"):
        fit_ga(FRFData(f, Hn, None, (0.014 * np.abs(H)) ** 2))
    with pytest.raises(IdentificationError, match="only 3 usable"):
        fit_ga(FRFData(f[:3], H[:3], None, None))
    with pytest.raises(IdentificationError, match="only Ta"):
        fit_ga(FRFData(f, H, None, None), fixed={"wn": 1.0})


def test_gp_noise_free_distinct_and_with_gain_delay():
    f = np.geomspace(1, 200, 30)
    w = 2 * np.pi * f
    T1, T2 = 0.006, 0.0006
    H = gp_response(1.0, T1 + T2, T1 * T2, w)
    m = fit_gp(FRFData(f, H, None, np.full(f.size, 1e-26)), from_velocity=False)
    assert np.isclose(m.params["T1"].value, T1, rtol=1e-6) and np.isclose(m.params["T2"].value, T2, rtol=1e-6)
    H2 = gp_response(1.3, T1 + T2, T1 * T2, w, 4e-4)
    # from the velocity object w/v = s Gp (the sweep file's experiment)
    m2 = fit_gp(FRFData(f, H2 * 1j * w, None, np.full(f.size, 1e-22)), fit_gain=True, fit_delay=True)
    assert np.isclose(m2.params["K"].value, 1.3, rtol=1e-6)
    assert np.isclose(m2.params["delay"].value, 4e-4, rtol=1e-5)
    assert np.isclose(m2.params["T1"].value, T1, rtol=1e-5) and np.isclose(m2.delay_s, 4e-4, rtol=1e-5)


def test_gp_double_pole_reported():
    f = np.geomspace(1, 100, 25)
    w = 2 * np.pi * f
    T = 0.0028
    H = gp_response(1.0, 2 * T, T * T, w)
    rng = np.random.default_rng(1)
    var = (0.005 * np.abs(H)) ** 2
    Hn = H + np.sqrt(var / 2) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    with collect_warnings() as warns:
        m = fit_gp(FRFData(f, Hn, None, var), from_velocity=False)
    assert m.params["T1"].value == m.params["T2"].value
    assert abs(m.params["T1"].value / T - 1) < 0.05
    assert any("double pole" in x for x in warns) and "double pole" in m.params["T1"].note


def test_gp_coverage_against_crb():
    f = np.geomspace(1, 200, 25)
    w = 2 * np.pi * f
    T1, T2 = 0.006, 0.0008
    H = gp_response(1.0, T1 + T2, T1 * T2, w)
    var = (0.01 * np.abs(H)) ** 2
    crb = np.sqrt(np.diag(crb_gp(1.0, T1, T2, f, var)))       # of (a1, a2)
    a = []
    cov1 = 0
    for seed in range(60):
        rng = np.random.default_rng(1000 + seed)
        Hn = H + np.sqrt(var / 2) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
        m = fit_gp(FRFData(f, Hn, None, var), from_velocity=False)
        t1, t2 = m.params["T1"].value, m.params["T2"].value
        a.append([t1 + t2, t1 * t2])
        lo, hi = m.params["T1"].ci95
        cov1 += lo <= T1 <= hi
    ratio = np.std(a, axis=0, ddof=1) / crb
    assert np.all(ratio <= 1.2) and np.all(ratio >= 0.75), ratio
    assert 0.88 <= cov1 / 60 <= 1.0


def test_few_lines_through_the_hold_fit_from_every_start(tmp_path):
    """Units of a synthetic lot (12 stepped-sine lines, fitted through the hold) whose linear start
    has Ta = 0 or the wrong sign of Ka: the fit keeps the best of its starts and lands on the truth."""
    from dualdob.fleet.lot import simulate_lot
    from dualdob.platform import load_platform
    from dualdob.sweepfile import read_sweep
    from dualdob.sysid import identify

    simulate_lot(load_platform(), tmp_path, 34, seed=0)
    for unit in ("unit-0031", "unit-0033"):
        sw = read_sweep(tmp_path / f"{unit}.h5")
        with collect_warnings():
            m = identify(sw).model.Ga
        for k in ("Ka", "wn", "xi"):
            lo, hi = m.params[k].ci95
            assert lo <= sw.truth[k] <= hi or abs(m.params[k].value / sw.truth[k] - 1) < 2e-3, (unit, k)
