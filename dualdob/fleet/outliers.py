r"""Outlier units of a lot: a robust Mahalanobis distance that uses each unit's own covariance.

Model. Unit ``i`` has true parameters ``t_i`` drawn from the lot, ``t_i ~ N(mu, S)`` (``S`` the
production scatter), and its identification returns ``x_i = t_i + e_i`` with
``e_i ~ N(0, C_i)``, ``C_i`` the unit's own covariance from ``model.json``. So
``x_i ~ N(mu, S + C_i)`` and the statistic

.. math::  d_i^2 = (x_i - \mu)^T (S + C_i)^{-1} (x_i - \mu)

is ``chi2(p)`` for a unit of the lot. A unit measured badly (large ``C_i``) is not flagged
for its noise, and a lot with no scatter (``S = 0``) reduces to testing each unit against
its own error bars.

Coordinates: ``x = ln |theta|`` of the ``Ga`` parameters (Ka, wn, xi, Ta), so the spreads are
relative and a defect is a shift (wn -30 % is ``ln 0.7``); ``C_i`` is mapped with the
Jacobian ``diag(1/theta)``. A parameter that is fixed (no covariance) in any unit is left out.

Robust location and scatter (so outliers do not mask themselves):

1. start: the coordinate-wise median, and ``S0 = D R D - mean(C)`` with ``D`` the MADs
   (times 1.4826) and ``R`` the Spearman rank correlation mapped to a Pearson one
   (``2 sin(pi rho / 6)``), eigenvalues floored at 0;
2. iterate: keep the units with ``d_i^2 <= chi2_p(Q_KEEP)`` (0.999) and re-estimate ``mu``
   (generalised least squares, weights ``(S + C_i)^-1``) and ``S = cov(x_kept) / k - mean(C_kept)``
   from them, ``k = F_{chi2_{p+2}}(q) / F_{chi2_p}(q)`` the factor by which truncating a normal
   sample at ``d^2 <= q`` shrinks its covariance; until the kept set stops changing.

A defect far from the lot never enters the estimate (the median and MAD ignore up to half
the lot). The rejection quantile is high on purpose: at 0.975 the iteration shrinks ``S``
onto a too-tight core in lots of 20, and false alarms come at several times ``alpha``.

Threshold. ``mu`` and ``S`` are estimated from ``n_used`` units, so the distance of a unit is
compared with the predictive (Hotelling) quantile rather than ``chi2``:
``d^2 > p (m + 1)(m - 1) / (m (m - p)) F_{p, m - p}(1 - alpha / n)`` with ``m = n_used``.
The ``alpha / n`` (Bonferroni) makes ``alpha`` the probability that a lot without a defect
shows one false outlier (default 1 %). For a unit that entered the estimate the quantile is
conservative.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from scipy import stats

__all__ = ["OutlierReport", "robust_lot", "lot_outliers", "PARAMS", "MIN_UNITS"]

PARAMS = ("Ka", "wn", "xi", "Ta")
#: Fewest identified units for which the statistic is computed: ``2 (p + 1)`` with p = 4.
MIN_UNITS = 10
#: Units with ``d^2 <= chi2_p(Q_KEEP)`` carry the lot's location and scatter.
Q_KEEP = 0.999


@dataclass(frozen=True)
class OutlierReport:
    """Result of :func:`lot_outliers`.

    Attributes
    ----------
    params : tuple of str
        Coordinates used (``ln |.|`` of these).
    names : list of str
        Units the statistic was computed for (identified ones).
    d2 : ndarray
        Squared Mahalanobis distance of each unit (``nan`` when not computed).
    threshold_d2 : float
        Flag when ``d2 > threshold_d2``.
    outliers : list of str
    location, scatter : ndarray
        Robust lot location ``mu`` and production scatter ``S`` (log coordinates).
    n_used : int
        Units in the final (reweighted) estimate.
    alpha : float
    statistic, note : str
    """

    params: tuple[str, ...]
    names: list[str]
    d2: np.ndarray
    threshold_d2: float
    outliers: list[str]
    location: np.ndarray
    scatter: np.ndarray
    n_used: int
    alpha: float
    statistic: str = ("d^2 = (x - mu)' (S + C_i)^-1 (x - mu), x = ln|Ka, wn, xi, Ta|, C_i the unit's covariance, "
                      "mu, S the lot's robust location and scatter (median/MAD start, hard rejection at chi2_p(0.999)); "
                      "flag d^2 > p (m+1)(m-1)/(m(m-p)) F_{p,m-p}(1 - alpha/n)")
    note: str = ""
    per_unit: Mapping[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"params": list(self.params), "statistic": self.statistic, "alpha": self.alpha,
                "threshold_d2": self.threshold_d2 if np.isfinite(self.threshold_d2) else None,
                "n_units": len(self.names), "n_used": self.n_used,
                "outliers": list(self.outliers), "note": self.note,
                "location_ln": self.location.tolist(), "scatter_ln": self.scatter.tolist(),
                "relative_spread": np.sqrt(np.clip(np.diag(self.scatter), 0, None)).tolist() if self.scatter.size else [],
                "d2": {n: (None if not np.isfinite(v) else float(v)) for n, v in zip(self.names, self.d2)}}


def _psd(S: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh((S + S.T) / 2)
    return (V * np.clip(w, 0.0, None)) @ V.T


def _d2(X: np.ndarray, C: np.ndarray, mu: np.ndarray, S: np.ndarray) -> np.ndarray:
    r = X - mu
    return np.array([r[i] @ np.linalg.solve(S + C[i], r[i]) for i in range(X.shape[0])])


def _fit(X: np.ndarray, C: np.ndarray, S: np.ndarray, iters: int = 20, shrink: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """GLS location and moment scatter of the rows of ``X`` (measurement covariances ``C``).

    ``shrink``: the factor by which a selection shrinks the rows' covariance (``S + C`` is
    estimated as ``cov(X) / shrink``)."""
    n = X.shape[0]
    mu = X.mean(axis=0)
    for _ in range(iters):
        W = [np.linalg.inv(S + C[i]) for i in range(n)]
        mu_new = np.linalg.solve(sum(W), sum(W[i] @ X[i] for i in range(n)))
        R = X - mu_new
        S_new = _psd(R.T @ R / max(n - 1, 1) / shrink - C.mean(axis=0))
        done = np.allclose(mu_new, mu, rtol=0, atol=1e-12) and np.allclose(S_new, S, rtol=1e-9, atol=1e-18)
        mu, S = mu_new, S_new
        if done:
            break
    return mu, S


def robust_lot(X: np.ndarray, C: np.ndarray, *, max_iter: int = 30) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust ``mu``, ``S`` (module docstring, steps 1-2) and the mask of the units they rest on."""

    n, p = X.shape
    med = np.median(X, axis=0)
    mad = 1.4826 * np.median(np.abs(X - med), axis=0)
    floor = np.sqrt(np.maximum(np.median(C[:, range(p), range(p)], axis=0), 1e-30))
    mad = np.maximum(mad, floor)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = stats.spearmanr(X).statistic if p > 1 else np.ones((1, 1))
    rho = np.atleast_2d(np.nan_to_num(rho, nan=0.0))
    r = 2.0 * np.sin(np.pi * rho / 6.0)          # Spearman -> Pearson correlation of a normal pair
    np.fill_diagonal(r, 1.0)
    mu = med
    S = _psd(np.outer(mad, mad) * r - C.mean(axis=0))
    q = float(stats.chi2.ppf(Q_KEEP, p))
    # a normal sample truncated at d^2 <= q has covariance (S + C) F_{p+2}(q) / F_p(q)
    shrink = float(stats.chi2.cdf(q, p + 2) / Q_KEEP)
    keep = np.ones(n, bool)
    for _ in range(max_iter):
        new = _d2(X, C, mu, S) <= q
        if new.sum() <= p + 1:
            break
        if _ and np.array_equal(new, keep):
            break
        keep = new
        mu, S = _fit(X[keep], C[keep], S, shrink=shrink)
    return mu, S, keep


