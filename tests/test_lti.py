"""The balanced realisation of :mod:`dualdob.lti` against the transfer function it realises."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from dualdob.lti import Rational, balanced_ss
from dualdob.platform import load_platform


def _resp(A, B, C, D, s):
    n = A.shape[0]
    return np.array([(C @ np.linalg.solve(sk * np.eye(n) - A, B))[0, 0] + D[0, 0] for sk in s])


@pytest.mark.parametrize("which", ["Ga_model", "Gp_model", "Cv", "notch"])
def test_balanced_realisation_is_balanced_and_exact(which):
    """Same response as the rational function (1e-10), and actually rescaled: the system
    matrix's column and row norms are closer than in scipy's companion form (which the
    realisation fell back to, silently, while the balancing read scipy's result the wrong way
    round)."""
    p = load_platform()
    w0 = 2 * np.pi * 40.0
    g = (Rational(np.array([1.0, 0.0, w0 * w0]), np.polymul([1.0, 0.6 * w0, w0 * w0], [1 / 5000.0, 1.0]))
         if which == "notch" else getattr(p, which))
    A, B, C, D = balanced_ss(g)
    s = 1j * 2 * np.pi * np.geomspace(0.1, 2000.0, 50)
    # measured at most 7.9e-13 relative over the four blocks (a resolvent per frequency); 1e-10 is 100x
    assert np.allclose(_resp(A, B, C, D, s), g(s), rtol=1e-10, atol=0)

    def spread(A, B, C):
        M = np.block([[A, B], [C, np.zeros((1, 1))]])
        r, c = np.linalg.norm(M, axis=1), np.linalg.norm(M, axis=0)
        ok = (r > 0) & (c > 0)
        return float(np.max(r[ok] / c[ok]) / np.min(r[ok] / c[ok]))

    A0, B0, C0, _ = scipy.signal.tf2ss(g.num, g.den)
    assert spread(A, B, C) < spread(A0, B0, C0)
