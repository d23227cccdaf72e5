"""The paper's parametric forms of ``Ga~`` and ``Gp~``: responses and exact Jacobians.

``Ga~(s) = Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))``  (acceleration object, u [V] -> a [rad/s^2])

``Gp~(s) = K e^{-s tau} / (s (a2 s^2 + a1 s + 1))`` with ``a1 = T1 + T2``, ``a2 = T1 T2``
(velocity-loop object, v [rad/s] -> angle [rad]).

Derivatives, with ``Q = s^2/wn^2 + 2 xi s/wn + 1`` and ``P = Ta s + 1``::

    dGa/dKa = Ga / Ka
    dGa/dwn = -(Ga / Q) dQ/dwn,   dQ/dwn = -2 s^2/wn^3 - 2 xi s/wn^2
    dGa/dxi = -(Ga / Q) 2 s / wn
    dGa/dTa = -Ga s / P
    d(G e^{-s tau})/dtau = -s G e^{-s tau}

``Gp~`` is fitted in ``(a1, a2)`` rather than ``(T1, T2)``: the map ``(T1, T2) -> (T1 + T2,
T1 T2)`` has Jacobian determinant ``T1 - T2``, so equal time constants (the reference velocity
loop is close to a double pole) would make a ``(T1, T2)`` fit singular.
"""

from __future__ import annotations

import numpy as np

from dualdob.lti import Rational

__all__ = ["GA_FORM", "GP_FORM", "GA_PARAMS", "GA_UNITS", "ga_response", "ga_jacobian", "ga_rational",
           "gp_response", "gp_jacobian", "gp_rational", "ga_from_rational", "zoh_response", "ga_response_zoh"]

GA_FORM = "Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))"
GP_FORM = "K exp(-s delay) / (s (T1 s + 1)(T2 s + 1))"
GA_PARAMS = ("Ka", "wn", "xi", "Ta")
GA_UNITS = {"Ka": "rad/s^2/V", "wn": "rad/s", "xi": "1", "Ta": "s"}


def ga_response(p: np.ndarray, w: np.ndarray, delay_s: float = 0.0) -> np.ndarray:
    """``Ga~(j w)`` for ``p = (Ka, wn, xi, Ta)`` at ``w`` [rad/s], times ``e^{-j w delay_s}``."""
    Ka, wn, xi, Ta = p
    s = 1j * np.asarray(w, float)
    G = Ka * s**2 / ((s**2 / wn**2 + 2 * xi * s / wn + 1) * (Ta * s + 1))
    return G * np.exp(-s * delay_s) if delay_s else G


def ga_jacobian(p: np.ndarray, w: np.ndarray, delay_s: float = 0.0) -> np.ndarray:
    """``d Ga~ / d p`` at ``w`` [rad/s]: complex array of shape ``(len(w), 4)``."""
    Ka, wn, xi, Ta = p
    s = 1j * np.asarray(w, float)
    Q = s**2 / wn**2 + 2 * xi * s / wn + 1
    P = Ta * s + 1
    G = ga_response(p, w, delay_s)
    dQ_dwn = -2 * s**2 / wn**3 - 2 * xi * s / wn**2
    return np.column_stack([G / Ka, -G / Q * dQ_dwn, -G / Q * 2 * s / wn, -G * s / P])


def ga_rational(p: np.ndarray) -> Rational:
    """The ``Rational`` of ``Ga~`` (descending powers of s)."""
    Ka, wn, xi, Ta = (float(v) for v in p)
    return Rational(np.array([Ka, 0.0, 0.0]), np.polymul([1 / wn**2, 2 * xi / wn, 1.0], [Ta, 1.0]))


def ga_from_rational(g: Rational) -> np.ndarray:
    """``(Ka, wn, xi, Ta)`` of a ``Rational`` ``b s^2 / (cubic)`` (exact factorisation).

    The real pole farthest from the origin (or the only real pole) becomes ``-1/Ta``; the
    remaining pair gives ``wn``, ``xi``. Raises ``ValueError`` when it is not of the form.
    """
    num = np.trim_zeros(np.asarray(g.num, float), "b")
    den = np.asarray(g.den, float)
    if den.size != 4 or den[-1] == 0 or np.count_nonzero(g.num) != 1 or len(g.num) - len(num) != 2:
        raise ValueError("not of the form b s^2 / (a3 s^3 + a2 s^2 + a1 s + a0)")
    Ka = num[0] / den[-1]
    return _cubic_to_params(Ka, den / den[-1])


