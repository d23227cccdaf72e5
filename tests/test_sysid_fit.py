"""Fits of Ga~ and Gp~: exact recovery, Jacobians, CRB, coverage, identifiability refusals."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from dualdob.discretize import zoh_frequency_response
from dualdob.errors import collect_warnings
from dualdob.lti import Rational
from dualdob.sweepfile import FRFData
from dualdob.sysid import IdentificationError, crb_ga, crb_gp, fit_ga, fit_gp
from dualdob.sysid.forms import (
    TA_JACOBIAN_FLOOR_S,
    ga_from_rational,
    ga_jacobian,
    ga_jacobian_zoh,
    ga_rational,
    ga_response,
    ga_response_zoh,
    gp_jacobian,
    gp_response,
)

from .zoh_oracle import zoh_partial_fractions

EQ34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))
P34 = ga_from_rational(EQ34)
NAMES = ("Ka", "wn", "xi", "Ta")


def test_eq34_factorisation_matches_poles():
    # independent oracle: the poles of Eq. 34 from numpy.roots
    Ka, wn, xi, Ta = P34
    poles = np.sort_complex(EQ34.poles())
    # measured equal (0 error): Ka is one division (1e-12 is 4000 eps); wn, xi, Ta against
    # numpy.roots, whose simple roots carry eps times their condition (1e-9 allows 1e6 of it)
    assert np.isclose(Ka, 3.439 / 1720, rtol=1e-12)
    assert np.isclose(-1 / Ta, poles[0].real, rtol=1e-9)            # -2857 rad/s
    pair = poles[1]
    assert np.isclose(wn, abs(pair), rtol=1e-9) and np.isclose(xi, -pair.real / abs(pair), rtol=1e-9)


def test_noise_free_eq34_recovered_to_1e6():
    f = np.geomspace(0.5, 300, 50)
    H = EQ34.freqresp(2 * np.pi * f)
    m = fit_ga(FRFData(f, H, None, np.full(f.size, 1e-24)))
    got = np.array([m.params[k].value for k in NAMES])
    # noise-free lines and a fit stopped at xtol = ftol = 1e-14 (dualdob/sysid/wls.py): measured
    # 8.9e-16 on the parameters and 5.9e-16 on the response; 1e-6 is the claim the name makes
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
        # central differences at h = 1e-6 p (truncation ~h^2, round-off ~eps / 1e-6 = 2e-10
        # relative): measured at most 2.7 % of this tolerance (37x)
        assert np.allclose(J[:, i], fd, rtol=1e-6, atol=1e-12 * np.abs(fd).max())
    Jp = gp_jacobian(1.2, 0.004, 2e-6, w, 3e-4)
    for i, (dK, da1, da2, dd) in enumerate(np.eye(4) * np.array([1e-6, 1e-9, 1e-12, 1e-10])):
        fd = (gp_response(1.2 + dK, 0.004 + da1, 2e-6 + da2, w, 3e-4 + dd) -
              gp_response(1.2 - dK, 0.004 - da1, 2e-6 - da2, w, 3e-4 - dd)) / (2 * (dK + da1 + da2 + dd))
        # measured at most 1.1e-7 relative, except the a2 column at the lowest lines (2.0e-6), where
        # a2 w^2 is 8e-5 of the response and the difference keeps eps |G| / (h |dG/da2|) ~ 1e-6
        # of it; rtol widened from 1e-5 to 3e-5, 15x that
        assert np.allclose(Jp[:, i], fd, rtol=3e-5)


def test_zoh_response_matches_scipy_cont2discrete():
    # oracle: scipy's exact ZOH discretisation of the polynomials, evaluated with freqz
    f = np.array([0.5, 5, 50, 500, 2000])
    num, den, _ = scipy.signal.cont2discrete((EQ34.num, EQ34.den), 1 / 5000, method="zoh")
    ref = scipy.signal.freqz(np.squeeze(num), den, worN=f, fs=5000)[1]
    # cont2discrete's polynomials near z = 1 keep fewer digits: measured 4.2e-10; 1e-7 is 240x
    assert np.allclose(zoh_frequency_response(EQ34, 2 * np.pi * f, 5000), ref, rtol=1e-7)


@pytest.mark.parametrize("p", [P34, P34 * [1, 1, 1, 1e-3], np.array([-2e-3, 2 * np.pi * 900, 0.02, 1e-4]),
                               np.array([2e-3, 30.0, 3.0, 2e-3])])
def test_zoh_response_matches_partial_fractions(p):
    # resonance inside and near the top of the band, a fast Ta (the state space keeps 9 digits at
    # 0.1 Hz there, the residues 11), real poles (xi > 1), negative Ka
    w = 2 * np.pi * np.geomspace(0.1, 2400, 60)
    g = ga_rational(p)
    # measured at most 2.0e-10 over the four cases (the fast Ta's); 1e-8 is 49x
    np.testing.assert_allclose(ga_response_zoh(p, w, 5000), zoh_partial_fractions(g.num, g.den, w, 5000), rtol=1e-8)


def test_zoh_response_at_repeated_poles():
    """xi = 1 (a double pole), and the squared denominators of the Jacobian columns (a fourfold
    pole at xi = 1, a double pair below): the resolvent holds where the residues are not
    defined. Oracles: partial fractions with the poles split, ``(G(xi - d) + G(xi + d)) / 2``
    for ``Q`` and ``Q(xi - d) Q(xi + d)`` for ``Q^2`` (both O(d^2) from the repeated case, the
    response being smooth in the coefficients; for the fourfold pole, whose split roots
    numpy.roots finds only to about eps^(1/4), d = 1e-2 and 5e-3 extrapolated to d = 0), and
    scipy's cont2discrete + freqz on the expanded polynomials (which lose digits near z = 1 at
    5 kHz: measured 1.9e-5 for the fourfold pole, 8.3e-6 for the double pair)."""
    Ka, wn, _, Ta = P34

    def Q(x):
        return np.array([1 / wn**2, 2 * x / wn, 1.0])

    def pf(den, w, fs):
        return zoh_partial_fractions([Ka, 0.0, 0.0], np.polymul(den, [Ta, 1.0]), w, fs)

    for fs in (5000.0, 400.0):
        w = 2 * np.pi * np.geomspace(0.5, 0.48 * fs, 40)
        for xi, power in ((1.0, 1), (1.0, 2), (0.35, 2)):
            den = np.polymul(Q(xi), [Ta, 1.0]) if power == 1 else np.polymul(np.polymul(Q(xi), Q(xi)), [Ta, 1.0])
            got = zoh_frequency_response(Rational(np.array([Ka, 0.0, 0.0]), den), w, fs)
            # the oracles' own errors: the split, c d^2 with c = 1.0 (measured 1.0e-8 at d = 1e-4, 4x at
            # 2d), so 1e-7 is 10x; the extrapolation stops at a round-off floor of the clustered roots
            # (measured 6.6e-7 at d = 5e-3, 5.7e-7 at 2.5e-3), so rtol widened from 1e-6 to 7e-6,
            # 10x, still below the 2.5e-5 of the unextrapolated split
            if power == 1:
                split, rtol = (pf(Q(xi - 1e-4), w, fs) + pf(Q(xi + 1e-4), w, fs)) / 2, 1e-7
            else:
                def pair(d):
                    return pf(np.polymul(Q(xi - d), Q(xi + d)), w, fs)
                split, rtol = (4 * pair(5e-3) - pair(1e-2)) / 3, 7e-6      # Richardson: O(d^4)
            np.testing.assert_allclose(got, split, rtol=rtol, err_msg=f"xi={xi}, power {power}, fs {fs}")
            num, dend, _ = scipy.signal.cont2discrete(([Ka, 0.0, 0.0], den), 1 / fs, method="zoh")
            ref = scipy.signal.freqz(np.squeeze(num), dend, worN=w / (2 * np.pi), fs=fs)[1]
            # the expanded polynomials' loss (docstring): measured 1.9e-5 at 5 kHz, so rtol widened
            # from 1e-4 to 2e-4 (10x); at 400 Hz 6.7e-10, 1e-6 is 1500x
            np.testing.assert_allclose(got, ref, rtol=2e-4 if fs > 1e3 else 1e-6, err_msg=f"xi={xi}, power {power}, fs {fs}")


def test_zoh_response_as_ta_goes_to_zero():
    """A fast pole -1/Ta maps to e^{-T/Ta} -> 0: the sampled response tends to that of the
    second-order Ka s^2/Q with its direct term Ka wn^2 delayed by one sample (a strictly proper
    plant reads the held input one period late), while Ta = 0 itself passes the direct term at
    once (partial fractions and cont2discrete agree on both)."""
    w = 2 * np.pi * np.geomspace(0.5, 2400, 40)
    fs = 5000.0
    Ka, wn, xi, _ = P34
    q = ga_rational([Ka, wn, xi, 0.0])                 # Ka s^2 / Q, biproper
    at0 = zoh_frequency_response(q, w, fs)
    num, den, _ = scipy.signal.cont2discrete((q.num, q.den), 1 / fs, method="zoh")
    # measured 9.0e-10 (cont2discrete's polynomials) and 9.3e-14 (partial fractions): 110x and 1e4x
    np.testing.assert_allclose(at0, scipy.signal.freqz(np.squeeze(num), den, worN=w / (2 * np.pi), fs=fs)[1], rtol=1e-7)
    np.testing.assert_allclose(at0, zoh_partial_fractions(q.num, q.den, w, fs), rtol=1e-9)
    limit = at0 + Ka * wn**2 * (np.exp(-1j * w / fs) - 1)
    dist = []
    for Ta in (1e-5, 1e-7, 1e-9):
        got = ga_response_zoh([Ka, wn, xi, Ta], w, fs)
        g = ga_rational([Ka, wn, xi, Ta])
        # the residues of the fast pole cancel as Ta -> 0: measured at most 7.4e-9; 1e-7 is 13x
        np.testing.assert_allclose(got, zoh_partial_fractions(g.num, g.den, w, fs), rtol=1e-7, err_msg=f"Ta={Ta}")
        dist.append(np.max(np.abs(got - limit)) / (Ka * wn**2))
    # the distance to the limit, on the scale of the direct term, shrinks like Ta (the residues
    # move by O(wn Ta); e^{-T/Ta} is 2e-9 already at 1e-5 s): measured 1.75 wn Ta and ratios
    # 100.0, 100.4 per decade of Ta; the factor-2 window refuses an O(1) or O(Ta^2) law
    assert dist[0] < 4 * wn * 1e-5
    assert 50 < dist[0] / dist[1] < 200 and 50 < dist[1] / dist[2] < 200, dist


@pytest.mark.parametrize("p", [P34, P34 * [1, 1, 1, 1e-3], np.array([P34[0], P34[1], 0.99, P34[3]]),
                               np.array([-2e-3, 2 * np.pi * 900, 0.02, 1e-4])])
def test_zoh_jacobian_matches_finite_differences_of_partial_fractions(p):
    w = 2 * np.pi * np.geomspace(0.5, 2400, 30)
    J = ga_jacobian_zoh(p, w, 5000)
    for i in range(4):
        # Ta: an absolute step, as the response varies in Ta on the scale 1/wn and keeps few digits
        # of its (small) change when Ta is small
        h = 1e-6 * abs(p[i]) if i < 3 else 3e-8
        dp = np.zeros(4)
        dp[i] = h
        gp, gm = ga_rational(p + dp), ga_rational(p - dp)
        fd = (zoh_partial_fractions(gp.num, gp.den, w, 5000) - zoh_partial_fractions(gm.num, gm.den, w, 5000)) / (2 * h)
        # the partial fractions near the double pole (xi = 0.99) lose digits to the close residues:
        # measured 25 % of rtol 1e-5, atol 1e-7 of the peak there (the other cases <= 1.1 %), so both
        # widened 3x, to 3e-5 and 3e-7 (12x); a wrong term is O(1) of the column
        np.testing.assert_allclose(J[:, i], fd, rtol=3e-5, atol=3e-7 * np.abs(fd).max(), err_msg=f"column {i}")
    # columns are selected by index, in the order asked for; the caller's response gives the Ka column
    np.testing.assert_array_equal(ga_jacobian_zoh(p, w, 5000, (3, 0)), J[:, [3, 0]])
    # the same arithmetic with the response passed in: measured 2.2e-16; 1e-9 allows reordering
    np.testing.assert_allclose(ga_jacobian_zoh(p, w, 5000, response=ga_response_zoh(p, w, 5000)), J, rtol=1e-9)


def test_zoh_jacobian_at_a_double_pole():
    """At xi = 1 the columns (denominators with a fourfold and a triple pole) are the slopes of
    the sampled response, whose values there the partial fractions checked from both sides."""
    w = 2 * np.pi * np.geomspace(0.5, 2400, 30)
    p = np.array([P34[0], P34[1], 1.0, P34[3]])
    J = ga_jacobian_zoh(p, w, 5000)
    for i in range(4):
        h = 1e-6 * p[i] if i < 3 else 3e-8
        dp = np.zeros(4)
        dp[i] = h
        fd = (ga_response_zoh(p + dp, w, 5000) - ga_response_zoh(p - dp, w, 5000)) / (2 * h)
        # central differences (truncation ~h^2, round-off ~eps / h): measured at most 0.19 % of this
        # tolerance (520x)
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max(), err_msg=f"column {i}")


def test_zoh_jacobian_ta_column_at_the_bound():
    """At Ta = 0 (a fit with Ta fixed there) the other columns are those of the second-order
    model; the Ta column, not defined there, is its value at the floor, which is the slope of
    the Ta -> 0+ branch (finite differences of the partial fractions at 1e-7 s and 1e-8 s)."""
    w = 2 * np.pi * np.geomspace(0.5, 2400, 30)
    p0 = np.array([P34[0], P34[1], P34[2], 0.0])
    J0 = ga_jacobian_zoh(p0, w, 5000)
    assert np.all(np.isfinite(J0))
    # the floor is what Ta = 0 and Ta = 1e-300 evaluate: the same arithmetic, measured equal;
    # the default rtol 1e-7 only allows a different order of operations
    np.testing.assert_allclose(J0[:, 3], ga_jacobian_zoh(p0 + [0, 0, 0, TA_JACOBIAN_FLOOR_S], w, 5000)[:, 3])
    np.testing.assert_allclose(J0[:, 3], ga_jacobian_zoh(p0 + [0, 0, 0, 1e-300], w, 5000, (3,))[:, 0])
    a, b = ga_rational(p0 + [0, 0, 0, 1e-8]), ga_rational(p0 + [0, 0, 0, 1e-7])
    slope = (zoh_partial_fractions(b.num, b.den, w, 5000) - zoh_partial_fractions(a.num, a.den, w, 5000)) / 9e-8
    # a one-sided chord (truncation ~ its 1e-7 s width): measured 2.9 % of this tolerance (35x)
    np.testing.assert_allclose(J0[:, 3], slope, rtol=1e-4, atol=1e-5 * np.abs(slope).max())
    q = ga_rational(p0)                                  # Ka s^2 / Q
    h = 1e-6 * P34[1]
    qp, qm = ga_rational(p0 + [0, h, 0, 0]), ga_rational(p0 - [0, h, 0, 0])
    fd = (zoh_partial_fractions(qp.num, qp.den, w, 5000) - zoh_partial_fractions(qm.num, qm.den, w, 5000)) / (2 * h)
    # central differences: measured 0.045 % of the tolerance; the Ka column against the response
    # itself (exactly linear in Ka): measured 9.6e-14, 1e-9 is 1e4x
    np.testing.assert_allclose(J0[:, 1], fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())
    np.testing.assert_allclose(J0[:, 0] * P34[0], zoh_partial_fractions(q.num, q.den, w, 5000), rtol=1e-9)


def test_zoh_fit_recovers_continuous_parameters():
    f = np.geomspace(0.5, 400, 40)
    H = zoh_partial_fractions(EQ34.num, EQ34.den, 2 * np.pi * f, 5000)
    m = fit_ga(FRFData(f, H, None, np.full(f.size, 1e-24)), sampling_hz=5000)
    got = np.array([m.params[k].value for k in NAMES])
    # noise-free lines: measured 1.2e-14; 1e-6 is far above it and far below the 2.6 % bias of
    # the continuous fit below
    assert np.max(np.abs(got / P34 - 1)) < 1e-6
    # fitting the same data as continuous biases Ta (the aliases): the option matters
    m2 = fit_ga(FRFData(f, H, None, np.full(f.size, 1e-24)), known_delay_s=1e-4)
    lo, hi = m2.params["Ta"].ci95
    # measured a 2.6 % bias; the 1 % threshold sits between it and the 1e-14 of the fit above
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
    # sampling bounds of 100 draws (fixed seeds): a 95 % rate has a binomial sd of 2.2 points, so
    # 90-99 % is about 2 sd either side (measured 94-97 %); a sample sd scatters by
    # 1/sqrt(2 * 99) = 7 %, so 0.8-1.2 is 2.8 sd (measured 0.95-1.01); the mean's sd is
    # crb / sqrt(100), and 3 of it bounds the bias (measured at most 1.4 of it)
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
    # differences at h = 1e-7 p: measured 5.7e-9 relative; 1e-4 is far above it and far below a
    # missing factor (a wrong variance split is 2x)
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
    # noise-free lines with the true Ta: measured 3.3e-16; 1e-6 is far above the solver's 1e-14
    assert abs(m2.params["wn"].value / P34[1] - 1) < 1e-6


def test_no_resonance_in_band_and_too_few_lines_refused():
    f = np.geomspace(30, 300, 30)
    H = EQ34.freqresp(2 * np.pi * f)
    rng = np.random.default_rng(0)
    Hn = H * (1 + 0.01 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)))
    with pytest.raises(IdentificationError, match="resonance|not identifiable"):
        fit_ga(FRFData(f, Hn, None, (0.014 * np.abs(H)) ** 2))
    with pytest.raises(IdentificationError, match="paper needs >= 8 lines in the band; there are 3 usable"):
        fit_ga(FRFData(f[:3], H[:3], None, None))
    with pytest.raises(IdentificationError, match="only Ta"):
        fit_ga(FRFData(f, H, None, None), fixed={"wn": 1.0})


def test_gp_noise_free_distinct_and_with_gain_delay():
    f = np.geomspace(1, 200, 30)
    w = 2 * np.pi * f
    T1, T2 = 0.006, 0.0006
    H = gp_response(1.0, T1 + T2, T1 * T2, w)
    m = fit_gp(FRFData(f, H, None, np.full(f.size, 1e-26)), from_velocity=False)
    # noise-free lines: measured at most 1.8e-16 relative here and below; 1e-6 and 1e-5 are far
    # above the solver's 1e-14 stopping tolerance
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
    # 0.5 % noise on 25 lines: measured 0.087 % off (at most 0.24 % over seeds 0-9); 5 % is 20x
    # that, and far below the error of two poles a decade apart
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
    # sampling bounds of 60 draws (fixed seeds): a sample sd scatters by 1/sqrt(2 * 59) = 9 %, so
    # 0.75-1.2 is 2.7 and 2.2 sd (measured 0.83 and 1.00); a 95 % coverage has a binomial sd of
    # 2.8 points and 0.88 is 2.5 sd below (measured 60 of 60)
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
            # a wrong start's minimum is O(1) off; the right one measured at most 5.6e-4 off (CI
            # half-widths 0.06-0.23 %), all six inside their CIs; the fallback for a truth just
            # outside its CI widened from 2e-3 to 6e-3, 10x that
            assert lo <= sw.truth[k] <= hi or abs(m.params[k].value / sw.truth[k] - 1) < 6e-3, (unit, k)
