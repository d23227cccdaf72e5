r"""Local refinement of the full parametric problem (the outer search's second stage).

After the screening (:func:`dualdob.tuning.optimize.screen_paper_family`), the tuner refines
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
  the wide, FRF and robust-set grids;
* ``(depth + 20 log10 |E_dual/E_0|_k) / 20`` on the band grid (the in-band depth floor);
* ``limit - |1 - Ga~ Cfa|`` where attainable.

All grids are stacked once into flat arrays (:class:`Stacked`), so one evaluation is a few
vector operations on ~1000 complex points (~0.1 ms) and the Jacobian is taken by forward
differences (``n + 1`` evaluations, shared between ``J`` and ``g`` by a one-point cache).
The rows are imposed with a small safety margin (``1e-6``) so that the exact check of
:func:`evaluate` accepts the answer. The cone programs then polish the linear coefficients at
the refined ``theta`` and certify them (duals, fixed point).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .families import Family, Theta
from .problem import TuneContext, _attainable, _Grid

__all__ = ["Stacked", "refine", "RefineResult"]

_LN10 = np.log(10.0)


@dataclass
class Stacked:
    """All grids of a context stacked into flat arrays, with the row masks."""

    s: np.ndarray
    Ga: np.ndarray
    Gam: np.ndarray
    GpmDm: np.ndarray
    Cp: np.ndarray
    DB: np.ndarray
    A0: np.ndarray
    logP3: np.ndarray
    absP3: np.ndarray
    nb: int
    rej: np.ndarray          # indices of the rejection/peak rows (band + wide)
    rej_lim: np.ndarray      # their ratio limits [dB]
    sg: np.ndarray           # indices of the small-gain rows (wide, FRF, robust set)
    att: np.ndarray          # indices of the |1 - Ga~ Cfa| rows
    peak_db: float
    depth_db: float
    sgb: float
    acc_limit: float

    @classmethod
    def build(cls, ctx: TuneContext) -> "Stacked":
        sp = ctx.spec
        lo, hi = sp.band_hz
        grids: list[tuple[str, _Grid]] = [("band", ctx.band), ("wide", ctx.wide)]
        if ctx.frf is not None:
            grids.append(("frf", ctx.frf))
        grids += [("robust", g) for g in ctx.robust]
        cat = lambda f: np.concatenate([f(g) for _, g in grids])  # noqa: E731
        rej, lim, sg, att = [], [], [], []
        off = 0
        for name, g in grids:
            n = len(g.w)
            idx = np.arange(off, off + n)
            f = g.w / (2 * np.pi)
            if name in ("band", "wide"):
                inb = (f >= lo * (1 - 1e-12)) & (f <= hi * (1 + 1e-12)) if name == "wide" else np.ones(n, bool)
                rej.append(idx)
                lim.append(np.where(inb, sp.max_inband_excess_db, sp.out_band_tol_db))
                if np.isfinite(sp.acc_dob_limit):
                    att.append(idx[_attainable(g, sp)])
            if name != "band":
                sg.append(idx)
            off += n
        return cls(s=cat(lambda g: 1j * g.w), Ga=cat(lambda g: g.Ga), Gam=cat(lambda g: g.Gam),
                   GpmDm=cat(lambda g: g.Gpm * g.Dm), Cp=cat(lambda g: g.Cp), DB=cat(lambda g: g.D * g.B),
                   A0=cat(lambda g: g.A0), logP3=cat(lambda g: 20 * np.log10(np.abs(g.P3))),
                   absP3=cat(lambda g: np.abs(g.P3)), nb=len(ctx.band.w),
                   rej=np.concatenate(rej), rej_lim=np.concatenate(lim), sg=np.concatenate(sg),
                   att=np.concatenate(att) if att else np.zeros(0, int), peak_db=sp.peak_db,
                   depth_db=sp.max_inband_depth_db, sgb=1.0 - sp.small_gain_margin,
                   acc_limit=sp.acc_dob_limit if np.isfinite(sp.acc_dob_limit) else np.inf)

    def guard_rows(self) -> np.ndarray:
        """Indices (into ``g``) of the depth-floor rows: always in SLSQP's working set, since
        without them the cost has a ``-inf`` singularity at a zero of ``E_dual`` on the grid."""
        if not np.isfinite(self.depth_db):
            return np.zeros(0, int)
        return 2 * len(self.rej) + 2 * len(self.sg) + np.arange(self.nb)

    def rows(self, fam: Family, th: Theta, x: np.ndarray, y: np.ndarray, *, grad: bool = False
             ) -> tuple[float, np.ndarray] | tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``(J [dB], g)``: the cost and every constraint row (``g >= 0`` is feasible).

        With ``grad=True`` also the exact derivatives with respect to the linear variables
        ``(x, y)``: ``(J, g, dJ, dG)`` with ``dJ`` of shape ``(nx+ny,)`` and ``dG`` of shape
        ``(len(g), nx+ny)``. With ``E = Da Dp / Den``,
        ``d ln E = dDa/Da + dDp/Dp - dDen/Den`` and ``d|u| = Re(conj(u) du)/|u|``.
        """
        phi = fam.cfa_resp(th, self.s)
        psi = fam.cfp_resp(th, self.s)
        cfa = phi @ x
        cfp = psi @ y
        dG = self.Ga - self.Gam
        A = self.A0 + dG * cfa
        Da = 1 - self.Gam * cfa
        Dp = 1 - self.GpmDm * cfp
        Den = A * Dp + (self.Cp + cfp) * self.DB
        r, sg = self.rej, self.sg
        with np.errstate(divide="ignore", invalid="ignore"):
            led = 20 * np.log10(np.abs(Da * Dp / Den))
            imp = led + self.logP3
            P0 = A + self.Cp * self.DB
            Q = self.DB - self.GpmDm * A
            u_p = cfp[sg] * Q[sg] / P0[sg]
            u_a = dG[sg] * cfa[sg] / self.absP3[sg]
        use_att = bool(self.att.size) and np.isfinite(self.acc_limit)
        parts = [(self.rej_lim - imp[r]) / 20, (self.peak_db - led[r]) / 20, self.sgb - np.abs(u_p),
                 self.sgb - np.abs(u_a)]
        use_depth = bool(np.isfinite(self.depth_db))
        if use_depth:
            parts.append((self.depth_db + imp[: self.nb]) / 20)
        if use_att:
            parts.append(self.acc_limit - np.abs(Da[self.att]))
        g = np.concatenate(parts)
        J = float(np.mean(imp[: self.nb]))
        if not np.isfinite(J):
            J = 1e3
        g = np.where(np.isfinite(g), g, -1e3)
        if not grad:
            return J, g
        nx, ny = phi.shape[1], psi.shape[1]
        K = len(self.s)
        dCfa = np.concatenate([phi, np.zeros((K, ny), complex)], axis=1)
        dCfp = np.concatenate([np.zeros((K, nx), complex), psi], axis=1)
        dA = dG[:, None] * dCfa
        dDa = -self.Gam[:, None] * dCfa
        dDp = -self.GpmDm[:, None] * dCfp
        dDen = dA * Dp[:, None] + A[:, None] * dDp + dCfp * self.DB[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            dlogE = dDa / Da[:, None] + dDp / Dp[:, None] - dDen / Den[:, None]
            dled = (20 / _LN10) * np.real(dlogE)

            def dabs(u: np.ndarray, du: np.ndarray) -> np.ndarray:
                au = np.abs(u)
                c = np.where(au > 1e-300, np.conj(u) / np.where(au > 1e-300, au, 1.0), 0.0)
                return np.real(c[:, None] * du)

            dQ = -self.GpmDm[:, None] * dA
            du_p = (dCfp[sg] * (Q[sg] / P0[sg])[:, None]
                    + cfp[sg, None] * (dQ[sg] / P0[sg, None] - (Q[sg] / P0[sg] ** 2)[:, None] * dA[sg]))
            du_a = (dG[sg] / self.absP3[sg])[:, None] * dCfa[sg]
        dparts = [-dled[r] / 20, -dled[r] / 20, -dabs(u_p, du_p), -dabs(u_a, du_a)]
        if use_depth:
            dparts.append(dled[: self.nb] / 20)
        if use_att:
            dparts.append(-dabs(Da[self.att], dDa[self.att]))
        Gm = np.concatenate(dparts)
        Gm = np.where(np.isfinite(Gm), Gm, 0.0)
        dJ = np.mean(dled[: self.nb], axis=0)
        return J, g, np.where(np.isfinite(dJ), dJ, 0.0), Gm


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


def _unpack(v: np.ndarray, nx: int) -> tuple[Theta, np.ndarray, np.ndarray]:
    return Theta(float(np.exp(v[0])), float(np.exp(v[1])), float(np.exp(v[2]))), v[3:3 + nx], v[3 + nx:]


def refine(ctx: TuneContext, st: Stacked, th: Theta, x0: np.ndarray, y0: np.ndarray, *, maxiter: int = 50,
           safety: float = 1e-6, tau: float = 0.15) -> RefineResult:
    """SLSQP on ``v = (log theta, x, y)`` from ``(th, x0, y0)`` (see the module docstring).

    Returns the end point whether or not it is feasible; the caller checks it with
    :func:`dualdob.tuning.problem.evaluate`.
    """
    from scipy.optimize import minimize

    fam = ctx.family
    nx = fam.nx
    bd = ctx.bounds
    keys = ("f_fa_hz", "xi_fa", "T2_s")
    xlo, xhi = fam.x_bounds()
    ylo, yhi = fam.y_bounds()
    lo = np.concatenate([[np.log(bd[k][0]) for k in keys], xlo, ylo])
    hi = np.concatenate([[np.log(bd[k][1]) for k in keys], xhi, yhi])
    v0 = np.clip(np.concatenate([[np.log(th.f_fa_hz), np.log(th.xi_fa), np.log(th.T2_s)], x0, y0]), lo, hi)
    vcache: dict[str, Any] = {"v": None}
    jcache: dict[str, Any] = {"v": None}
    bestf: list[Any] = [np.inf, None]
    nfev = [0]

    def val(v: np.ndarray) -> tuple[float, np.ndarray]:
        if vcache["v"] is None or not np.array_equal(vcache["v"], v):
            J, g = st.rows(fam, *_unpack(v, nx))
            nfev[0] += 1
            vcache["v"], vcache["out"] = v.copy(), (J, g - safety)
            if np.all(g >= safety / 2) and J < bestf[0]:   # best feasible iterate (line searches included)
                bestf[0], bestf[1] = J, np.clip(v, lo, hi)
        return vcache["out"]

    def jac(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # exact in the linear variables, forward differences in log theta
        if jcache["v"] is None or not np.array_equal(jcache["v"], v):
            J, g, dJl, dGl = st.rows(fam, *_unpack(v, nx), grad=True)
            Jg = np.empty(len(v))
            G = np.empty((len(g), len(v)))
            Jg[3:], G[:, 3:] = dJl, dGl
            for i in range(3):
                h = 1e-7
                vi = v.copy()
                vi[i] += h
                Ji, gi = st.rows(fam, *_unpack(vi, nx))
                Jg[i] = (Ji - J) / h
                G[:, i] = (gi - g) / h
            nfev[0] += 4
            jcache["v"], jcache["out"] = v.copy(), (Jg, G)
        return jcache["out"]

    # working set: rows with little slack at the start; rows left out are re-checked at the end
    # and added (then SLSQP is re-run from there) -- SLSQP's cost grows with the number of rows
    v = v0
    W = np.union1d(np.flatnonzero(val(v0)[1] < tau), st.guard_rows())
    nit, msg = 0, ""
    for _ in range(4):
        Wc = W.copy()
        res = minimize(lambda v: val(v)[0], v, jac=lambda v: jac(v)[0], method="SLSQP", bounds=list(zip(lo, hi)),
                       constraints=[{"type": "ineq", "fun": lambda v: val(v)[1][Wc], "jac": lambda v: jac(v)[1][Wc]}],
                       options={"maxiter": maxiter, "ftol": 1e-9})
        nit += int(getattr(res, "nit", 0))
        msg = str(res.message)
        v = np.clip(res.x, lo, hi)
        g = val(v)[1]
        new = np.setdiff1d(np.flatnonzero(g < tau / 3), W)
        if not np.any(g[new] < 0):
            break
        W = np.union1d(W, new)
    if np.min(val(v)[1]) < 0 and bestf[1] is None:
        # still infeasible and no feasible iterate: one restoration pass on every row
        res = minimize(lambda v: val(v)[0], v, jac=lambda v: jac(v)[0], method="SLSQP", bounds=list(zip(lo, hi)),
                       constraints=[{"type": "ineq", "fun": lambda v: val(v)[1], "jac": lambda v: jac(v)[1]}],
                       options={"maxiter": maxiter, "ftol": 1e-9})
        nit += int(getattr(res, "nit", 0))
        msg = str(res.message)
        v = np.clip(res.x, lo, hi)
    J, g = st.rows(fam, *_unpack(v, nx))
    if bestf[1] is not None and (np.min(g) < 0 or bestf[0] < J):
        v = bestf[1]
        J, g = st.rows(fam, *_unpack(v, nx))
    thv, x, y = _unpack(v, nx)
    return RefineResult(thv, np.array(x, float), np.array(y, float), J, float(np.min(g)), nfev[0], nit, msg)
