"""The true mirror behind a zero-order hold, discretised exactly at the fast rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualdob.discretize import zoh_state_space
from dualdob.lti import Rational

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
    """Exact ZOH discretisation of ``Ga / s^2`` at ``fs_hz`` [Hz] (:func:`dualdob.discretize.zoh_state_space`).

    ``Ga / s^2`` is formed with the zeros of ``Ga`` at the origin cancelled (a
    spring-restrained mirror has them), so the realisation is minimal.
    """
    g_th = Ga * Rational(np.array([1.0]), np.array([1.0, 0.0, 0.0]))
    if g_th.relative_degree < 2:
        raise ValueError("Ga / s^2 must have relative degree >= 2 (Ga proper)")
    z = zoh_state_space(g_th, fs_hz)
    A, B, C = z.A, z.B, z.C
    cvec = np.vstack([C, C @ A, C @ A @ A])
    cab = float((C @ A @ B)[0, 0])
    return SampledPlant(A=A, B=B[:, 0], Ad=z.Ad, Bd=z.Bd[:, 0].copy(), cvec=np.ascontiguousarray(cvec),
                        cab=cab, fs_hz=fs_hz)
