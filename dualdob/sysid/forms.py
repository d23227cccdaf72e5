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

Data sampled through a zero-order hold (a DAC drives the plant, a sampler reads it) see the
sampled response of ``Ga~`` (:func:`ga_response_zoh`, the state-space ZOH of
:func:`dualdob.discretize.zoh_frequency_response`). Hold-and-sample is linear in the transfer
function, so its Jacobian (:func:`ga_jacobian_zoh`) is the sampled response of the rational
derivatives above: ``-(Ka s^2 / (Q^2 P)) dQ/dwn``, ``-(Ka s^2 / (Q^2 P)) 2 s/wn``, ``-Ka s^3 /
(Q P^2)`` and ``s^2 / (Q P)``.

``Gp~`` is fitted in ``(a1, a2)`` rather than ``(T1, T2)``: the map ``(T1, T2) -> (T1 + T2,
T1 T2)`` has Jacobian determinant ``T1 - T2``, so equal time constants (the reference velocity
loop is close to a double pole) would make a ``(T1, T2)`` fit singular.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from dualdob import gaform
from dualdob.discretize import zoh_frequency_response
from dualdob.lti import Rational

__all__ = ["GA_FORM", "GP_FORM", "GA_PARAMS", "GA_UNITS", "ga_response", "ga_jacobian", "ga_rational",
           "gp_response", "gp_jacobian", "gp_rational", "ga_from_rational", "ga_response_zoh", "ga_jacobian_zoh",
           "TA_JACOBIAN_FLOOR_S"]

GA_FORM = gaform.GA_FORM
GP_FORM = "K exp(-s delay) / (s (T1 s + 1)(T2 s + 1))"
GA_PARAMS = ("Ka", "wn", "xi", "Ta")
GA_UNITS = gaform.GA_UNITS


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
    """The ``Rational`` of ``Ga~`` for ``p = (Ka, wn, xi, Ta)`` (:func:`dualdob.gaform.ga_rational`)."""
    return gaform.ga_rational(*(float(v) for v in p))


def ga_from_rational(g: Rational) -> np.ndarray:
    """``(Ka, wn, xi, Ta)`` of a ``Rational`` ``b s^2 / (cubic)`` (:func:`dualdob.gaform.factor_ga`, strict).

    Raises ``ValueError`` when it is not of the form.
    """
    return gaform.factor_ga(g, strict=True).as_array()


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


def ga_response_zoh(p: np.ndarray, w: np.ndarray, fs_hz: float) -> np.ndarray:
    """``Ga~`` seen through a zero-order hold and sampling at ``fs_hz`` [Hz], at ``w`` [rad/s]
    (:func:`dualdob.discretize.zoh_frequency_response` of :func:`ga_rational`)."""
    return zoh_frequency_response(ga_rational(p), w, fs_hz)


#: Smallest ``Ta`` [s] at which the ``Ta`` column of :func:`ga_jacobian_zoh` is evaluated.
TA_JACOBIAN_FLOOR_S = 1e-9


def ga_jacobian_zoh(p: np.ndarray, w: np.ndarray, fs_hz: float, free: Sequence[int] = (0, 1, 2, 3),
                    response: np.ndarray | None = None) -> np.ndarray:
    """``d/dp`` of :func:`ga_response_zoh` at ``w`` [rad/s]: complex array ``(len(w), len(free))``.

    The hold-and-sample map is linear in the continuous transfer function, so the derivative
    of the sampled response is the sampled response of the derivative: column ``i`` is
    :func:`~dualdob.discretize.zoh_frequency_response` of the rational ``dGa~/dp_i`` of the
    module docstring (denominators ``Q^2 P`` and ``Q P^2``: repeated poles, which the state
    space takes as they come). ``free`` selects the columns (indices into ``(Ka, wn, xi, Ta)``).
    ``response``, :func:`ga_response_zoh` at the same ``p``, ``w`` and ``fs_hz`` when the caller
    has it, gives the ``Ka`` column as ``response / Ka`` (for ``Ka != 0``) without a realisation.

    The ``Ta`` column is evaluated at ``max(Ta, TA_JACOBIAN_FLOOR_S)`` (1e-9 s). At ``Ta = 0``
    ``dGa/dTa`` is improper and the sampled response is not differentiable (a fast pole
    delays the direct term ``Ka wn^2`` by one sample, ``Ta = 0`` passes it at once). Below
    the floor the double pole at ``-1/Ta`` costs the column its digits (for the reference
    ``wn``: 1e-6 relative at 1e-9 s, 1e-5 at 1e-10 s, 3 % at 1e-15 s), while the exact slope
    there differs from its value at the floor by a relative ``O(TA_JACOBIAN_FLOOR_S wn)``
    (``e^{-T/Ta}`` is 0 and the sampled response is analytic in ``Ta``). A fit reaches such
    ``Ta`` only on its way to the bound ``Ta = 0``.
    """
    Ka, wn, xi, Ta = (float(v) for v in p)
    Q = np.array([1 / wn**2, 2 * xi / wn, 1.0])
    P = np.array([Ta, 1.0])
    Pf = np.array([max(Ta, TA_JACOBIAN_FLOOR_S), 1.0])
    QQP = np.polymul(np.polymul(Q, Q), P)
    dG = (                                                                      # (num, den) of dGa~/dp_i
        (np.array([1.0, 0.0, 0.0]), np.polymul(Q, P)),                          # s^2 / (Q P)
        (Ka * np.array([2 / wn**3, 2 * xi / wn**2, 0.0, 0.0, 0.0]), QQP),       # -Ka s^2 dQ/dwn / (Q^2 P)
        (-Ka * np.array([2 / wn, 0.0, 0.0, 0.0]), QQP),                         # -Ka s^2 (2 s/wn) / (Q^2 P)
        (-Ka * np.array([1.0, 0.0, 0.0, 0.0]), np.polymul(Q, np.polymul(Pf, Pf))),  # -Ka s^3 / (Q P^2)
    )
    def column(i: int) -> np.ndarray:
        if i == 0 and response is not None and Ka != 0:
            return np.asarray(response) / Ka
        return zoh_frequency_response(Rational(*dG[i]), w, fs_hz)

    return np.column_stack([column(int(i)) for i in free])
