r"""The criterion by which ``--ga-form auto`` and ``--gp-form auto`` choose a structure.

Bayesian information criterion on the fitted lines: with Gaussian line errors of the stated
variance, ``-2 log L = chi2`` + const, so

    BIC = chi2 + n_params log(N)

over ``N`` real residuals (twice the number of lines). With relative weights only, the noise
level is estimated too and ``-2 log L = N log(chi2 / N)`` + const. With a validation set (the
``--validate`` data) the criterion is instead the validation residual ``chi2_val`` of each fitted
structure on the validation lines inside the fit band (its expected value, ``N_val`` for the
true structure, does not fall with the number of parameters, so it needs no penalty).

Search rule (stated in every choice): the structures are tried in order of their number of
parameters; the first that is accepted (:mod:`dualdob.sysid.acceptance`) and whose residual is
consistent with the stated noise (``P(chi2 > observed) >= 0.001``) is kept at once, since a
larger structure can only gain what the noise allows; otherwise the accepted structure of
smallest criterion, and when none is accepted the one of smallest criterion (which the
acceptance then refuses).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.stats

__all__ = ["bic", "consistent_with_noise", "validation_chi2", "ADEQUATE_P"]

ADEQUATE_P = 1e-3


def bic(chi2: float, n_params: int, n_real: int, variance_known: bool) -> float:
    """BIC of a fit (module docstring).

    Examples
    --------
    >>> round(bic(100.0, 4, 200, True), 3)
    121.193
    """
    if variance_known:
        return float(chi2 + n_params * math.log(n_real))
    return float(n_real * math.log(max(chi2, 1e-300) / n_real) + n_params * math.log(n_real))


def consistent_with_noise(chi2: float, dof: int, variance_known: bool) -> bool:
    """Whether ``chi2`` on ``dof`` degrees of freedom is within the noise (``P >= ADEQUATE_P``)."""
    return bool(variance_known and scipy.stats.chi2.sf(chi2, max(dof, 1)) >= ADEQUATE_P)


def validation_chi2(H: np.ndarray, G: np.ndarray, variance: np.ndarray | None) -> float:
    """``sum |H - G|^2 / v`` on validation lines (``v = |H|^2`` when the variance is unknown)."""
    v = np.abs(H) ** 2 if variance is None else np.asarray(variance, float)
    return float(np.sum(np.abs(H - G) ** 2 / np.maximum(v, 1e-300)))
