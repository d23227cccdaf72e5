r"""Local refinement of the full parametric problem (the outer search's second stage).

After the screening (:func:`dualdob.tuning.screen.screen_paper_family`), the tuner refines
the best screened points on the *whole* parametric problem

    v = (log f_fa, log xi_fa, log T2, x, y),    minimise J(v)  s.t.  g(v) >= 0,

with scipy's SLSQP, from several starts (multi-start local search). ``J`` is the band-average
``mean 20 log10 |E_dual/E_0|`` and ``g`` the vector of every *pointwise* constraint row on the
context's grids (the rows that :func:`dualdob.tuning.problem.evaluate` maximises over; a max
is not smooth, the rows are):

* ``(lim_k - 20 log10 |E_dual/E_0|_k) / 20`` on the band and wide grids (``lim_k`` the
  in-band excess or out-of-band tolerance);
* ``(peak - 20 log10 |E_dual|_k) / 20`` on the band and wide grids;
* ``(1 - m) - |Cfp| |D B - Gp~ D~ A| / |P0|`` and ``(1 - m) - |(Ga - Ga~) Cfa| / |P3|`` on
  the wide, FRF and robust-set grids (``m`` the small-gain margin, the robust margin on the
  robust set);
* ``(depth + 20 log10 |E_dual/E_0|_k) / 20`` on the band grid (the in-band depth floor);
* ``limit - |1 - Ga~ Cfa|`` where attainable;
* with ``--max-noise-increase-db``, one row ``1 - var / var_target``: the white-noise LOS
  variance (:class:`dualdob.tuning.problem.NoiseGrid`) against its bound.

All grids are stacked once (:class:`dualdob.tuning.goals.GoalSet`), so one evaluation is a
few vector operations on ~1000 complex points and the Jacobian is exact (the kernel's chain
rule through ``Cfa`` and ``Cfp``, shared between ``J`` and ``g`` by a one-point cache). The
rows are imposed with a small safety margin (``1e-6``) so that the exact check of
:func:`evaluate` accepts the answer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from .families import Theta
from .goals import GoalSet
from .problem import TuneContext

__all__ = ["refine", "RefineResult", "unpack", "box"]


class _Halt(Exception):
    """Stops an SLSQP run from its callback."""


@dataclass
class _Stopped:
    """What :func:`refine` keeps of an SLSQP run stopped from its callback."""

    x: np.ndarray           # the iterate that violated a row outside the working set
    restart: np.ndarray     # the last iterate before it (where the next round starts)
    nit: int
    message: str


@dataclass
class RefineResult:
    """One local refinement: the point, its stacked cost and worst row, and the effort."""

    theta: Theta
    x: np.ndarray
    y: np.ndarray
    cost_db: float
    min_row: float
    nfev: int
    nit: int
    message: str


def unpack(v: np.ndarray, nx: int) -> tuple[Theta, np.ndarray, np.ndarray]:
    """``(theta, x, y)`` of the search vector ``v = (log f_fa, log xi_fa, log T2, x, y)``."""
    return Theta(float(np.exp(v[0])), float(np.exp(v[1])), float(np.exp(v[2]))), v[3:3 + nx], v[3 + nx:]


def box(ctx: TuneContext) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(lo, hi)`` of the search vector ``v = (log f_fa, log xi_fa, log T2, x, y)``."""
    fam, bd = ctx.family, ctx.bounds
    keys = ("f_fa_hz", "xi_fa", "T2_s")
    xlo, xhi = fam.x_bounds()
    ylo, yhi = fam.y_bounds()
    return (np.concatenate([[np.log(bd[k][0]) for k in keys], xlo, ylo]),
            np.concatenate([[np.log(bd[k][1]) for k in keys], xhi, yhi]))


