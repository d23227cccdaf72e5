r"""The true mirror behind a zero-order hold, discretised exactly at the fast rate.

A plant dead time ``tau`` (the fitted delay of an identified ``Ga~``, ``Platform.Ga_delay_s``)
is exact too. Write ``tau = m T + r`` with ``T = 1/fs``, ``m`` whole and ``0 <= r < T``. Over
the step ``[t_k, t_k + T)`` the plant then sees the command ``u_{k-m-1}`` until ``t_k + r`` and
``u_{k-m}`` after, so

    x_{k+1} = Ad x_k + G0 u_{k-m} + G1 u_{k-m-1},
    G0 = int_0^{T-r} e^{A s} ds B,      G1 = e^{A (T-r)} int_0^r e^{A s} ds B

(``G0 + G1 = Bd``; both integrals from the exponential of ``[[A, B], [0, 0]] t``). The past
commands ``q_j = u_{k-1-j}``, ``j = 0..m``, are extra plant states (a shift register), so the
kernel and the monodromy test run the delayed plant unchanged. The command in force just before
``t_k`` is ``q_m``: the accelerometer's feedthrough ``C A B`` reads it through ``cvec``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from dualdob.discretize import zoh_state_space
from dualdob.lti import Rational

__all__ = ["SampledPlant", "sampled_plant", "hold_integrals"]


@dataclass(frozen=True)
class SampledPlant:
    """ZOH equivalent of ``th_p = (Ga / s^2) e^{-s tau} u`` with angle, rate and acceleration outputs.

    Attributes
    ----------
    A, B : ndarray
        Continuous realisation (balanced) of ``Ga / s^2`` (without the dead time).
    Ad, Bd : ndarray, shapes (n, n), (n,)
        ``x_{k+1} = Ad x_k + Bd u_k`` for ``u`` held over one fast period (exact); with a dead
        time ``x`` holds the register of past commands after the mirror's states (module
        docstring) and ``n`` counts them.
    cvec : ndarray, shape (3, n)
        Rows ``C``, ``C A``, ``C A^2``: ``th_p``, ``w_p`` and ``a_p`` (without feedthrough; with a
        dead time the feedthrough of the command in force, on its register slot).
    cab : float
        ``C A B``: feedthrough of the held command ``u_{k-1}`` to the acceleration, which the
        kernel adds (0 when ``Ga`` is strictly proper, and with a dead time, where ``cvec``
        carries it).
    fs_hz : float
    delay_s : float
        Plant dead time ``tau`` [s].
    """

    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    cvec: np.ndarray
    cab: float
    fs_hz: float
    delay_s: float = 0.0


def hold_integrals(A: np.ndarray, B: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(e^{A t}, int_0^t e^{A s} ds B)`` for ``t_s`` >= 0 [s] (one matrix exponential).

    Examples
    --------
    >>> Phi, Gam = hold_integrals(np.array([[0.0]]), np.array([[1.0]]), 0.25)   # 1/s
    >>> float(Phi[0, 0]), float(Gam[0, 0])
    (1.0, 0.25)
    """
    n = A.shape[0]
    M = np.zeros((n + B.shape[1], n + B.shape[1]))
    M[:n, :n] = A * t_s
    M[:n, n:] = B * t_s
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


def sampled_plant(Ga: Rational, fs_hz: float, delay_s: float = 0.0) -> SampledPlant:
    """Exact ZOH discretisation of ``(Ga / s^2) e^{-s delay_s}`` at ``fs_hz`` [Hz]
    (:func:`dualdob.discretize.zoh_state_space`; the dead time as in the module docstring).

    ``Ga / s^2`` is formed with the zeros of ``Ga`` at the origin cancelled (a
    spring-restrained mirror has them), so the realisation is minimal.

    Examples
    --------
    >>> g = Rational(np.array([1.0, 0.0, 0.0]), np.array([1e-3, 1.0]))     # Ga = s^2/(1e-3 s + 1)
    >>> p = sampled_plant(g, 1000.0, delay_s=2.5e-3)
    >>> p.Ad.shape, p.cab                    # one mirror state, three past commands
    ((4, 4), 0.0)
    """
    g_th = Ga * Rational(np.array([1.0]), np.array([1.0, 0.0, 0.0]))
    if g_th.relative_degree < 2:
        raise ValueError("Ga / s^2 must have relative degree >= 2 (Ga proper)")
    if not (math.isfinite(delay_s) and delay_s >= 0.0):
        raise ValueError(f"plant dead time must be a non-negative number of seconds, got {delay_s!r}")
    z = zoh_state_space(g_th, fs_hz)
    A, B, C = z.A, z.B, z.C
    cvec = np.vstack([C, C @ A, C @ A @ A])
    cab = float((C @ A @ B)[0, 0])
    if delay_s == 0.0:
        return SampledPlant(A=A, B=B[:, 0], Ad=z.Ad, Bd=z.Bd[:, 0].copy(), cvec=np.ascontiguousarray(cvec),
                            cab=cab, fs_hz=fs_hz)
    T = 1.0 / fs_hz
    # a delay within rounding of a whole number of samples is that number (r = 0, G1 = 0)
    k = delay_s / T
    m, r = (int(round(k)), 0.0) if abs(k - round(k)) < 1e-9 else (int(math.floor(k)), delay_s - math.floor(k) * T)
    Phi1, G0 = hold_integrals(A, B, T - r)
    G1 = Phi1 @ hold_integrals(A, B, r)[1]
    n = A.shape[0]
    N = n + m + 1
    Ad = np.zeros((N, N))
    Bd = np.zeros(N)
    Ad[:n, :n] = z.Ad
    if m == 0:
        Bd[:n] = G0[:, 0]
    else:
        Ad[:n, n + m - 1] = G0[:, 0]
    Ad[:n, n + m] = G1[:, 0]
    Bd[n] = 1.0                                   # q_0' = u_k
    for j in range(1, m + 1):
        Ad[n + j, n + j - 1] = 1.0                # q_j' = q_{j-1}
    cv = np.zeros((3, N))
    cv[:, :n] = cvec
    cv[2, n + m] = cab
    return SampledPlant(A=A, B=B[:, 0], Ad=Ad, Bd=Bd, cvec=np.ascontiguousarray(cv), cab=0.0, fs_hz=fs_hz,
                        delay_s=float(delay_s))
