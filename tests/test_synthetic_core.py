"""The core's synthetic-data pieces (dualdob.synthetic) against independent oracles."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from dualdob.gaform import ga_rational
from dualdob.lti import Rational
from dualdob.platform import load_platform
from dualdob.sim import sweep_experiments
from dualdob.synthetic import noisy_frf, paper_ga_model, plant_truth
from dualdob.sysid.synthetic import synthetic_sweep


def test_noise_free_frf_is_scipy_freqs() -> None:
    g = ga_rational(2e-3, 41.5, 0.35, 3.5e-4)
    f = np.geomspace(0.5, 400, 50)
    d = noisy_frf(g, f, relative_sd=0.0, seed=4)
    _, ref = scipy.signal.freqs(g.num, g.den, worN=2 * np.pi * f)
    # two evaluations of one polynomial ratio in double precision: rounding only
    np.testing.assert_allclose(d.H, ref, rtol=1e-12)
    assert np.all(d.variance == 0) and np.all(d.coherence == 1)


def test_noise_has_the_stated_variance() -> None:
    g = Rational(np.array([1.0]), np.array([1e-3, 1.0]))
    f = np.geomspace(1, 1000, 20000)
    sd = 0.03
    d = noisy_frf(g, f, relative_sd=sd, seed=11)
    G = g(2j * np.pi * f)
    ratio = np.abs(d.H - G) ** 2 / d.variance
    # |H - G|^2 / var is chi2(2)/2 per line (mean 1, sd 1): the mean of 20000 lines has sd 0.0071,
    # so 0.05 is 7 sd; the real and imaginary parts of the relative error are uncorrelated
    assert abs(ratio.mean() - 1) < 0.05
    e = (d.H / G - 1) / sd
    assert abs(np.corrcoef(e.real, e.imag)[0, 1]) < 0.05
    # same seed, same lines; another seed, others
    assert np.array_equal(noisy_frf(g, f, relative_sd=sd, seed=11).H, d.H)
    assert not np.array_equal(noisy_frf(g, f, relative_sd=sd, seed=12).H, d.H)


def test_paper_model_and_truth_give_back_the_parameters() -> None:
    p = {"Ka": 2.1e-3, "wn": 40.0, "xi": 0.3, "Ta": 4e-4}
    m = paper_ga_model(**p)
    assert {k: v.value for k, v in m.params.items()} == p
    gv = Rational(np.array([1.0]), np.array([0.01, 1.0]))
    t = plant_truth(m.tf, gv)
    for k, v in p.items():
        assert t[k] == pytest.approx(v, rel=1e-9), k      # a cubic's roots in double precision
    np.testing.assert_array_equal(t["Gv_den"], gv.den)
    # Ta <= 0: the form without the lag (a quadratic denominator)
    assert paper_ga_model(2e-3, 40.0, 0.3, 0.0).tf.den.size == 3


def test_truth_of_another_structure_has_only_coefficients() -> None:
    motor = Rational(np.array([5.0]), np.array([1e-3, 1.0, 0.0]))
    t = plant_truth(motor, motor)
    assert set(t) == {"Ga_num", "Ga_den", "Gv_num", "Gv_den"}


def test_the_two_sweep_generators_record_one_truth() -> None:
    P = load_platform()
    a = synthetic_sweep(P.Ga, P.Ca, P.Cv, ga_freqs_hz=[5.0, 10.0], gv_freqs_hz=[5.0, 10.0], seed=2).truth
    b = sweep_experiments(P, accel_steps=2, velocity_steps=2, seed=2, noise=False).truth
    for k in ("Ka", "wn", "xi", "Ta", "Ga_num", "Ga_den", "Gv_num", "Gv_den"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
