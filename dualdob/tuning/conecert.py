r"""The default certificate: one cone program (cvxpy + Clarabel) at the refined point, its duals
checked against the KKT multipliers of the exact problem.

The cone program is :func:`dualdob.tuning.cone.block_step` on the whole search vector
``v = (log f_fa, log xi_fa, log T2, x, y)`` of the exact problem (block ``"v"``: every loop
quantity first-order in ``v`` at the refined point ``v_p``; in ``x``, ``y`` alone that form is
exact): minimise the majoriser ``m(v)`` of the objective subject to the convex restriction
``h_i(v) = |N_i(v)| / (b_i |M_i(v_p)|) - Re(M_i(v) conj M_i(v_p)) / |M_i(v_p)|^2 <= 0`` of every
imposed row and the search box. ``theta`` is in it because with ``(x, y)`` alone (two
coordinates in the paper family) three active rows have no unique multipliers. Its answer is
not taken (the design is the refined point); the program certifies it.

**Why its duals are the exact problem's multipliers.** At ``v_p`` the majoriser and the
objective touch, ``grad m = (ln 10 / 10) grad J`` (``J`` in dB; :meth:`BandAverage.cone_terms`:
``m = sum_k |E_k(v)|^2 / (K |E_k(v_p)|^2)`` to first order, whose gradient is that of
``mean_k ln |E_k|^2``), and each row's restriction touches ``q_i - 1`` with
``q_i = |N_i| / (b_i |M_i|)``: ``grad h_i = grad q_i``. The SLSQP rows
(:meth:`RowFamily.slack`) are ``g_i = -log10 q_i`` (dB rows) or ``g_i = L_i (1 - q_i)``
(ratio rows), so at an active row (``q_i = 1``) ``grad q_i = -ln 10 grad g_i`` or
``-grad g_i / L_i``. The cone program's stationarity ``grad m + sum_i mu_i grad h_i = 0``
(box terms aside) is then ``grad J = sum_i lambda_i grad g_i`` with

.. math::

    \lambda_i = 10 \mu_i \ (\text{dB rows}), \qquad
    \lambda_i = \frac{10}{\ln 10} \frac{\mu_i}{L_i} \ (\text{ratio rows}),

the KKT multipliers of :mod:`dualdob.tuning.kkt` (same rows, same ``v``, box terms alike). Both are
reported on this ``lambda`` scale; ``tests/test_tune.py`` checks that they agree.

**When the multipliers are not unique.** The comparison row by row presumes unique multipliers
(linearly independent active gradients). Rows that are nearly the same constraint break that:
a row on the model and the same row on a confidence-region plant 0.2 % away, or two exchange
points a dense spacing apart, have nearly parallel gradients, and any split of one multiplier
between them satisfies stationarity. Then the two certificates may split differently and still
both certify the point. So the cone duals are also put into the exact problem's stationarity:
``r_cone = |grad J - G_A^T lambda_cone - box| / |grad J|`` (the box multipliers by
:func:`scipy.optimize.nnls` on the remainder). When the row-by-row comparison fails but both
``r_cone`` and the KKT residual are at most :data:`AGREE_RTOL`, the certificates agree as
multiplier *sets* (``agree_by`` ``"stationarity"``), which is what a certificate needs.

Integral goals (the white-noise and jitter budgets ``V <= target``) have no cone row in
:meth:`GoalSet.cone_problem`: they are named in ``no_cone_form`` (their KKT multiplier is
still reported by the KKT certificate).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import nnls
from threadpoolctl import threadpool_limits

from .cone import block_step
from .families import Theta
from .kkt import KKTCertificate, box_columns, search_vector
from .problem import TuneContext, evaluate
from .search import box

__all__ = ["ConeCertificate", "cone_certificate", "ACTIVE_REL", "AGREE_RTOL"]

#: A row is active in a certificate when its multiplier is at least this fraction of the largest.
ACTIVE_REL = 1e-3
#: Stated agreement of the two certificates: ``|lambda_cone - lambda_kkt| <= AGREE_RTOL * max lambda``
#: on every row active in either.
AGREE_RTOL = 5e-2

#: The program's working set: rows within this many dB of their bound (at least
#: :data:`CERT_ROW_CAP`); every other row is checked at the answer and joins if violated. No step
#: is taken, so the rows far from their bounds (zero multipliers) need not be in it, and the
#: program stays small (cvxpy's compilation and unpacking grow with the row count).
CERT_WS_DB = 0.5
CERT_ROW_CAP = 32

_LN10 = np.log(10.0)


@dataclass
class ConeCertificate:
    """The cone program's evidence at a refined point.

    Attributes
    ----------
    status : str
        Clarabel's status (through cvxpy).
    solve_time_s : float
        The cvxpy + Clarabel solve of the program [s] (its last working-set solve; usually the only one).
    wall_s : float
        The whole certificate: rows, cvxpy compilation, solve, comparison [s].
    iterations : int or None
        Interior-point iterations.
    working_set, rows_total : int
        Rows in the program and imposed rows in all.
    active : list of dict
        Per goal with an active row: ``constraint``, ``freq_hz`` (at most 20), ``max_dual``
        (largest ``lambda`` of its rows, the scale of the module docstring), ``cone_dual``
        (the largest raw SOC dual ``mu``), ``kkt_multiplier`` (the KKT certificate's largest
        ``lambda`` on the same goal, ``None`` if it has none), ``blocks`` (``["v"]``).
    no_cone_form : list of str
        Imposed goals without a cone row (certified by the KKT multipliers only).
    agreement : dict
        ``same_active`` (every row with a multiplier of at least :data:`AGREE_RTOL` of the largest
        in one certificate is active in the other), ``max_rel_diff`` (largest
        ``|lambda_cone - lambda_kkt| / max lambda`` over rows active in either), ``rtol``
        (:data:`AGREE_RTOL`), ``agree`` (both), ``rows`` (per row: goal, frequency, both values),
        ``active_without_cone_form`` (goals of ``no_cone_form`` with a positive KKT multiplier:
        then the two certificates cannot agree).
    step_db : float or None
        Exact cost change [dB] of the cone program's step (not taken: a measure of how far
        the refined point is from the convex restriction's optimum).
    """

    status: str
    solve_time_s: float
    wall_s: float
    iterations: int | None
    working_set: int
    rows_total: int
    active: list[dict[str, Any]] = field(default_factory=list)
    no_cone_form: list[str] = field(default_factory=list)
    agreement: dict[str, Any] = field(default_factory=dict)
    step_db: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"status": self.status, "solver": "cvxpy + CLARABEL", "program": "the whole search vector v = (log "
                "theta, x, y), first-order at the refined point", "solve_time_s": self.solve_time_s, "wall_s": self.wall_s,
                "iterations": self.iterations, "working_set": self.working_set, "rows_total": self.rows_total,
                "active": self.active, "no_cone_form": self.no_cone_form, "agreement": self.agreement,
                "step_not_taken_db": self.step_db}


def _lambda_scale(ctx: TuneContext) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Per imposed row of ``g``: the factor ``lambda_i / mu_i``, its goal name and frequency [Hz]."""
    goals = ctx.goals
    fac, name, f = [], [], []
    for r in goals.imposed_rows:
        if r.unit == "dB":
            fac.append(np.full(len(r.pts), 10.0))
        else:
            fac.append(10.0 / (_LN10 * r.limit))
        name += [r.name] * len(r.pts)
        f.append(goals.f_hz[r.pts])
    return (np.concatenate(fac) if fac else np.zeros(0), name,
            np.concatenate(f) if f else np.zeros(0))


