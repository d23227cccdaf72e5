"""The true mirror behind a zero-order hold, discretised exactly at the fast rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from dualdob.lti import Rational, balanced_ss

__all__ = ["SampledPlant", "sampled_plant"]


@dataclass(frozen=True)
class SampledPlant:
    """ZOH equivalent of ``th_p = (Ga / s^2) u`` with angle, rate and acceleration outputs.

    Attributes
    ----------
    A, B : ndarray
        Continuous realisation (balanced) of ``Ga / s^2``.
    Ad, Bd : ndarray, shapes (n, n), (n,)
        ``x_{k+1} = Ad x_k + Bd u_k`` for ``u`` held over one fast period (exact).
    cvec : ndarray, shape (3, n)
        Rows ``C``, ``C A``, ``C A^2``: ``th_p``, ``w_p`` and ``a_p`` (without feedthrough).
    cab : float
        ``C A B``: feedthrough of the command to the acceleration (0 when ``Ga`` is
        strictly proper). The accelerometer, sampled at ``t_k^-``, sees ``u_{k-1}`` through it.
    fs_hz : float
    """

    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    cvec: np.ndarray
    cab: float
    fs_hz: float


def sampled_plant(Ga: Rational, fs_hz: float) -> SampledPlant:
    """Exact ZOH discretisation of ``Ga / s^2`` at ``fs_hz`` [Hz] (matrix exponential).

    ``Ga / s^2`` is formed with the zeros of ``Ga`` at the origin cancelled (a
    spring-restrained mirror has them), so the realisation is minimal.
    """
    g_th = Ga * Rational(np.array([1.0]), np.array([1.0, 0.0, 0.0]))
    if g_th.relative_degree < 2:
        raise ValueError("Ga / s^2 must have relative degree >= 2 (Ga proper)")
    A, B, C, _ = balanced_ss(g_th)
    n = A.shape[0]
    T = 1.0 / fs_hz
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * T
    M[:n, n] = B[:, 0] * T
    E = scipy.linalg.expm(M)
    cvec = np.vstack([C, C @ A, C @ A @ A])
    cab = float((C @ A @ B)[0, 0])
    return SampledPlant(A=A, B=B[:, 0], Ad=E[:n, :n], Bd=E[:n, n].copy(), cvec=np.ascontiguousarray(cvec),
                        cab=cab, fs_hz=fs_hz)