def lot_outliers(names: Sequence[str], values: Sequence[Mapping[str, float]],
                 covariances: Sequence[tuple[Sequence[str], np.ndarray] | None], *, alpha: float = 0.01) -> OutlierReport:
    """Flag the units whose identified parameters lie beyond the threshold (module docstring).

    Parameters
    ----------
    names : sequence of str
    values : sequence of mapping
        Each unit's fitted ``Ka, wn, xi, Ta``.
    covariances : sequence of (param names, matrix) or None
        Each unit's covariance of its fitted parameters (``model.json`` ``Ga.covariance``).
    alpha : float
        Probability that a lot without a defect shows a false outlier.

    Returns
    -------
    OutlierReport
        With ``note`` saying why nothing was computed when fewer than :data:`MIN_UNITS` units
        have a covariance.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> vals = [{"Ka": 2e-3 * np.exp(0.03 * rng.standard_normal()), "wn": 41.5 * np.exp(0.02 * rng.standard_normal()),
    ...          "xi": 0.35, "Ta": 3.5e-4} for _ in range(20)]
    >>> vals[3]["wn"] *= 0.7
    >>> cov = (["Ka", "wn", "xi", "Ta"], np.diag([(2e-3 * 0.002) ** 2, (41.5 * 0.001) ** 2, (0.35 * 0.003) ** 2,
    ...                                           (3.5e-4 * 0.003) ** 2]))
    >>> lot_outliers([f"u{i}" for i in range(20)], vals, [cov] * 20).outliers
    ['u3']
    """

    names = list(names)
    usable = [i for i, c in enumerate(covariances) if c is not None and values[i]]
    params = tuple(k for k in PARAMS if all(k in covariances[i][0] and values[i].get(k) not in (None, 0)
                                            and np.isfinite(values[i][k]) for i in usable)) if usable else ()
    nan = np.full(len(names), np.nan)
    empty = OutlierReport(params, names, nan, float("nan"), [], np.zeros(0), np.zeros((0, 0)), 0, alpha)
    if len(usable) < MIN_UNITS or not params:
        why = (f"{len(usable)} identified unit(s) with a covariance; the statistic needs at least {MIN_UNITS}"
               if params or len(usable) < MIN_UNITS else "no parameter is free in every unit")
        return OutlierReport(**{**empty.__dict__, "note": f"not computed: {why}"})
    p = len(params)
    X = np.empty((len(usable), p))
    C = np.empty((len(usable), p, p))
    for r, i in enumerate(usable):
        cn, cm = covariances[i]
        idx = [list(cn).index(k) for k in params]
        th = np.array([values[i][k] for k in params], float)
        J = np.diag(1.0 / th)
        X[r] = np.log(np.abs(th))
        C[r] = J @ np.asarray(cm, float)[np.ix_(idx, idx)] @ J
    mu, S, keep = robust_lot(X, C)
    d2u = _d2(X, C, mu, S)
    m, n = int(keep.sum()), len(usable)
    if m - p < 1:
        return OutlierReport(**{**empty.__dict__, "params": params, "note": f"not computed: {m} units in the robust "
                                f"estimate for {p} parameters"})
    thr = float(p * (m + 1) * (m - 1) / (m * (m - p)) * stats.f.ppf(1 - alpha / n, p, m - p))
    d2 = nan.copy()
    d2[usable] = d2u
    flagged = [names[i] for r, i in enumerate(usable) if d2u[r] > thr]
    return OutlierReport(params, names, d2, thr, flagged, mu, S, m, alpha,
                         per_unit={names[i]: float(d2u[r]) for r, i in enumerate(usable)})