def cone_certificate(ctx: TuneContext, th: Any, x: np.ndarray, y: np.ndarray,
                     kkt: KKTCertificate) -> ConeCertificate:
    """One cone program at ``(th, x, y)`` and its comparison with ``kkt`` (module docstring)."""

    t0 = time.perf_counter()
    with threadpool_limits(limits=1, user_api="blas"):   # the libraries cvxpy loads now included
        sol = block_step(ctx, th, "v", x, y, ws_ratio=10 ** (-CERT_WS_DB / 20), row_cap=CERT_ROW_CAP)
    goals = ctx.goals
    no_cone = [q.name for q in goals.imposed_integrals]
    n_rows = sum(len(r.pts) for r in goals.imposed_rows)
    if not sol.ok or sol.row_duals is None or sol.row_index is None:
        return ConeCertificate(str(sol.status), sol.time_s, time.perf_counter() - t0, sol.iterations,
                               sol.working_set, sol.rows_total, [], no_cone,
                               {"agree": False, "same_active": False, "max_rel_diff": None, "rtol": AGREE_RTOL,
                                "rows": []})
    fac, names, f = _lambda_scale(ctx)
    lam_cone = np.zeros(n_rows)
    mu = np.zeros(n_rows)
    mu[sol.row_index] = np.maximum(sol.row_duals, 0.0)
    lam_cone = mu * fac
    lam_kkt = np.zeros(n_rows)
    ki = kkt.row_index < n_rows                      # integral goals' rows come after the row families
    lam_kkt[kkt.row_index[ki]] = kkt.row_multiplier[ki]
    top = max(float(lam_cone.max(initial=0.0)), float(lam_kkt.max(initial=0.0)), 1e-300)
    act_c = lam_cone >= ACTIVE_REL * max(float(lam_cone.max(initial=0.0)), 1e-300)
    act_k = lam_kkt >= ACTIVE_REL * max(float(lam_kkt.max(initial=0.0)), 1e-300)
    either = np.flatnonzero(act_c | act_k)
    diff = np.abs(lam_cone[either] - lam_kkt[either]) / top
    mrd = float(diff.max(initial=0.0))
    # an integral goal active in the KKT certificate has no row in the cone program: its
    # multiplier is then missing there and the two cannot agree (said, not hidden)
    lam_int = kkt.row_multiplier[~ki]
    top_k = max(float(lam_kkt.max(initial=0.0)), float(lam_int.max(initial=0.0)), 1e-300)
    uncovered = sorted({no_cone[j - n_rows] for j, v in zip(kkt.row_index[~ki], lam_int)
                        if v >= ACTIVE_REL * top_k})
    # "the same active rows": every row carrying a multiplier of at least AGREE_RTOL of the
    # largest in one certificate is active in the other (rows near the ACTIVE_REL threshold may
    # fall either side of it; their magnitudes are compared below like every other row's)
    big = (lam_cone >= AGREE_RTOL * top) | (lam_kkt >= AGREE_RTOL * top)
    same = bool(np.all(act_c[big] & act_k[big])) and not uncovered
    rows = [{"constraint": names[i], "freq_hz": round(float(f[i]), 4), "cone": float(lam_cone[i]),
             "kkt": float(lam_kkt[i])} for i in either]
    out: dict[str, dict[str, Any]] = {}
    for i in np.flatnonzero(act_c):
        e = out.setdefault(names[i], {"constraint": names[i], "freq_hz": [], "max_dual": 0.0, "cone_dual": 0.0,
                                      "kkt_multiplier": None, "blocks": ["v"]})
        e["freq_hz"].append(round(float(f[i]), 4))
        e["max_dual"] = max(e["max_dual"], float(lam_cone[i]))
        e["cone_dual"] = max(e["cone_dual"], float(mu[i]))
    for i in np.flatnonzero(act_k):
        if names[i] in out:
            e = out[names[i]]
            e["kkt_multiplier"] = max(e["kkt_multiplier"] or 0.0, float(lam_kkt[i]))
    for e in out.values():
        e["freq_hz"] = sorted(set(e["freq_hz"]))[:20]
    r_cone = _cone_stationarity(ctx, th, x, y, lam_cone, n_rows)
    by_rows = bool(same and mrd <= AGREE_RTOL)
    by_stat = (not by_rows and not uncovered and r_cone <= AGREE_RTOL and np.isfinite(kkt.residual)
               and kkt.residual <= AGREE_RTOL)
    step = None
    if sol.z is not None:
        nx = len(x)
        th1 = Theta(*np.exp(sol.z[:3]))
        ev0, ev1 = evaluate(ctx, th, x, y), evaluate(ctx, th1, sol.z[3:3 + nx], sol.z[3 + nx:])
        step = float(ev1.cost_db - ev0.cost_db) if ev1.feasible else None
    return ConeCertificate(str(sol.status), sol.time_s, time.perf_counter() - t0, sol.iterations, sol.working_set,
                           sol.rows_total, list(out.values()), no_cone,
                           {"agree": bool(by_rows or by_stat), "same_active": same, "max_rel_diff": mrd,
                            "agree_by": "rows" if by_rows else "stationarity" if by_stat else None,
                            "cone_stationarity_residual": r_cone, "active_without_cone_form": uncovered,
                            "rtol": AGREE_RTOL, "active_rel": ACTIVE_REL, "rows": rows}, step)


def _cone_stationarity(ctx: TuneContext, th: Any, x: np.ndarray, y: np.ndarray, lam_cone: np.ndarray,
                       n_rows: int) -> float:
    """``|grad J - G^T lambda_cone - box| / |grad J|`` on the exact problem (module docstring), the
    box multipliers fitted by non-negative least squares on the bounds ``v`` is on (``nan`` when
    ``grad J = 0``)."""
    _, _, dJ, G = ctx.goals.slsqp(ctx.family, th, x, y, grad=True)
    nrm = float(np.linalg.norm(dJ))
    if nrm == 0:
        return float("nan")
    rem = dJ - G[:n_rows].T @ lam_cone
    _, _, cols = box_columns(search_vector(th, x, y), *box(ctx))
    res = nnls(cols, rem)[1] if cols.shape[1] else float(np.linalg.norm(rem))
    return float(res / nrm)
