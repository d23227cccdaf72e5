"""Test oracle of the zero-order-hold frequency response: step invariance by partial fractions.

With simple poles ``p_i``, residues ``r_i`` of the strictly proper part and direct term ``D``::

    G_d(z) = D + sum_i (r_i / p_i) (e^{p_i T} - 1) / (z - e^{p_i T}),   z = e^{j w T}

(``(e^{p T} - 1)/p -> T`` for a pole at the origin). Independent of
:func:`dualdob.discretize.zoh_frequency_response` (no state space, no matrix exponential);
it is not defined at repeated poles, where the tests approach them from both sides instead.
"""

from __future__ import annotations

import numpy as np

__all__ = ["zoh_partial_fractions"]


def zoh_partial_fractions(num: np.ndarray, den: np.ndarray, w: np.ndarray, fs: float) -> np.ndarray:
    """ZOH response of ``num/den`` at ``w`` [rad/s], sampling at ``fs`` [Hz] (module docstring)."""
    num, den = np.atleast_1d(np.asarray(num, float)), np.atleast_1d(np.asarray(den, float))
    T = 1.0 / fs
    q, rem = np.polydiv(num, den) if len(num) >= len(den) else (np.zeros(1), num)
    D = float(q[-1]) if len(num) >= len(den) else 0.0
    p = np.roots(den)
    r = np.polyval(rem, p) / np.polyval(np.polyder(den), p)
    e = np.exp(p * T)
    small = np.abs(p) * T < 1e-9
    ratio = np.where(small, T, (e - 1) / np.where(small, 1.0, p))
    z = np.exp(1j * np.asarray(w, float) * T)
    return D + np.sum((r * ratio)[None, :] / (z[:, None] - e[None, :]), axis=1)
