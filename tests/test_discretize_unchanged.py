"""The exported filters (what ``dualdob export`` writes) of the paper design and of the default
tuned design are those of main before the discretisation moved onto the state space
(tests/data/results_before_i14.json, written by bench/snapshot_results.py on main)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dualdob.discretize import discretize_design, discretize_zoh, zoh_zpk
from dualdob.lti import Rational
from dualdob.platform import Design

from .zoh_oracle import zoh_partial_fractions

BEFORE = json.loads((Path(__file__).parent / "data" / "results_before_i14.json").read_text())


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
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.max(np.abs(want)), err_msg=name)


@pytest.mark.parametrize("fs", [100.0, 200.0, 5000.0])
def test_zoh_against_partial_fractions_and_cont2discrete(platform, fs):
    import scipy.signal

    f = np.geomspace(0.1, 0.45 * fs, 50)
    for g in (platform.Gp_model, platform.Ga, Rational(np.array([3.0, 1.0]), np.array([1.0, 4.0, 40.0, 0.0]))):
        h = discretize_zoh(g, fs).response(f)
        # the zeros come from ss2zpk's numerator polynomial: near z = 1 at a fast rate (a zero at
        # 0.99993 for 5 kHz) they keep 5 digits of the distance to the unit circle (the balanced
        # realisation's: 2.1e-5 at 0.1 Hz against the partial fractions, 1.3e-5 against cont2discrete)
        pf = zoh_partial_fractions(g.num, g.den, 2 * np.pi * f, fs)
        np.testing.assert_allclose(h, pf, rtol=1e-7 if fs < 1e3 else 3e-5)
        # scipy's cont2discrete on the transfer function, evaluated on the expanded polynomial:
        # the same to 1e-5 only (its polynomial loses digits near z = 1 at a fast rate)
        num, den, _ = scipy.signal.cont2discrete((g.num, g.den), 1 / fs, method="zoh")
        _, hc = scipy.signal.freqz(np.squeeze(num), den, worN=f, fs=fs)
        np.testing.assert_allclose(h, hc, rtol=1e-7 if fs < 1e3 else 2e-5)
        z, p, k = zoh_zpk(g, fs)
        np.testing.assert_allclose(np.sort(np.abs(p)), np.sort(np.abs(np.exp(g.poles() / fs))), rtol=1e-12, atol=1e-15)
