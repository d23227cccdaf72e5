"""The paper's form of Ga (dualdob.gaform) and the velocity object (dualdob.velocity).

Oracles: python-control builds ``Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))`` as a product
of its factors, and scipy.signal.tf2zpk finds its poles; the velocity object is python-control's
``feedback`` of the two inner loops. Tolerances: factoring a cubic through its roots loses
about ``cond * eps`` with a condition number below 1e3 for these pole spreads (wn/(1/Ta) down
to 1e-2), so 1e-10 relative is a bound with a margin of 100 over 1e3 * 2.2e-16.
"""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest
import scipy.signal

from dualdob.gaform import GaForm, factor_ga, ga_rational
from dualdob.lti import Rational
from dualdob.velocity import velocity_object

CASES = [(2e-3, 41.5, 0.35, 3.5e-4), (1.0, 2 * np.pi * 8, 0.05, 1e-3), (5.0, 300.0, 0.9, 2e-4),
         (0.3, 20.0, 1.5, 1e-4)]          # the last overdamped: two real poles form the "pair"


def _control_ga(Ka: float, wn: float, xi: float, Ta: float) -> control.TransferFunction:
    s = control.tf([1, 0], [1])
    return Ka * s * s / ((s * s / wn ** 2 + 2 * xi * s / wn + 1) * (Ta * s + 1))


@pytest.mark.parametrize("Ka,wn,xi,Ta", CASES)
def test_ga_rational_is_python_controls_product_of_factors(Ka, wn, xi, Ta):
    ref = _control_ga(Ka, wn, xi, Ta)
    w = np.geomspace(0.1, 1e4, 60)
    # expanded polynomial against the product of factors: measured 5e-16 relative; 1e-12 (~5000 eps)
    # leaves room for the expansion's round-off, far below a wrong coefficient
    np.testing.assert_allclose(ga_rational(Ka, wn, xi, Ta).freqresp(w), ref(1j * w), rtol=1e-12)


@pytest.mark.parametrize("Ka,wn,xi,Ta", CASES)
def test_factor_ga_recovers_the_parameters(Ka, wn, xi, Ta):
    num, den = (np.asarray(c, float).ravel() for c in control.tfdata(_control_ga(Ka, wn, xi, Ta)))
    got = factor_ga(Rational(num, den), strict=True)
    # measured at most 1.8e-15 relative (the poles 7.5e-16); 1e-10 is far above that round-off
    np.testing.assert_allclose(got.as_array(), [Ka, wn, xi, Ta], rtol=1e-10)
    # the poles scipy finds are those of the recovered factors
    _, p, _ = scipy.signal.tf2zpk(num, den)
    _, q, _ = scipy.signal.tf2zpk(*(got.rational().num, got.rational().den))
    np.testing.assert_allclose(np.sort_complex(p), np.sort_complex(q), rtol=1e-10)


def test_factor_ga_without_lag_and_general_orders():
    g = ga_rational(2.0, 30.0, 0.2, 0.0)
    # wn and xi come out of a quadratic's roots: measured 2.4e-16 relative; 1e-12 (~5000 eps) is far above
    assert factor_ga(g) == GaForm(2.0, pytest.approx(30.0, rel=1e-12), pytest.approx(0.2, rel=1e-12), 0.0)
    with pytest.raises(ValueError, match="not of the form"):
        factor_ga(g, strict=True)
    # a fourth pole: not strict, Ka stays the exact low-frequency gain of Ga / s^2 and the
    # fastest real pole (1e4 rad/s here) is the lag
    g4 = Rational(np.array([2.0, 0.0, 0.0]), np.polymul(ga_rational(1.0, 30.0, 0.2, 1e-3).den, [1e-4, 1.0]))
    assert factor_ga(g4).Ka == 2.0 and factor_ga(g4).Ta == pytest.approx(1e-4, rel=1e-10)


@pytest.mark.parametrize("num,den,match", [([1.0, 0.0], [1.0, 2.0, 3.0], "zero"),                 # one zero at 0
                                           ([1.0, 0.0, 0.0], [1.0, 2.0, 3.0, 0.0], "pole at s = 0"),
                                           ([1.0, 0.0, 0.0], [1.0, 1.0], "no resonant"),
                                           ([1.0, 0.0, 0.0], [1.0, -1.0, 100.0], "not stable"),
                                           # (s - 10)(s + 20)(s + 1e3): real poles of opposite signs
                                           ([1.0, 0.0, 0.0], np.polymul([1.0, -10.0], [1.0, 1020.0, 20e3]),
                                            "not a stable pair")])
def test_factor_ga_refuses_what_is_not_the_form(num, den, match):
    # refused by a test, never by a NaN (wn^2 = r1 r2 < 0 for real poles of opposite signs)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(ValueError, match=match):
            factor_ga(Rational(np.array(num), np.array(den)))


def test_velocity_object_is_python_controls_feedback_of_the_inner_loops():
    Ga, Ca, Cv = ga_rational(2e-3, 41.5, 0.35, 3.5e-4), Rational([40.0, 400.0], [0.01, 1.0]), Rational([30.0], [1.0])
    s = control.tf([1, 0], [1])
    ref = control.feedback(Cv.to_control() * control.feedback(Ga.to_control() * Ca.to_control(), 1) / s, 1)
    got = velocity_object(Ga, Ca, Cv)
    w = np.geomspace(0.1, 3e3, 60)
    # measured 3.4e-16 relative; 1e-9 leaves the pole-zero cancellation's round-off room
    np.testing.assert_allclose(got.freqresp(w), ref(1j * w), rtol=1e-9)
    # the double zero of Ga at the origin cancels exactly: no pole at s = 0 is left
    assert got.den[-1] != 0 and got.num.size <= got.den.size
