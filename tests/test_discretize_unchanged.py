"""The exported filters (what ``dualdob export`` writes) of the paper design and of the default
tuned design are those the polynomial discretisation gave before it moved onto the state space
(tests/data/exported_sections_reference.json, written by bench/snapshot_results.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dualdob.discretize import discretize_design, discretize_zoh, zoh_zpk
from dualdob.lti import Rational
from dualdob.platform import Design

from .zoh_oracle import zoh_partial_fractions

BEFORE = json.loads((Path(__file__).parent / "data" / "exported_sections_reference.json").read_text())


@pytest.mark.parametrize("which", ["paper", "default tuned"])
def test_exported_sections_unchanged(platform, which):
    if which == "paper":
        d = platform.design("paper")
    else:
        c = BEFORE["design/default tuned"]
        d = Design("tuned", *(Rational(np.array(c[k]["num"]), np.array(c[k]["den"])) for k in ("Cfa", "Cfp")))
    dd = discretize_design(platform, d)
    for name, want in BEFORE[f"sos/{which}"].items():
        got = np.asarray(getattr(dd, name).sos)
        want = np.asarray(want)
        assert got.shape == want.shape, name
        # the snapshot keeps repr digits; the two discretisations differ by round-off: measured 3e-11
        # relative at most (a small coefficient), 1.3e-14 absolute; 1e-9 / 1e-12 of the peak are > 30x
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.max(np.abs(want)), err_msg=name)


@pytest.mark.parametrize("fs", [100.0, 200.0, 5000.0])
def test_zoh_against_partial_fractions_and_cont2discrete(platform, fs):
    import scipy.signal

    f = np.geomspace(0.1, 0.45 * fs, 50)
    for g in (platform.Gp_model, platform.Ga, Rational(np.array([3.0, 1.0]), np.array([1.0, 4.0, 40.0, 0.0]))):
        h = discretize_zoh(g, fs).response(f)
        z, p, k = zoh_zpk(g, fs)
        # Error bounds (first-order root perturbation), not measured values. The response is
        # k prod(x - z_i) / prod(x - p_i) at x = exp(j w T); a root r computed with an absolute error
        # d |r| changes it by a relative d |r| / |x - r|. At a fast rate the roots cluster near
        # z = 1 (the integrator, a zero at 0.99993 and a pair at 0.9992 for 5 kHz), and a root of a
        # cluster of m moves by up to ~eps^(1/m) under a rounding of its polynomial's coefficients.
        # Ours: the poles are eigenvalues, the zeros come from ss2zpk's numerator polynomial, whose
        # clusters hold two roots (d = sqrt(eps)). cont2discrete expands both polynomials, where a
        # cluster holds up to three (d = eps^(1/3)). Largest share of the bound measured over the
        # three plants and three rates: 0.24 ours, 0.006 cont2discrete.
        x = np.exp(2j * np.pi * f / fs)
        closeness = sum(np.abs(r) / np.abs(x - r) for r in np.r_[z, p])
        eps = np.finfo(float).eps
        pf = zoh_partial_fractions(g.num, g.den, 2 * np.pi * f, fs)
        err = np.abs(h - pf) / np.abs(pf)
        assert np.all(err <= np.sqrt(eps) * closeness + 1e-12), np.max(err / (np.sqrt(eps) * closeness))
        num, den, _ = scipy.signal.cont2discrete((g.num, g.den), 1 / fs, method="zoh")
        _, hc = scipy.signal.freqz(np.squeeze(num), den, worN=f, fs=fs)
        err = np.abs(h - hc) / np.abs(hc)
        assert np.all(err <= eps ** (1 / 3) * closeness + 1e-12), np.max(err / (eps ** (1 / 3) * closeness))
        # pole moduli exp(Re p T) <= 1: measured 4.4e-16 absolute, so atol 1e-15 (a few eps) holds the
        # round-off; the largest relative error, 1.5e-5, is at a modulus near 0 (a fast pole sampled
        # at a slow rate), inside that atol
        np.testing.assert_allclose(np.sort(np.abs(p)), np.sort(np.abs(np.exp(g.poles() / fs))), rtol=1e-12, atol=1e-15)
