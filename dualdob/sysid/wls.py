"""Weighted nonlinear least squares on a complex frequency response, with covariance.

Noise model: each measured line ``H_k = G(j w_k; p) + e_k`` with ``e_k`` circular complex
Gaussian, ``E|e_k|^2 = v_k`` (the per-line variance of the FRF estimate), independent across
lines. Real and imaginary parts of ``e_k`` are then independent with variance ``v_k / 2`` each,
so the stacked residual

    r(p) = [Re(G_k(p) - H_k), Im(G_k(p) - H_k)] / sqrt(v_k / 2)

has unit-variance entries, the negative log-likelihood is ``|r|^2 / 2`` + const, and the
weighted least-squares estimate is the maximum-likelihood estimate. The Fisher information
is ``F = J^T J`` with ``J = dr/dp`` (the covariance of ``e`` does not depend on ``p``), so the
Cramér–Rao bound is ``F^{-1}`` at the true ``p`` and the asymptotic covariance of the estimate
is ``F^{-1}`` at the estimate. ``chi2 = |r|^2`` follows ``chi^2(2 K - n_p)`` when the model and
the variances are right; when it is too large (p < 0.001) the covariance is scaled by
``chi2 / dof`` (model error or under-estimated variances), and it is always scaled so when the
variances are unknown (then ``v_k`` is only a relative weight).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.optimize
import scipy.stats

__all__ = ["WLSResult", "weighted_fit", "fisher_covariance", "stacked"]


@dataclass(frozen=True)
class WLSResult:
    """Result of :func:`weighted_fit`.

    Attributes
    ----------
    p : ndarray
        Estimate.
    cov : ndarray
        Covariance of ``p`` (scaled as described in the module docstring).
    chi2 : float
        ``|r|^2`` at the estimate.
    dof : int
        ``2 K - n_p``.
    scaled : bool
        Whether ``cov`` was scaled by ``chi2/dof``.
    nfev : int
    cond : float
        Condition number of the weighted Jacobian (columns scaled to unit norm).
    """

    p: np.ndarray
    cov: np.ndarray
    chi2: float
    dof: int
    scaled: bool
    nfev: int
    cond: float


def stacked(z: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """``[Re z, Im z] / sd`` along the first axis (``sd`` per line, broadcast over columns)."""
    sd = sd if z.ndim == 1 else sd[:, None]
    return np.concatenate([z.real / sd, z.imag / sd], axis=0)


def fisher_covariance(J: np.ndarray) -> tuple[np.ndarray, float]:
    """``(J^T J)^{-1}`` via the SVD of the column-scaled ``J``; returns ``(cov, cond)``."""
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0] = 1.0
    Js = J / norms
    U, S, Vt = np.linalg.svd(Js, full_matrices=False)
    cond = float(S[0] / S[-1]) if S[-1] > 0 else np.inf
    Sinv = np.where(S > S[0] * 1e-13, 1.0 / np.where(S > 0, S, 1.0) ** 2, 0.0)
    covs = (Vt.T * Sinv) @ Vt
    return covs / np.outer(norms, norms), cond


def weighted_fit(model: Callable[[np.ndarray], np.ndarray], jac: Callable[[np.ndarray], np.ndarray],
                 H: np.ndarray, variance: np.ndarray, p0: np.ndarray, *, lower: np.ndarray, upper: np.ndarray,
                 variance_known: bool = True, max_nfev: int = 200) -> WLSResult:
    """Minimise the stacked weighted residual (module docstring) with ``least_squares``.

    Parameters
    ----------
    model : callable
        ``p -> G(j w_k; p)`` (complex, per line).
    jac : callable
        ``p -> dG/dp`` (complex, shape ``(K, n_p)``).
    H, variance : ndarray
        Measured lines and their complex variances ``E|e|^2``.
    p0, lower, upper : ndarray
        Start and bounds.
    variance_known : bool
        If False, ``variance`` is a relative weight and the covariance is scaled by ``chi2/dof``.
    """
    sd = np.sqrt(variance / 2.0)
    p0 = np.minimum(np.maximum(np.asarray(p0, float), lower), upper)

    def fun(p: np.ndarray) -> np.ndarray:
        return stacked(model(p) - H, sd)

    def jfun(p: np.ndarray) -> np.ndarray:
        return stacked(jac(p), sd)

    scale = np.where(np.abs(p0) > 0, np.abs(p0), 1.0)
    res = scipy.optimize.least_squares(fun, p0, jac=jfun, bounds=(lower, upper), x_scale=scale, method="trf",
                                       xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=max_nfev)
    p = res.x
    r = fun(p)
    chi2 = float(r @ r)
    dof = max(1, r.size - p.size)
    cov, cond = fisher_covariance(jfun(p))
    scaled = False
    if not variance_known:
        cov = cov * chi2 / dof
        scaled = True
    elif scipy.stats.chi2.sf(chi2, dof) < 1e-3:
        cov = cov * chi2 / dof
        scaled = True
    return WLSResult(p=p, cov=cov, chi2=chi2, dof=dof, scaled=scaled, nfev=int(res.nfev), cond=cond)
