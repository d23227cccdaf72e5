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
  the wide, FRF and robust-set grids (``m`` the small-gain margin, the robust margin on the
  robust set);
* ``(depth + 20 log10 |E_dual/E_0|_k) / 20`` on the band grid (the in-band depth floor);
* ``limit - |1 - Ga~ Cfa|`` where attainable;
* with ``--max-noise-increase-db``, one row ``1 - var / var_target``: the white-noise LOS
  variance (:class:`dualdob.tuning.problem.NoiseGrid`) against its bound.

All grids are stacked once into flat arrays (:class:`Stacked`), so one evaluation is a few
vector operations on ~1000 complex points (~0.3 ms) and the Jacobian is exact (chain rule
through ``Cfa`` and ``Cfp``, one pass, shared between ``J`` and ``g`` by a one-point cache).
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
    """All grids of a context stacked into flat arrays, with the rows of each kind.

    ``pts[k]`` are the point indices of the rows of kind ``k`` (in-band excess / out-of-band
    tolerance, peak, small gain of Cfp, small gain of Cfa, in-band depth floor,
    ``|1 - Ga~ Cfa|`` where attainable; ``g`` is their
    concatenation in kind order, then the noise row if ``noise_vmax`` is set); the first
    ``nb`` points are the band grid (the cost). :meth:`restrict` keeps a subset of the rows
    and only the points they (and the cost) need.
    """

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
    pts: tuple[np.ndarray, ...]   # point indices of the rows of each kind
    ratio_lim: np.ndarray         # limits of the "ratio" rows [dB]
    sgb_p: np.ndarray             # bounds of the small-gain rows (model/FRF: 1 - margin; robust set: 1 - robust margin)
    sgb_a: np.ndarray
    peak_db: float
    depth_db: float
    acc_limit: float
    Ca: np.ndarray | None = None           # noise row: Ca and Ga/s^2 at every point
    Gas2: np.ndarray | None = None
    noise_pts: np.ndarray | None = None    # its points and weights (3, n), bound [rad^2]
    noise_W: np.ndarray | None = None
    noise_vmax: float | None = None

    @classmethod
    def build(cls, ctx: TuneContext) -> "Stacked":
        sp = ctx.spec
        lo, hi = sp.band_hz
        grids: list[tuple[str, _Grid]] = [("band", ctx.band), ("wide", ctx.wide)]
        if ctx.frf is not None:
            grids.append(("frf", ctx.frf))
        grids += [("robust", g) for g in ctx.robust]
        if ctx.noise is not None:
            grids.append(("noise", ctx.noise.grid))
        cat = lambda f: np.concatenate([f(g) for _, g in grids])  # noqa: E731
        rej, lim, sg, sgb, att = [], [], [], [], []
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
            if name not in ("band", "noise"):
                sg.append(idx)
                sgb.append(np.full(n, 1.0 - (sp.robust_margin if name == "robust" else sp.small_gain_margin)))
            off += n
        nb = len(ctx.band.w)
        noise: dict[str, Any] = {}
        if ctx.noise is not None:
            n_noise = len(ctx.noise.grid.w)
            noise = {"Ca": cat(lambda g: g.Ca), "Gas2": cat(lambda g: g.Ga / (1j * g.w) ** 2),
                     "noise_pts": np.arange(off - n_noise, off), "noise_W": ctx.noise.W,
                     "noise_vmax": ctx.noise.var_target}
        none = np.zeros(0, int)
        rej_, sg_ = np.concatenate(rej), np.concatenate(sg)
        pts = (rej_, rej_, sg_, sg_, np.arange(nb) if np.isfinite(sp.max_inband_depth_db) else none,
               np.concatenate(att) if att else none)
        return cls(s=cat(lambda g: 1j * g.w), Ga=cat(lambda g: g.Ga), Gam=cat(lambda g: g.Gam),
                   GpmDm=cat(lambda g: g.Gpm * g.Dm), Cp=cat(lambda g: g.Cp), DB=cat(lambda g: g.D * g.B),
                   A0=cat(lambda g: g.A0), logP3=cat(lambda g: 20 * np.log10(np.abs(g.P3))),
                   absP3=cat(lambda g: np.abs(g.P3)), nb=nb, pts=pts, ratio_lim=np.concatenate(lim),
                   sgb_p=np.concatenate(sgb), sgb_a=np.concatenate(sgb),
                   peak_db=sp.peak_db, depth_db=sp.max_inband_depth_db,
                   acc_limit=sp.acc_dob_limit if np.isfinite(sp.acc_dob_limit) else np.inf, **noise)

    @property
    def n_rows(self) -> int:
        return int(sum(len(p) for p in self.pts)) + (self.noise_vmax is not None)

    def guard_rows(self) -> np.ndarray:
        """Indices (into ``g``) of the depth-floor rows: always in SLSQP's working set, since
        without them the cost has a ``-inf`` singularity at a zero of ``E_dual`` on the grid."""
        start = sum(len(p) for p in self.pts[:4])
        return start + np.arange(len(self.pts[4]))

    def restrict(self, rows: np.ndarray) -> "Stacked":
        """The rows ``rows`` (indices into ``g``, in ``g``'s order) on only the points they
        and the cost need: ``restrict(W).rows(...)[1]`` equals ``rows(...)[1][W]``."""
        rows = np.unique(rows)
        bounds = np.cumsum([0] + [len(p) for p in self.pts])
        sel = [rows[(rows >= bounds[k]) & (rows < bounds[k + 1])] - bounds[k] for k in range(len(self.pts))]
        keep_noise = self.noise_vmax is not None and bool(np.any(rows == bounds[-1]))
        used = np.union1d(np.arange(self.nb), np.concatenate([self.pts[k][j] for k, j in enumerate(sel)]
                                                             + ([self.noise_pts] if keep_noise else [])))
        local = np.full(len(self.s), -1)
        local[used] = np.arange(len(used))
        take = lambda a: a[used]  # noqa: E731
        noise: dict[str, Any] = {}
        if keep_noise:
            noise = {"Ca": take(self.Ca), "Gas2": take(self.Gas2), "noise_pts": local[self.noise_pts],
                     "noise_W": self.noise_W, "noise_vmax": self.noise_vmax}
        return Stacked(s=take(self.s), Ga=take(self.Ga), Gam=take(self.Gam), GpmDm=take(self.GpmDm), Cp=take(self.Cp),
                       DB=take(self.DB), A0=take(self.A0), logP3=take(self.logP3), absP3=take(self.absP3), nb=self.nb,
                       pts=tuple(local[self.pts[k][j]] for k, j in enumerate(sel)), ratio_lim=self.ratio_lim[sel[0]],
                       sgb_p=self.sgb_p[sel[2]], sgb_a=self.sgb_a[sel[3]], peak_db=self.peak_db,
                       depth_db=self.depth_db, acc_limit=self.acc_limit, **noise)

    def rows(self, fam: Family, th: Theta, x: np.ndarray, y: np.ndarray, *, grad: bool = False
             ) -> tuple[float, np.ndarray] | tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``(J [dB], g)``: the cost and every constraint row (``g >= 0`` is feasible).

        With ``grad=True`` also the exact derivatives with respect to
        ``v = (log f_fa, log xi_fa, log T2, x, y)``: ``(J, g, dJ, dG)`` with ``dJ`` of shape
        ``(3+nx+ny,)`` and ``dG`` of shape ``(len(g), 3+nx+ny)``. Every row depends on ``v``
        only through ``Cfa = phi(theta) x`` and ``Cfp = psi(theta) y``, so each column is the
        same chain rule with ``(dCfa, dCfp)`` = ``(dphi/dlog theta x, dpsi/dlog theta y)``
        (:meth:`Family.resp_dlog`), ``(phi_i, 0)`` or ``(0, psi_j)``. With
        ``E = Da Dp / Den``, ``d ln E = dDa/Da + dDp/Dp - dDen/Den`` and
        ``d|u| = Re(conj(u) du)/|u|``.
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
        pr, pk, pp, pa, pd, pt = self.pts
        with np.errstate(divide="ignore", invalid="ignore"):
            led = 20 * np.log10(np.abs(Da * Dp / Den))
            imp = led + self.logP3
            P0 = A + self.Cp * self.DB
            Q = self.DB - self.GpmDm * A
            u_p = cfp * Q / P0
            u_a = dG * cfa / self.absP3
        parts = [(self.ratio_lim - imp[pr]) / 20, (self.peak_db - led[pk]) / 20, self.sgb_p - np.abs(u_p[pp]),
                 self.sgb_a - np.abs(u_a[pa]), (self.depth_db + imp[pd]) / 20, self.acc_limit - np.abs(Da[pt])]
        if self.noise_vmax is not None:
            q = self.noise_pts
            Na, Nw, Nc = self.Gas2[q] * (self.Ca[q] + cfa[q]) * Dp[q], self.DB[q] * Dp[q], (self.Cp[q] + cfp[q]) * self.DB[q]
            aD2 = np.abs(Den[q]) ** 2
            Wn = self.noise_W
            var = float(np.sum((Wn[0] * np.abs(Na) ** 2 + Wn[1] * np.abs(Nw) ** 2 + Wn[2] * np.abs(Nc) ** 2) / aD2))
            parts.append(np.array([1.0 - var / self.noise_vmax]))
        g = np.concatenate(parts)
        J = float(np.mean(imp[: self.nb]))
        if not np.isfinite(J):
            J = 1e3
        g = np.where(np.isfinite(g), g, -1e3)
        if not grad:
            return J, g
        nx, ny = phi.shape[1], psi.shape[1]
        K = len(self.s)
        dphi, dpsi = fam.resp_dlog(th, self.s)
        dCfa = np.concatenate([(dphi @ x).T, phi, np.zeros((K, ny), complex)], axis=1)
        dCfp = np.concatenate([(dpsi @ y).T, np.zeros((K, nx), complex), psi], axis=1)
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
            du_p = dCfp[pp] * (Q[pp] / P0[pp])[:, None] + cfp[pp, None] * (
                dQ[pp] / P0[pp, None] - (Q[pp] / P0[pp] ** 2)[:, None] * dA[pp])
            du_a = (dG[pa] / self.absP3[pa])[:, None] * dCfa[pa]
        dparts = [-dled[pr] / 20, -dled[pk] / 20, -dabs(u_p[pp], du_p), -dabs(u_a[pa], du_a), dled[pd] / 20,
                  -dabs(Da[pt], dDa[pt])]
        if self.noise_vmax is not None:
            # d var = sum_k [sum_i W_i 2 Re(conj(N_i) dN_i) - var_k 2 Re(conj(Den) dDen)] / |Den|^2
            def dsq(u: np.ndarray, du: np.ndarray) -> np.ndarray:
                return 2 * np.real(np.conj(u)[:, None] * du)

            dNa = self.Gas2[q, None] * (dCfa[q] * Dp[q, None] + (self.Ca[q] + cfa[q])[:, None] * dDp[q])
            dNw = self.DB[q, None] * dDp[q]
            dNc = dCfp[q] * self.DB[q, None]
            vk = (Wn[0] * np.abs(Na) ** 2 + Wn[1] * np.abs(Nw) ** 2 + Wn[2] * np.abs(Nc) ** 2) / aD2
            dnum = Wn[0][:, None] * dsq(Na, dNa) + Wn[1][:, None] * dsq(Nw, dNw) + Wn[2][:, None] * dsq(Nc, dNc)
            dvar = np.sum((dnum - vk[:, None] * dsq(Den[q], dDen[q])) / aD2[:, None], axis=0)
            dparts.append(-dvar[None, :] / self.noise_vmax)
        Gm = np.concatenate(dparts)
        Gm = np.where(np.isfinite(Gm), Gm, 0.0)
        dJ = np.mean(dled[: self.nb], axis=0)
        return J, g, np.where(np.isfinite(dJ), dJ, 0.0), Gm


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