def _cubic_to_params(Ka: float, den: np.ndarray) -> np.ndarray:
    """Split ``a3 s^3 + a2 s^2 + a1 s + 1`` into ``(s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1)``."""
    r = np.roots(den)
    real = r[np.abs(r.imag) <= 1e-9 * np.maximum(1.0, np.abs(r))].real
    if real.size == 0:
        raise ValueError("cubic denominator without a real root")
    pr = real[np.argmax(np.abs(real))]
    Ta = -1.0 / pr
    quad = np.polydiv(den, [Ta, 1.0])[0]           # c2 s^2 + c1 s + 1
    c2, c1 = quad[0], quad[1]
    if c2 <= 0:
        raise ValueError("quadratic factor without a positive s^2 coefficient")
    wn = 1.0 / np.sqrt(c2)
    xi = c1 * wn / 2.0
    return np.array([Ka, wn, xi, Ta])


def gp_response(K: float, a1: float, a2: float, w: np.ndarray, delay_s: float = 0.0) -> np.ndarray:
    """``Gp~(j w) = K e^{-j w delay} / (j w (a2 (j w)^2 + a1 j w + 1))``."""
    s = 1j * np.asarray(w, float)
    return K * np.exp(-s * delay_s) / (s * (a2 * s**2 + a1 * s + 1))


def gp_jacobian(K: float, a1: float, a2: float, w: np.ndarray, delay_s: float = 0.0) -> np.ndarray:
    """Columns ``d/dK, d/da1, d/da2, d/ddelay`` of ``Gp~(j w)``, shape ``(len(w), 4)``."""
    s = 1j * np.asarray(w, float)
    G = gp_response(K, a1, a2, w, delay_s)
    D = a2 * s**2 + a1 * s + 1
    return np.column_stack([G / K if K != 0 else G * 0, -G * s / D, -G * s**2 / D, -s * G])


def gp_rational(K: float, a1: float, a2: float) -> Rational:
    """``K / (s (a2 s^2 + a1 s + 1))`` (the dead time is kept apart, in ``delay_s``)."""
    return Rational(np.array([float(K)]), np.array([a2, a1, 1.0, 0.0]))


def zoh_response(num: np.ndarray, den: np.ndarray, w: np.ndarray, fs_hz: float) -> np.ndarray:
    """Response at ``w`` [rad/s] of the zero-order-hold sampling of the continuous ``num/den``.

    Step invariance with simple poles ``p_i`` and residues ``r_i`` of the strictly proper part
    and direct term ``D``:

        G_d(z) = D + sum_i (r_i / p_i) (e^{p_i T} - 1) / (z - e^{p_i T}),   z = e^{j w T}

    (``(e^{p T} - 1)/p -> T`` for a pole at the origin). This is what a sampled sensor sees
    when the input is held by a DAC: the continuous response plus its aliases, about
    ``G(j w) e^{-j w T/2}`` only when ``G`` rolls off fast above ``fs/2``.
    """
    num = np.atleast_1d(np.asarray(num, float))
    den = np.atleast_1d(np.asarray(den, float))
    T = 1.0 / fs_hz
    if num.size >= den.size:
        q, rem = np.polydiv(num, den)
        D = float(q[-1]) if q.size else 0.0
    else:
        D, rem = 0.0, num
    p = np.roots(den)
    dden = np.polyder(den)
    r = np.polyval(rem, p) / np.polyval(dden, p)
    e = np.exp(p * T)
    small = np.abs(p) * T < 1e-9
    ratio = np.where(small, T, (e - 1) / np.where(small, 1.0, p))
    z = np.exp(1j * np.asarray(w, float) * T)
    sep = np.abs(p[:, None] - p[None, :]) + np.diag(np.full(p.size, np.inf)) if p.size > 1 else np.array([[np.inf]])
    out = D + np.sum((r * ratio)[None, :] / (z[:, None] - e[None, :]), axis=1)
    if np.all(np.isfinite(out)) and np.min(sep) > 1e-6 * max(float(np.max(np.abs(p), initial=0.0)), 1.0):
        return out
    # repeated or nearly repeated poles (a fit passing through xi = 1): the residues are not
    # defined there, the state space is
    from dualdob.discretize import zoh_state_space

    ss = zoh_state_space(Rational(num, den), fs_hz)
    n = ss.Ad.shape[0]
    resp = np.array([(ss.C @ np.linalg.solve(zk * np.eye(n) - ss.Ad, ss.Bd))[0, 0] for zk in z])
    return resp + (float(ss.D[0, 0]) if ss.D.size else 0.0)


def ga_response_zoh(p: np.ndarray, w: np.ndarray, fs_hz: float) -> np.ndarray:
    """``Ga~`` seen through a zero-order hold and sampling at ``fs_hz`` (:func:`zoh_response`)."""
    g = ga_rational(p)
    return zoh_response(g.num, g.den, w, fs_hz)
