r"""First-order (KKT) certificate of a refined point on the exact problem, without a cone program.

At a local minimum ``v*`` of ``J(v)`` subject to ``g(v) >= 0`` and the box ``lo <= v <= hi``
(``v = (log theta, x, y)``, the rows of :meth:`dualdob.tuning.goals.GoalSet.slsqp`), there are
multipliers ``lambda >= 0`` on the active rows and bounds with

.. math::

    \nabla J(v^*) = \sum_{i \in A} \lambda_i \nabla g_i(v^*) + \sum_{\text{box}} \mu_j e_j .

They are found by non-negative least squares (:func:`scipy.optimize.nnls`) on the active set
(rows within ``active_tol`` of their bound); the relative residual
``|grad J - G_A^T lambda| / |grad J|`` says how well the point satisfies stationarity (0 at an
exact KKT point). The gradients are the exact ones of the kernel, so this certifies the true
problem, not a convex restriction of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import nnls

from .families import Family, Theta
from .goals import GoalSet

__all__ = ["KKTCertificate", "kkt_certificate", "search_vector", "box_columns"]


@dataclass(frozen=True)
class KKTCertificate:
    """Multipliers of the active goal rows and bounds at a point.

    Attributes
    ----------
    residual : float
        ``|grad J - G_A^T lambda| / |grad J|`` (``nan`` when ``grad J = 0``).
    active : list of dict
        Per goal with a positive multiplier: ``constraint``, ``freq_hz`` (its active rows'
        frequencies, at most 20), ``max_dual`` (largest multiplier), ``blocks`` (``["v"]``: the
        multipliers are for the whole vector ``v``).
    at_bounds : list of str
        Coordinates of ``v`` whose box bound carries a positive multiplier.
    n_active : int
        Rows within the tolerance of their bound.
    row_index : ndarray of int
        Indices into ``g`` (:meth:`GoalSet.slsqp`) of the rows within the tolerance of their bound.
    row_multiplier : ndarray
        Their multipliers ``lambda_i >= 0`` (same order).
    """

    residual: float
    active: list[dict[str, Any]]
    at_bounds: list[str]
    n_active: int
    row_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    row_multiplier: np.ndarray = field(default_factory=lambda: np.zeros(0))


def search_vector(th: Theta, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``v = (log f_fa, log xi_fa, log T2, x, y)``, the vector the multipliers are for."""
    return np.concatenate([np.log([th.f_fa_hz, th.xi_fa, th.T2_s]), x, y])


def box_columns(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The coordinates of ``v`` on their lower and upper bound (within 1e-6 of the box's widest
    side) and the stationarity columns of their multipliers (``+e_j`` lower, ``-e_j`` upper)."""
    scale = max(1e-9, 1e-6 * float(np.max(np.abs(hi - lo)))) if len(v) else 1e-9
    lo_b = np.flatnonzero(np.abs(v - lo) <= scale)
    hi_b = np.flatnonzero(np.abs(v - hi) <= scale)
    eye = np.eye(len(v))
    return lo_b, hi_b, np.concatenate([eye[:, lo_b], -eye[:, hi_b]], axis=1)


def kkt_certificate(goals: GoalSet, fam: Family, th: Theta, x: np.ndarray, y: np.ndarray, lo: np.ndarray,
                    hi: np.ndarray, *, active_tol: float = 1e-5, rel: float = 1e-6) -> KKTCertificate:
    """The KKT multipliers of ``(th, x, y)`` (module docstring); ``lo``, ``hi`` the box of ``v``."""
    _, g, dJ, G = goals.slsqp(fam, th, x, y, grad=True)
    v = search_vector(th, x, y)
    act = np.flatnonzero(g <= active_tol)
    n = len(v)
    lo_b, hi_b, box_cols = box_columns(v, lo, hi)
    cols = np.concatenate([G[act].T, box_cols], axis=1) if n else np.zeros((0, 0))
    nrm = float(np.linalg.norm(dJ))
    if cols.shape[1]:
        lam, res = nnls(cols, dJ)
    else:
        lam, res = np.zeros(0), nrm
    resid = float(res / nrm) if nrm > 0 else float("nan")
    lam_rows = lam[:len(act)]
    names = (["log f_fa", "log xi_fa", "log T2"] + [f"x[{i}]" for i in range(len(x))]
             + [f"y[{j}]" for j in range(len(y))])
    mu = lam[len(act):]
    bnd = [names[i] for i, m in zip(np.concatenate([lo_b, hi_b]), mu) if m > 0]
    thr = rel * max(1.0, float(np.max(lam_rows))) if lam_rows.size else 0.0
    out: dict[str, dict[str, Any]] = {}
    for goal, a, b in goals.row_offsets():
        sel = (act >= a) & (act < b) & (lam_rows > thr)
        if not np.any(sel):
            continue
        j = act[sel] - a
        f = goals.f_hz[goal.pts[j]] if hasattr(goal, "limit") else np.zeros(0)
        out[goal.name] = {"constraint": goal.name, "freq_hz": sorted(set(round(float(v), 4) for v in f))[:20],
                          "max_dual": float(np.max(lam_rows[sel])), "blocks": ["v"]}
    return KKTCertificate(resid, list(out.values()), bnd, int(len(act)), act.astype(int), np.asarray(lam_rows, float))