def _unpack(v: np.ndarray, nx: int) -> tuple[Theta, np.ndarray, np.ndarray]:
    return Theta(float(np.exp(v[0])), float(np.exp(v[1])), float(np.exp(v[2]))), v[3:3 + nx], v[3 + nx:]


def refine(ctx: TuneContext, st: Stacked, th: Theta, x0: np.ndarray, y0: np.ndarray, *, maxiter: int = 50,
           total_iter: int = 60, safety: float = 1e-6, tau: float = 0.15) -> RefineResult:
    """SLSQP on ``v = (log theta, x, y)`` from ``(th, x0, y0)`` (see the module docstring).

    At most ``maxiter`` SLSQP iterations per round and ``total_iter`` over all rounds (a
    count, so the work per start is bounded the same way on every machine).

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
    nfev = [0]

    def full(v: np.ndarray) -> tuple[float, np.ndarray]:
        nfev[0] += 1
        return st.rows(fam, *_unpack(v, nx))

    def slsqp(sub: Stacked, v: np.ndarray, outside: np.ndarray | None = None, iters: int = maxiter
              ) -> tuple[Any, tuple[float, np.ndarray | None]]:
        """SLSQP on the rows of ``sub``; also returns the best iterate feasible on them
        (line-search points included). With ``outside`` (rows of ``st`` not in ``sub``),
        every iterate is checked on them too, and the run stops at the first iterate that
        violates one (iterating further on a working set that misses a violated row only
        wanders through infeasible points)."""
        vcache: dict[str, Any] = {"v": None}
        jcache: dict[str, Any] = {"v": None}
        best: list[Any] = [np.inf, None]

        def val(v: np.ndarray) -> tuple[float, np.ndarray]:
            if vcache["v"] is None or not np.array_equal(vcache["v"], v):
                J, g = sub.rows(fam, *_unpack(v, nx))
                nfev[0] += 1
                vcache["v"], vcache["out"] = v.copy(), (J, g - safety)
                if np.all(g >= safety / 2) and J < best[0]:
                    best[0], best[1] = J, np.clip(v, lo, hi)
            return vcache["out"]

        def jac(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            # exact (analytic) in every coordinate, see Stacked.rows
            if jcache["v"] is None or not np.array_equal(jcache["v"], v):
                _, _, Jg, G = sub.rows(fam, *_unpack(v, nx), grad=True)
                nfev[0] += 1
                jcache["v"], jcache["out"] = v.copy(), (Jg, G)
            return jcache["out"]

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
            res = _Stopped(state["x"], state["last_ok"], state["nit"], "stopped: a row outside the working set is violated")
        return res, (best[0], best[1])

    # working set: rows with little slack at the start (and the depth guards); SLSQP sees only
    # them, evaluated on only the points they need (Stacked.restrict). Every round ends with all
    # rows checked; a violated row outside the set joins it and SLSQP is re-run from there.
    v = v0
    W = np.union1d(np.flatnonzero(full(v0)[1] < tau), st.guard_rows())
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
    thv, x, y = _unpack(v, nx)
    return RefineResult(thv, np.array(x, float), np.array(y, float), J, float(np.min(g)), nfev[0], nit, msg)