def refine(ctx: TuneContext, st: GoalSet, th: Theta, x0: np.ndarray, y0: np.ndarray, *, maxiter: int = 100,
           total_iter: int = 200, safety: float = 1e-6, tau: float = 0.1) -> RefineResult:
    """SLSQP on ``v = (log theta, x, y)`` from ``(th, x0, y0)`` (see the module docstring).

    At most ``maxiter`` SLSQP iterations per round and ``total_iter`` over all rounds (a
    count, so the work per start is bounded the same way on every machine). A row with less
    slack than ``tau`` joins the working set (the choice is measured in docs/tuning.md's
    ablation).

    Returns the end point whether or not it is feasible; the caller checks it with
    :func:`dualdob.tuning.problem.evaluate`.
    """
    fam = ctx.family
    nx = fam.nx
    lo, hi = box(ctx)
    v0 = np.clip(np.concatenate([[np.log(th.f_fa_hz), np.log(th.xi_fa), np.log(th.T2_s)], x0, y0]), lo, hi)
    nfev = [0]

    last: dict[str, Any] = {"v": None}

    def full(v: np.ndarray) -> tuple[float, np.ndarray]:
        """Every row at ``v`` (the last point kept: the callback's iterate is evaluated again
        when it ends the round)."""
        if last["v"] is None or not np.array_equal(last["v"], v):
            nfev[0] += 1
            last["v"], last["out"] = np.array(v, float), st.slsqp(fam, *unpack(v, nx))
        return last["out"]

    def slsqp(sub: GoalSet, v: np.ndarray, outside: np.ndarray | None = None, iters: int = maxiter
              ) -> tuple[Any, tuple[float, np.ndarray | None]]:
        """SLSQP on the rows of ``sub``; also returns the best iterate feasible on them
        (line-search points included). With ``outside`` (rows of ``st`` not in ``sub``),
        every iterate is checked on them too, and the run stops at the first iterate that
        violates one (iterating further on a working set that misses a violated row only
        wanders through infeasible points)."""
        at: dict[str, Any] = {"v": None}    # one point: its loop quantities, value and Jacobian
        best: list[Any] = [np.inf, None]

        def point(v: np.ndarray) -> dict[str, Any]:
            if at["v"] is None or not np.array_equal(at["v"], v):
                at.clear()
                at["v"], at["pt"] = v.copy(), sub.point(fam, *unpack(v, nx))
            return at

        def val(v: np.ndarray) -> tuple[float, np.ndarray]:
            c = point(v)
            if "val" not in c:
                J, g = sub.slsqp(fam, *unpack(v, nx), pt=c["pt"])
                nfev[0] += 1
                c["val"] = (J, g - safety)
                if np.all(g >= safety / 2) and J < best[0]:
                    best[0], best[1] = J, np.clip(v, lo, hi)
            return c["val"]

        def jac(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            # exact (analytic) in every coordinate, see GoalSet.slsqp
            c = point(v)
            if "jac" not in c:
                _, _, Jg, G = sub.slsqp(fam, *unpack(v, nx), grad=True, pt=c["pt"])
                nfev[0] += 1
                c["jac"] = (Jg, G)
            return c["jac"]

        state: dict[str, Any] = {"nit": 0, "x": None, "last_ok": v}

        def callback(xk: np.ndarray) -> None:
            state["nit"] += 1
            if outside is not None and outside.size:
                if np.any(full(xk)[1][outside] < 0):
                    state["x"] = np.array(xk, float)
                    raise _Halt
                state["last_ok"] = np.array(xk, float)

        try:
            res = minimize(lambda v: val(v)[0], v, jac=lambda v: jac(v)[0], method="SLSQP", bounds=list(zip(lo, hi)),
                           constraints=[{"type": "ineq", "fun": lambda v: val(v)[1], "jac": lambda v: jac(v)[1]}],
                           callback=callback, options={"maxiter": iters, "ftol": 1e-9})
        except _Halt:   # (raised through scipy, whatever its callback protocol)
            res = _Stopped(state["x"], state["last_ok"], state["nit"],
                           "stopped: a row outside the working set is violated")
        return res, (best[0], best[1])

    # working set: rows with little slack at the start and the depth-floor rows (without them the
    # cost has a -inf singularity at a zero of E_dual on the grid); SLSQP sees only
    # them, evaluated on only the points they need (GoalSet.restrict). Every round ends with all
    # rows checked; a violated row outside the set joins it and SLSQP is re-run from there.
    v = v0
    W = np.union1d(np.flatnonzero(full(v0)[1] < tau), st.rows_named("in-band depth [dB]"))
    feasible: list[tuple[float, np.ndarray]] = []     # fully feasible points found

    def keep(v: np.ndarray | None) -> tuple[float, np.ndarray] | None:
        if v is None:
            return None
        J, g = full(v)
        if np.all(g >= safety / 2):
            feasible.append((J, v))
        return J, g

    nit, msg = 0, ""
    for _ in range(8):
        if nit >= total_iter:
            break
        res, (_, vb) = slsqp(st.restrict(W), v, np.setdiff1d(np.arange(st.n_rows), W), min(maxiter, total_iter - nit))
        nit += int(getattr(res, "nit", 0))
        msg = str(res.message)
        keep(vb)
        if isinstance(res, _Stopped):
            # the rows near their bounds at the violating iterate join; restart before it
            g = full(np.clip(res.x, lo, hi))[1]
            W = np.union1d(W, np.flatnonzero(g < tau))
            v = np.clip(res.restart, lo, hi)
            keep(v)
            continue
        v = np.clip(res.x, lo, hi)
        _, g = keep(v)
        new = np.setdiff1d(np.flatnonzero(g < tau / 3), W)
        if not np.any(g[new] < 0):
            break
        W = np.union1d(W, new)
    if not feasible:
        # no feasible point yet: one restoration pass on every row
        res, (_, vb) = slsqp(st, v)
        nit += int(getattr(res, "nit", 0))
        msg = str(res.message)
        v = np.clip(res.x, lo, hi)
        keep(vb)
        keep(v)
    if feasible:
        v = min(feasible, key=lambda t: t[0])[1]
    J, g = full(v)
    thv, x, y = unpack(v, nx)
    return RefineResult(thv, np.array(x, float), np.array(y, float), J, float(np.min(g)), nfev[0], nit, msg)
