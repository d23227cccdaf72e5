r"""Solving the tuning problem: cone programs (cvxpy + Clarabel) inside an outer search.

Inner problem (fixed ``theta``): block-coordinate majorisation-minimisation.

* Cost. ``J = mean_k 20 log10 |E_k|`` (``E_0`` is fixed, so minimising ``mean log |E_dual|``
  is the same). ``log`` is concave, so at the current point ``E_k^p``
  ``log |E|^2 <= log |E^p|^2 + |E|^2/|E^p|^2 - 1`` (tangent majoriser). For one block
  ``z`` (``x`` with ``y`` fixed, or ``y`` with ``x`` fixed) ``E_dual = N(z)/M(z)`` with ``N``,
  ``M`` affine, and ``|M|^2 >= 2 Re(M conj(M^p)) - |M^p|^2 =: l(z)`` (Karimi et al.'s
  convex-concave step). Hence ``|E|^2 <= |N|^2 / l``, a quadratic-over-linear function
  (a rotated second-order cone), tight at ``z^p``. Minimising
  ``sum_k |N_k|^2 / (l_k |E_k^p|^2)`` therefore never increases ``J``.
* Constraints ``|N| <= b |M|`` become ``|N| <= b Re(M conj M^p)/|M^p|``: second-order cones
  inside the true feasible set. Every iterate is feasible for the true constraints and ``J``
  decreases monotonically; a fixed point satisfies the first-order (KKT) conditions of the
  true block problem because the majorisers match values and gradients there.

Each block problem is compiled once per run and working-set size (cvxpy ``Parameter`` s,
DPP; :func:`_block_step`) and re-solved with new parameter values across the MM iterations
and the candidate points.

Outer search over ``theta = (f_fa, xi_fa, T2)``: a vectorised screening of the paper family
on a coarse grid (numpy, :func:`screen_paper_family`), then a multi-start SLSQP refinement
of the whole parametric problem (:mod:`dualdob.tuning.search`); the cone programs polish and
certify the best refined point (:func:`tune`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from dualdob.errors import SpecificationError, UnstableDesignError
from dualdob.platform import Design, Platform

from .families import Family, FixedOrderFamily, PaperFamily, Theta, THETA_BOUNDS
from .loops import LoopBlocks
from .problem import AffineRows, Evaluation, TuneContext, TuneSpec, block_rows, evaluate

__all__ = ["BlockSolver", "InnerResult", "TuneResult", "solve_inner", "tune", "check_stability",
           "screen_paper_family", "kkt_report"]


# --------------------------------------------------------------------------- stability seam
def check_stability(platform: Platform, design: Design, *, continuous: bool = True) -> tuple[bool, dict[str, Any]]:
    """Nominal stability of ``design`` on ``platform``: the exact multi-rate discrete loop (the seam).

    The verdict is :func:`dualdob.sim.multirate_stability` (spectral radius of the one-frame
    monodromy matrix of the loop the simulator and the firmware run: 5 kHz fast loops, 100 Hz
    CCD with its latency, discrete filters). The continuous-time check with Padé delays
    (:func:`dualdob.tuning.closedloop.continuous_stability`) is kept in ``detail["continuous"]``
    for comparison (``continuous=False`` skips it, e.g. in Monte-Carlo loops).

    Returns
    -------
    (stable, detail)
        ``stable`` is the multi-rate verdict; ``detail`` holds ``method``, ``spectral_radius``
        [1 per CCD frame], ``n_states`` and, if computed, ``continuous`` =
        ``{stable, method, max_real_part [rad/s]}``. A design whose discrete loop cannot be
        built (discretisation error) is reported unstable, with the reason in ``method``.
    """
    from dualdob.sim import multirate_stability

    try:
        mr = multirate_stability(platform, design)
    except (IndexError, ValueError, ZeroDivisionError, np.linalg.LinAlgError) as exc:
        # the discrete loop cannot be built (e.g. the discretisation's section pairing fails):
        # the firmware could not run this design either, so it is refused, saying why
        return False, {"stable": False, "method": f"multirate: the discrete loop could not be built ({type(exc).__name__}: "
                       f"{exc})", "spectral_radius": float("nan"), "n_states": 0}
    detail: dict[str, Any] = {"stable": bool(mr.stable), "method": "multirate: " + mr.method,
                              "spectral_radius": float(mr.spectral_radius), "n_states": int(mr.n_states)}
    if continuous:
        from .closedloop import continuous_stability

        rep = continuous_stability(LoopBlocks.from_platform(platform, design))
        detail["continuous"] = {"stable": bool(rep.stable), "method": rep.method,
                                "max_real_part": float(rep.max_real_part)}
    return bool(mr.stable), detail


def _exact_check(platform: Platform, design: Design) -> tuple[bool, dict[str, Any]]:
    """The tuner's default check: the exact multi-rate verdict only. The continuous Padé
    verdict (python-control, about 1.3 s of imports) is left to ``dualdob analyze``."""
    return check_stability(platform, design, continuous=False)


# --------------------------------------------------------------------------- cone program
class BlockSolver:
    """One compiled block problem (``n`` variables, ``K`` cost rows, ``R`` constraint rows).

    ``solve`` sets the Parameters and re-solves with Clarabel; the problem is DPP, so cvxpy
    reuses its canonicalisation.
    """

    def __init__(self, n: int, K: int, R: int) -> None:
        import cvxpy as cp

        self.cp = cp
        self.n, self.K, self.R = n, K, R
        z = cp.Variable(n, name="z")
        r = cp.Variable(K, name="r")
        P = cp.Parameter
        self.p = {
            "on_r": P(K), "on_i": P(K), "oN_r": P((K, n)), "oN_i": P((K, n)), "ol0": P(K), "olz": P((K, n)),
            "cn_r": P(R), "cn_i": P(R), "cN_r": P((R, n)), "cN_i": P((R, n)), "cl0": P(R), "clz": P((R, n)),
            "zlo": P(n), "zhi": P(n),
        }
        p = self.p
        Nr = p["on_r"] + p["oN_r"] @ z
        Ni = p["on_i"] + p["oN_i"] @ z
        lam = p["ol0"] + p["olz"] @ z
        cone_obj = cp.SOC(r + lam, cp.vstack([2 * Nr, 2 * Ni, r - lam]), axis=0)
        cr = p["cn_r"] + p["cN_r"] @ z
        ci = p["cn_i"] + p["cN_i"] @ z
        cl = p["cl0"] + p["clz"] @ z
        self.cone_rows = cp.SOC(cl, cp.vstack([cr, ci]), axis=0)
        self.box_lo = z >= p["zlo"]
        self.box_hi = z <= p["zhi"]
        self.problem = cp.Problem(cp.Minimize(cp.sum(r) / K), [cone_obj, self.cone_rows, self.box_lo, self.box_hi])
        self.z, self.r = z, r
        self.is_dpp = self.problem.is_dpp()
        assert self.is_dpp, "block problem must be DPP"

    def solve(self, values: dict[str, np.ndarray]) -> dict[str, Any]:
        for k, v in values.items():
            self.p[k].value = v
        cp = self.cp
        t0 = time.perf_counter()
        import warnings

        status = "unsolved"
        # an inaccurate or failed solve is not hidden: its status is returned and checked by the
        # caller. Near an MM fixed point (optimal value 1: no step improves the majoriser) Clarabel
        # can stop with InsufficientProgress at a gap of ~1e-4; a larger static regularisation, no
        # equilibration, or looser tolerances with more iterations are tried in turn
        for opts in ({}, {"static_regularization_constant": 1e-7}, {"equilibrate_enable": False},
                     {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7, "max_iter": 400}):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)
                    self.problem.solve(solver=cp.CLARABEL, **opts)
                status = self.problem.status
                break
            except cp.error.SolverError as exc:
                status = f"solver_error: {exc}"
        dt = time.perf_counter() - t0
        st = self.problem.solver_stats
        out = {"status": status, "time_s": dt, "iterations": getattr(st, "num_iters", None),
               "z": None if self.z.value is None else np.array(self.z.value, float),
               "objective": self.problem.value}
        if status in ("optimal", "optimal_inaccurate") and self.cone_rows.dual_value is not None:
            dv = self.cone_rows.dual_value
            out["row_duals"] = np.asarray(dv[0] if isinstance(dv, (list, tuple)) else dv, float).ravel()[: self.R]
            out["box_duals"] = (np.asarray(self.box_lo.dual_value, float), np.asarray(self.box_hi.dual_value, float))
        return out


_SOLVERS: dict[tuple[int, int, int], BlockSolver] = {}


def _solver(n: int, K: int, R: int) -> BlockSolver:
    key = (n, K, R)
    if key not in _SOLVERS:
        _SOLVERS[key] = BlockSolver(n, K, R)
    return _SOLVERS[key]


def _params(obj: tuple, rows: AffineRows, zp: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> dict[str, np.ndarray]:
    """Normalised parameter values of a block problem linearised at ``zp``."""
    N0, Nz, M0, Mz = obj
    Np, Mp = N0 + Nz @ zp, M0 + Mz @ zp
    Ep = np.abs(Np / Mp)
    sc = 1.0 / (np.maximum(Ep, 1e-300) * np.abs(Mp))         # N~ = N / (|E^p| |M^p|)
    # lambda = 2 Re(M conj Mp)/|Mp|^2 - 1
    cm = np.conj(Mp) / np.abs(Mp) ** 2
    ol0 = 2 * np.real(M0 * cm) - 1.0
    olz = 2 * np.real(Mz * cm[:, None])
    # rows: |N / (b |Mp_r|)| <= Re(M conj Mp_r) / |Mp_r|^2
    Mpr = rows.M0 + rows.Mz @ zp
    cmr = np.conj(Mpr) / np.abs(Mpr) ** 2
    nsc = 1.0 / (rows.b * np.abs(Mpr))
    return {
        "on_r": np.real(N0 * sc), "on_i": np.imag(N0 * sc),
        "oN_r": np.real(Nz * sc[:, None]), "oN_i": np.imag(Nz * sc[:, None]),
        "ol0": ol0, "olz": olz,
        "cn_r": np.real(rows.N0 * nsc), "cn_i": np.imag(rows.N0 * nsc),
        "cN_r": np.real(rows.Nz * nsc[:, None]), "cN_i": np.imag(rows.Nz * nsc[:, None]),
        "cl0": np.real(rows.M0 * cmr), "clz": np.real(rows.Mz * cmr[:, None]),
        "zlo": lo, "zhi": hi,
    }


# --------------------------------------------------------------------------- inner problem
@dataclass
class InnerResult:
    """Result of the inner (fixed-theta) problem."""

    theta: Theta
    x: np.ndarray
    y: np.ndarray
    evaluation: Evaluation
    status: str
    iterations: int
    solver_iterations: int
    solve_time_s: float
    history_db: list[float]
    last: dict[str, Any] = field(default_factory=dict)

    @property
    def cost_db(self) -> float:
        return self.evaluation.cost_db


class InfeasibleBlock(Exception):
    def __init__(self, status: str, which: str) -> None:
        super().__init__(status)
        self.status, self.which = status, which


#: Rows of every compiled block problem: the working set is the ``ROW_CAP`` rows nearest their
#: bounds (a power-of-two multiple of it if more rows are within :data:`WS_RATIO`).
ROW_CAP = 320
#: Every row with ``|N| / (b |M|)`` at least this at the linearisation point (within 3 dB of
#: its bound) is in the working set, and so is every row the step would violate.
WS_RATIO = 10 ** (-3 / 20)


def _row_ratio(rows: AffineRows, z: np.ndarray) -> np.ndarray:
    """``|N(z)| / (b |M(z)|)`` of every row (``<= 1`` is feasible)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.abs(rows.N0 + rows.Nz @ z) / (rows.b * np.abs(rows.M0 + rows.Mz @ z))
    return np.where(np.isfinite(q), q, np.inf)


def _row_ratio_convex(rows: AffineRows, z: np.ndarray, zp: np.ndarray) -> np.ndarray:
    """The same ratio for the rows' convex restriction at ``zp`` (what a cone program
    imposes): ``|N(z)| / (b Re(M(z) conj M(zp)) / |M(zp)|)``, ``inf`` where that bound is <= 0."""
    Mp = rows.M0 + rows.Mz @ zp
    lin = np.real((rows.M0 + rows.Mz @ z) * np.conj(Mp)) / np.abs(Mp)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.abs(rows.N0 + rows.Nz @ z) / (rows.b * lin)
    return np.where(np.isfinite(q) & (lin > 0), q, np.inf)


def _take(rows: AffineRows, idx: np.ndarray) -> AffineRows:
    return AffineRows(rows.N0[idx], rows.Nz[idx], rows.M0[idx], rows.Mz[idx], rows.b[idx], rows.group[idx],
                      rows.f_hz[idx])


def _padded(vals: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """Parameter values padded to ``n`` variables: a padded variable appears in no row and no
    cost term (its box is ``[-1, 1]``). (Rows are never padded: a constant cone row such as
    ``|0| <= 1`` made Clarabel stop with InsufficientProgress.)"""
    out = {}
    for k, v in vals.items():
        if k in ("zlo", "zhi"):
            v = np.concatenate([v, np.full(n - len(v), -1.0 if k == "zlo" else 1.0)])
        elif v.ndim == 2 and v.shape[1] < n:
            v = np.concatenate([v, np.zeros((v.shape[0], n - v.shape[1]))], axis=1)
        out[k] = v
    return out


def _working_set(q: np.ndarray, must: np.ndarray | None = None) -> np.ndarray:
    """The rows nearest their bounds (largest ``q``): all with ``q >= WS_RATIO`` and those in
    ``must``, topped up to ``ROW_CAP`` (or a power-of-two multiple of it), sorted."""
    near = q >= WS_RATIO
    if must is not None:
        near[must] = True
    cap = min(ROW_CAP, len(q))
    while cap < near.sum():
        cap = min(2 * cap, len(q))
    order = np.argsort(-np.where(near, np.inf, q), kind="stable")
    return np.sort(order[:cap])


def _block_step(ctx: TuneContext, th: Theta, which: str, x: np.ndarray, y: np.ndarray,
                radius: float | None = None) -> dict[str, Any]:
    """One cone program of block ``which`` ("x", "y" or the joint "xy") linearised at ``(x, y)``.

    Working set: only the rows within :data:`WS_RATIO` of their bound at the linearisation point
    enter the cone program (every row is affine in the block variable, so its exact value at the
    step is cheap); a row outside the set that the step would violate is added and the program
    re-solved. Left-out rows satisfy their convex restriction at the answer (that is what is
    checked), inactive ones with zero multipliers, so the answer solves the full program.
    All blocks share one compiled shape per working-set size (``nx + ny`` variables,
    :data:`ROW_CAP` rows or a power-of-two multiple): cvxpy canonicalises once per run.
    """
    fam = ctx.family
    obj, rows = block_rows(ctx, th, which, x, y)
    if which == "xy":
        zp = np.concatenate([x, y])
        lo = np.concatenate([fam.x_bounds()[0], fam.y_bounds()[0]])
        hi = np.concatenate([fam.x_bounds()[1], fam.y_bounds()[1]])
    else:
        zp = x if which == "x" else y
        lo, hi = fam.x_bounds() if which == "x" else fam.y_bounds()
    if radius is not None:  # trust region of the joint (linearised) step
        r = radius * np.maximum(np.abs(zp), 0.05)
        lo, hi = np.maximum(lo, zp - r), np.minimum(hi, zp + r)
    q0 = _row_ratio(rows, zp)
    ws = _working_set(q0)
    n = fam.nx + fam.ny
    out: dict[str, Any] = {}
    for _ in range(4):
        sub = _take(rows, ws)
        solver = _solver(n, len(obj[0]), len(ws))
        out = solver.solve(_padded(_params(obj, sub, zp, lo, hi), n))
        out["rows"] = sub
        if out["z"] is not None:
            out["z"] = out["z"][: len(zp)]
        if out["status"] not in ("optimal", "optimal_inaccurate") or out["z"] is None:
            break
        # a row outside the working set whose convex restriction the step violates (1e-9
        # relative slack) joins it: then the reduced program is the full one at the answer
        q = _row_ratio_convex(rows, out["z"], zp)
        new = np.setdiff1d(np.flatnonzero(q > 1.0 + 1e-9), ws)
        if not new.size:
            break
        ws = _working_set(np.maximum(q0, q), np.union1d(ws, new))
    out["which"] = which
    out["working_set"] = int(len(ws))
    out["rows_total"] = int(len(rows.b))
    return out


def solve_inner(ctx: TuneContext, th: Theta, x0: np.ndarray, y0: np.ndarray, *, max_iter: int = 12,
                tol_db: float = 1e-4, joint: bool = True) -> InnerResult:
    """Block-coordinate MM from a feasible ``(x0, y0)`` at fixed ``theta``.

    Raises
    ------
    InfeasibleBlock
        A cone program came back infeasible or with a non-optimal status.
    """
    x, y = np.array(x0, float), np.array(y0, float)
    ev = evaluate(ctx, th, x, y)
    hist = [ev.cost_db]
    nsolv = 0
    ttot = 0.0
    status = "optimal"
    last: dict[str, Any] = {}
    it = 0
    for it in range(1, max_iter + 1):
        for which in ("x", "y"):
            out = _block_step(ctx, th, which, x, y)
            ttot += out["time_s"]
            nsolv += out["iterations"] or 0
            if out["status"] not in ("optimal", "optimal_inaccurate"):
                if it == 1 and which == "x" or "infeasible" in str(out["status"]):
                    raise InfeasibleBlock(out["status"], which)
                # a later solver failure: keep the last verified point and say so
                status = f"stopped: {which}-block {out['status']}"
                last[which] = out
                break
            if out["status"] == "optimal_inaccurate":
                status = "optimal_inaccurate"
            z = out["z"]
            xn, yn = (z, y) if which == "x" else (x, z)
            evn = evaluate(ctx, th, xn, yn)
            # MM is monotone; accept only non-increasing, feasible steps (guards solver tolerance)
            if evn.cost_db <= ev.cost_db + 1e-9 and evn.violation <= max(ev.violation, 1e-6):
                x, y, ev = xn, yn, evn
            last[which] = out
        if not status.startswith("stopped") and joint:
            # joint (x, y) trust-region step: escapes the corners where a constraint couples
            # the blocks and neither block alone can move
            rad = 0.3
            for _ in range(2):
                out = _block_step(ctx, th, "xy", x, y, radius=rad)
                ttot += out["time_s"]
                nsolv += out["iterations"] or 0
                if out["status"] in ("optimal", "optimal_inaccurate") and out["z"] is not None:
                    z = out["z"]
                    xn, yn = z[:len(x)], z[len(x):]
                    evn = evaluate(ctx, th, xn, yn)
                    if evn.feasible and evn.cost_db < ev.cost_db - 1e-7:
                        x, y, ev = xn, yn, evn
                        last["xy"] = out
                        break
                rad /= 6
        hist.append(ev.cost_db)
        if status.startswith("stopped") or hist[-2] - hist[-1] < tol_db:
            break
    return InnerResult(th, x, y, ev, status, it, nsolv, ttot, hist, last)


# --------------------------------------------------------------------------- screening
def screen_paper_family(ctx: TuneContext, n_f: int = 14, n_xi: int = 7, n_T2: int = 10,
                        n_lin: int = 12, keep: int = 6) -> list[tuple[float, Theta, np.ndarray, np.ndarray]]:
    """Joint screening of the paper family on a coarse grid, best distinct candidates first.

    Nominally (``Ga = Ga~`` up to the half-sample hold) ``Den`` does not depend on ``Cfa``, so
    ``20 log10 |E_dual/E_0| = 20 log10 |Da| + 20 log10 |Dp/(Den E_0)|``: a sum of a Cfa part
    (grid over ``f_fa, xi_fa, Kfa``) and a Cfp part (grid over ``T2, 1 - Kp``). The band cost
    of every pair is then a sum of two means, and the pointwise rejection bounds are checked
    for every pair by broadcasting. The small-gain and ``|1 - Ga~ Cfa|`` rows separate too.
    The survivors are re-evaluated exactly (:func:`evaluate`) before the cone programs.
    """
    fam = ctx.family
    pf = fam if isinstance(fam, PaperFamily) else PaperFamily(ctx.blocks.Ga_model)
    sp = ctx.spec
    bd = ctx.bounds or THETA_BOUNDS
    fb, xb, tb = bd["f_fa_hz"], bd["xi_fa"], bd["T2_s"]
    fs = np.geomspace(max(fb[0], 2.0), fb[1], n_f)
    xis = np.geomspace(max(xb[0], 0.15), xb[1], n_xi)
    T2s = np.geomspace(tb[0], min(tb[1], 0.15), n_T2)
    xl = np.concatenate([[0.0], np.geomspace(0.03, 4.0, n_lin)])
    yl = np.concatenate([[0.0], np.linspace(0.08, 1.0, n_lin)])
    lo, hi = sp.band_hz
    gs = [ctx.band, ctx.wide]
    f_all = np.concatenate([g.w for g in gs]) / (2 * np.pi)
    inb = (f_all >= lo * (1 - 1e-12)) & (f_all <= hi * (1 + 1e-12))
    nb = len(ctx.band.w)
    lim_ratio = np.where(inb, sp.max_inband_excess_db, sp.out_band_tol_db)
    logP3 = np.concatenate([20 * np.log10(np.abs(g.P3)) for g in gs])
    lim_dual = np.minimum(lim_ratio, sp.peak_db + logP3)     # 20log10|Da| + 20log10|H/E0| <= lim_dual
    sgb = 1.0 - sp.small_gain_margin
    # Cfa candidates
    LA, CA, TA = [], [], []
    for f in fs:
        for xi in xis:
            th = Theta(float(f), float(xi), 0.02)
            da = np.concatenate([1 - g.Gam[:, None] * (pf.cfa_resp(th, 1j * g.w) @ xl[None, :]) for g in gs])  # (K, m)
            ok = np.ones(len(xl), bool)
            if np.isfinite(sp.acc_dob_limit):
                from .problem import _attainable
                att = np.concatenate([_attainable(g, sp) for g in gs])
                if att.any():
                    ok &= np.max(np.abs(da[att]), axis=0) <= sp.acc_dob_limit
            l = 20 * np.log10(np.abs(da)).T                      # (m, K)
            for j in np.nonzero(ok)[0]:
                LA.append(l[j]); CA.append(float(l[j][:nb].mean())); TA.append((float(f), float(xi), xl[j]))
    # Cfp candidates (A ~ A0)
    LH, CH, TH = [], [], []
    for T2 in T2s:
        th = Theta(20.0, 1.0, float(T2))
        hs, sg = [], []
        for g in gs:
            cfp = pf.cfp_resp(th, 1j * g.w) @ yl[None, :]
            Dp = 1 - (g.Gpm * g.Dm)[:, None] * cfp
            DB = (g.D * g.B)[:, None]
            Den = g.A0[:, None] * Dp + (g.Cp[:, None] + cfp) * DB
            hs.append(Dp / Den * g.P3[:, None])
            P0 = (g.A0 + g.Cp * g.D * g.B)[:, None]
            sg.append(np.abs(cfp) * np.abs(DB - (g.Gpm * g.Dm * g.A0)[:, None]) / np.abs(P0))
        h = 20 * np.log10(np.abs(np.concatenate(hs))).T
        ok = np.max(np.concatenate(sg), axis=0) <= sgb
        for j in np.nonzero(ok)[0]:
            LH.append(h[j]); CH.append(float(h[j][:nb].mean())); TH.append((float(T2), yl[j]))
    LA_, LH_ = np.array(LA), np.array(LH)
    CA_, CH_ = np.array(CA), np.array(CH)
    TA_idx, TH_idx = np.arange(len(LA_)), np.arange(len(LH_))
    if len(LA_) and len(LH_):
        # exact pruning: a Cfa candidate with LA + min_h LH above the bound somewhere has no
        # feasible partner (and likewise for Cfp); the in-band depth floor prunes the other way
        lim_depth = -sp.max_inband_depth_db if np.isfinite(sp.max_inband_depth_db) else -np.inf
        okA = np.all(LA_ + LH_.min(axis=0) <= lim_dual, axis=1) & np.all(LA_[:, :nb] + LH_[:, :nb].max(axis=0) >= lim_depth, axis=1)
        okH = np.all(LH_ + LA_.min(axis=0) <= lim_dual, axis=1) & np.all(LH_[:, :nb] + LA_[:, :nb].max(axis=0) >= lim_depth, axis=1)
        TA_idx, TH_idx = np.flatnonzero(okA), np.flatnonzero(okH)
        LA_, CA_, LH_, CH_ = LA_[okA], CA_[okA], LH_[okH], CH_[okH]
    # pair feasibility by broadcasting, in chunks of Cfa candidates
    # (float32: a screening; the survivors are re-evaluated exactly)
    best: list[tuple[float, int, int]] = []
    LA32, LHs32, LHb32 = LA_.astype(np.float32), (LH_ - lim_dual).astype(np.float32), LH_[:, :nb].astype(np.float32)
    for i0 in range(0, len(LA_), 64):
        blk = LA32[i0:i0 + 64]
        viol = np.max(blk[:, None, :] + LHs32[None, :, :], axis=2)  # (a, h)
        if np.isfinite(sp.max_inband_depth_db):
            tot = np.min(blk[:, None, :nb] + LHb32[None, :, :], axis=2)
            viol = np.maximum(viol, -sp.max_inband_depth_db - tot)
        cost = CA_[i0:i0 + 64, None] + CH_[None, :]
        cost = np.where(viol <= 0, cost, np.inf)
        flat = np.argsort(cost, axis=None)[:keep * 8]
        for q in flat:
            ia, ih = np.unravel_index(q, cost.shape)
            if np.isfinite(cost[ia, ih]):
                best.append((float(cost[ia, ih]), i0 + int(ia), int(ih)))
    best.sort()
    out, seen = [], set()
    for c, ia, ih in best:
        f, xi, xa = TA[TA_idx[ia]]
        T2, ya = TH[TH_idx[ih]]
        key = (f, xi, T2)
        if key in seen:
            continue
        seen.add(key)
        out.append((c, Theta(f, xi, T2), np.array([xa]), np.array([ya])))
        if len(out) >= keep:
            break
    return out


# --------------------------------------------------------------------------- outer search
@dataclass
class TuneResult:
    """Everything ``dualdob tune`` reports.

    Attributes
    ----------
    theta, x, y : the solution
    design : Design
    evaluation : Evaluation (exact cost and constraint values)
    inner : InnerResult of the solution
    outer_evaluations : int
        Number of inner (cone-program) solves in the outer search.
    active : list of dict
        Active constraint rows of the final cone programs (positive dual value).
    kkt : dict
        Optimality checks (see :func:`kkt_report`).
    stability : dict
    time_s : float
    """

    theta: Theta
    x: np.ndarray
    y: np.ndarray
    family: Family
    design: Design
    evaluation: Evaluation
    inner: InnerResult
    outer_evaluations: int
    active: list[dict[str, Any]]
    kkt: dict[str, Any]
    stability: dict[str, Any]
    time_s: float
    search_log: list[dict[str, Any]] = field(default_factory=list)


def _zero_start(fam: Family) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(fam.nx), np.zeros(fam.ny)


def _embed(fam: Family, th: Theta, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(fam, FixedOrderFamily) and len(x) == 1:
        return fam.from_paper_coeffs(th, x, y)
    return x, y


def _inner_safe(ctx: TuneContext, th: Theta, x0: np.ndarray, y0: np.ndarray, **kw: Any) -> InnerResult | None:
    try:
        return solve_inner(ctx, th, x0, y0, **kw)
    except InfeasibleBlock:
        return None


def _diagnose(ctx: TuneContext) -> str:
    """Name the binding constraint of an infeasible specification and what to relax."""
    sp = ctx.spec
    z = _zero_start(ctx.family)
    th = Theta(40.0, 1.0, 0.02)
    ev = evaluate(ctx, th, *z)
    hints = {
        "in-band excess [dB]": "--max-inband-excess-db",
        "in-band depth [dB]": "--max-inband-depth-db",
        "out-of-band tolerance [dB]": "--out-band-tol-db",
        "peak |E_dual| [dB]": "--peak-db",
        "|1 - Ga~ Cfa| where attainable": "--acc-dob-limit",
        "small gain Cfp (model)": "--small-gain-margin", "small gain Cfa (model)": "--small-gain-margin",
        "small gain Cfp (FRF)": "--small-gain-margin", "small gain Cfa (FRF)": "--small-gain-margin",
        "LOS noise increase [dB]": "--max-noise-increase-db",
        "small gain Cfp (robust set)": "--robust-margin or the --robust-* set",
        "small gain Cfa (robust set)": "--robust-margin or the --robust-* set",
    }
    worst = min(((k, v) for k, v in ev.values.items() if v.get("margin") is not None), key=lambda kv: kv[1]["margin"])
    k, v = worst
    if v["margin"] < 0:
        where = f" at {v['freq_hz']:.3g} Hz" if v.get("freq_hz") is not None else ""
        return (f"infeasible specification: even without observers (three loops) the constraint '{k}' is "
                f"{v['value']:.3g} > {v['limit']:.3g}{where}; relax {hints.get(k, 'it')}")
    del sp
    return "infeasible specification: no member of the family satisfies every constraint; relax " \
           "--max-inband-excess-db or --acc-dob-limit"


def tune(ctx: TuneContext, *, platform: Platform, design_models: dict[str, Any], budget_s: float = 60.0,
         max_inner: int | None = 4,
         check: Callable[[Platform, Design], tuple[bool, dict[str, Any]]] | None = None,
         starts_extra: list[tuple[str, Theta, np.ndarray, np.ndarray]] | None = None,
         polish_iter: int = 1) -> TuneResult:
    """Screen, solve and refine; check the solution; return it.

    BLAS runs single-threaded meanwhile (``threadpoolctl``): every matrix here is small, so
    threads only cost time (3x on a 2-core machine with one core busy), and a threaded dot
    product sums in a machine-dependent order, which made runs switch local optimum. With one
    thread the same inputs give the same design.

    Parameters
    ----------
    ctx : TuneContext
    platform : Platform
        The platform with the nominal models in place (for the stability check).
    design_models : dict
        ``Ga_model``, ``Gp_model``, ``model_delay_s`` put into the returned :class:`Design`.
    budget_s : float
        Wall-clock budget [s]: no new local refinement is started after it (at least one runs).
    max_inner : int, optional
        At most this many local refinements (multi-start; deterministic runs).
    check : callable, optional
        Stability check (default :func:`check_stability`).
    starts_extra : list of (name, Theta, x, y), optional
        Further starts of the local refinement (paper-family or family coordinates), tried
        right after the best screened point.
    polish_iter : int
        MM iterations (x block, y block, joint step) of the final cone-program polish.

    Raises
    ------
    SpecificationError
        No feasible design (message names the binding constraint and what to relax).
    UnstableDesignError
        The optimised design is nominally unstable.
    """
    # every library whose BLAS the tuner calls is loaded first: threadpoolctl limits only the
    # BLAS libraries already loaded (numpy's, scipy's (SLSQP) and cvxpy's solvers' are three)
    import cvxpy  # noqa: F401
    import scipy.optimize  # noqa: F401
    from threadpoolctl import threadpool_limits

    # compiled cone programs are not reused across calls: reusing those of an earlier call
    # changed the answer in the last bits (measured: -15.5575121797 vs -15.5575121785 dB at
    # order 5), which a multi-modal search can amplify; a fresh cache makes a call's result
    # independent of what ran before it (about 0.1 s of compiling per call)
    _SOLVERS.clear()
    with threadpool_limits(limits=1, user_api="blas"):
        res = _tune(ctx, platform=platform, design_models=design_models, deadline=time.perf_counter() + budget_s,
                    max_inner=max_inner, check=check, starts_extra=starts_extra, polish_iter=polish_iter)
    assert isinstance(res, TuneResult)
    return res


def _tune(ctx: TuneContext, *, platform: Platform, design_models: dict[str, Any], deadline: float,
          max_inner: int | None, check: Callable[[Platform, Design], tuple[bool, dict[str, Any]]] | None,
          starts_extra: list[tuple[str, Theta, np.ndarray, np.ndarray]] | None, polish_iter: int,
          search_only: bool = False) -> TuneResult | tuple[float, Theta, np.ndarray, np.ndarray]:
    """The search (one family); ``search_only`` returns the best refined ``(cost, theta, x, y)``
    without the polish and the checks (a start for the next order up). ``deadline``: no new
    refinement starts after this ``time.perf_counter()`` value (one budget for all orders)."""
    t0 = time.perf_counter()
    fam = ctx.family
    log: list[dict[str, Any]] = []
    z0 = _zero_start(fam)
    ev0 = evaluate(ctx, Theta(40.0, 1.0, 0.02), *z0)
    if not ev0.feasible:
        raise SpecificationError(_diagnose(ctx))
    cands = screen_paper_family(ctx)
    from .search import Stacked, refine

    st = Stacked.build(ctx)
    # starts of the local refinement: the best screened points, with the given starts
    # (e.g. the platform's own design) second
    starts: list[tuple[str, Theta, np.ndarray, np.ndarray]] = [
        (f"screen #{i + 1}", th, xa, ya) for i, (_, th, xa, ya) in enumerate(cands)]
    extra = [(name, th, xa, ya) for name, th, xa, ya in (starts_extra or [])]
    sp, dflt = ctx.spec, TuneSpec()
    if sp.max_inband_excess_db > dflt.max_inband_excess_db or sp.acc_dob_limit > dflt.acc_dob_limit:
        # a looser spec than the defaults: its best screened points exploit the allowance and
        # sit in a poor basin (-5.3 dB at excess 6 dB against -18.6 dB at the default 0.5 dB,
        # though every default-feasible design stays feasible); the best screened point under
        # the default bounds is a start too (continuation)
        tight = replace(sp, max_inband_excess_db=min(sp.max_inband_excess_db, dflt.max_inband_excess_db),
                        acc_dob_limit=min(sp.acc_dob_limit, dflt.acc_dob_limit))
        tc = screen_paper_family(replace(ctx, spec=tight), keep=1)
        extra = [("screen #1 under the default bounds", th, xa, ya) for _, th, xa, ya in tc] + extra
    starts = starts[:1] + extra + starts[1:]
    if isinstance(fam, FixedOrderFamily) and starts:
        # the fixed-order family contains the paper family: refine the paper family first (5
        # variables, cheap) and start the fixed-order search from that optimum, embedded
        pf = PaperFamily(fam.ga_model, fam.coef_bound)
        pctx = TuneContext(ctx.blocks, ctx.spec, pf, ctx.band, ctx.wide, ctx.frf, ctx.nyquist_hz, ctx.frf_freq_hz,
                           ctx.bounds, ctx.robust, ctx.noise)
        pst = Stacked.build(pctx)
        pbest = None
        for name, th, xa, ya in starts[:1 + len(extra)]:
            r = refine(pctx, pst, th.clipped(ctx.bounds or None), xa, ya)
            evp = evaluate(pctx, r.theta, r.x, r.y)
            log.append({"stage": "refine (paper family)", "start": name, "theta": r.theta.to_dict(),
                        "cost_db": evp.cost_db, "feasible": evp.feasible})
            if evp.feasible and (pbest is None or evp.cost_db < pbest[0]):
                pbest = (evp.cost_db, r.theta, r.x, r.y)
        if pbest is not None:
            starts = [("paper-family optimum", pbest[1], pbest[2], pbest[3])] + starts
    if isinstance(fam, FixedOrderFamily) and fam.order > 3:
        # order N contains order N - 1 exactly (FixedOrderFamily.raise_order): the whole search
        # at order N - 1 (recursively down to 3) gives the first start. A search in the larger
        # space alone ended far worse (-5.3 dB at N = 4, relaxed, against -14.1 dB from order 3).
        lower = FixedOrderFamily(fam.ga_model, fam.order - 1, extra_pole_hz=fam.pa / (2 * np.pi),
                                 coef_bound=fam.coef_bound)
        lctx = TuneContext(ctx.blocks, ctx.spec, lower, ctx.band, ctx.wide, ctx.frf, ctx.nyquist_hz, ctx.frf_freq_hz,
                           ctx.bounds, ctx.robust, ctx.noise)
        try:
            lres = _tune(lctx, platform=platform, design_models=design_models, deadline=deadline, max_inner=max_inner,
                         check=check, starts_extra=starts_extra, polish_iter=polish_iter, search_only=True)
        except SpecificationError:
            lres = None
        if isinstance(lres, tuple):
            lcost, lth, lx, ly = lres
            log.append({"stage": f"search at order {lower.order}", "theta": lth.to_dict(), "cost_db": lcost})
            xk, yk = lower.raise_order(lth, lx, ly)
            starts = [(f"order-{lower.order} optimum", lth, xk, yk)] + starts
    found: list[tuple[float, int, Theta, np.ndarray, np.ndarray]] = []
    n_ref = 0

    def more() -> bool:
        return time.perf_counter() < deadline and (max_inner is None or n_ref < max_inner)

    for name, th, xa, ya in starts:
        if n_ref and not more():
            break
        th = th.clipped(ctx.bounds or None)
        xs, ys = _embed(fam, th, xa, ya)
        r = refine(ctx, st, th, xs, ys)
        n_ref += 1
        ev = evaluate(ctx, r.theta, r.x, r.y)
        log.append({"stage": "refine", "start": name, "theta": r.theta.to_dict(), "cost_db": ev.cost_db,
                    "feasible": ev.feasible, "slsqp_iterations": r.nit, "evaluations": r.nfev})
        if ev.feasible:
            found.append((ev.cost_db, len(found), r.theta, r.x, r.y))
        else:
            # the start itself may be feasible and better than nothing
            evs = evaluate(ctx, th, xs, ys)
            if evs.feasible:
                found.append((evs.cost_db, len(found), th, xs, ys))
    if not found:   # the cone programs start from three loops (no observers, always feasible)
        found.append((ev0.cost_db, 0, Theta(40.0, 1.0, 0.02), *z0))
    found.sort(key=lambda t: (t[0], t[1]))
    if search_only:
        return found[0][0], found[0][2], found[0][3], found[0][4]
    # best first: cone programs (compiled once per run) polish the linear part at the
    # refined theta and certify it (duals, MM fixed point, joint trust-region steps); then the
    # exact multi-rate stability check -- an unstable candidate is refused and the next is tried
    n_eval = n_ref
    refused: list[dict[str, Any]] = []
    final = design = None
    stable, detail = False, {}
    for cost, _, th, xs, ys in found[:4]:
        cand = _inner_safe(ctx, th, xs, ys, max_iter=polish_iter, tol_db=1e-5)
        n_eval += 1
        if cand is None:
            # the cone program failed at this point (numerics at rows tight to 1e-6): keep the
            # refined point, verified on the exact algebra, without the cone certificate
            evc = evaluate(ctx, th, xs, ys)
            cand = InnerResult(th, np.array(xs, float), np.array(ys, float), evc, "not polished: cone program failed",
                               0, 0, 0.0, [evc.cost_db], {})
        if not cand.evaluation.feasible:
            continue
        dsg = Design(name=f"tuned-{fam.name}", Cfa=fam.cfa(cand.theta, cand.x), Cfp=fam.cfp(cand.theta, cand.y),
                     **design_models)
        stable, detail = (check or _exact_check)(platform, dsg)
        if stable:
            final, design = cand, dsg
            break
        refused.append({"theta": cand.theta.to_dict(), "cost_db": cand.cost_db,
                        "spectral_radius": detail.get("spectral_radius")})
    if final is None or design is None:
        if not refused:
            raise SpecificationError(_diagnose(ctx))
        raise UnstableDesignError(f"every optimised design is nominally unstable in the multi-rate loop (spectral radius "
                                  f"{refused[0].get('spectral_radius') or float('nan'):.4g} per CCD frame); increase "
                                  "--small-gain-margin or the --robust-* set")
    if refused:
        log.append({"stage": "refused as unstable", "candidates": refused})
    active = _active_rows(final)
    kkt = kkt_report(ctx, final)
    return TuneResult(final.theta, final.x, final.y, fam, design, final.evaluation, final, n_eval, active, kkt,
                      {"stable": stable, **detail}, time.perf_counter() - t0, log)


def _active_rows(r: InnerResult, rel: float = 1e-6) -> list[dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for which, o in r.last.items():
        d = o.get("row_duals")
        if d is None:
            continue
        rows: AffineRows = o["rows"]
        thr = rel * max(1.0, float(np.max(np.abs(d))))
        for i in np.nonzero(d > thr)[0]:
            g = str(rows.group[i])
            e = out.setdefault(g, {"constraint": g, "freq_hz": [], "max_dual": 0.0, "blocks": set()})
            e["freq_hz"].append(float(rows.f_hz[i]))
            e["max_dual"] = max(e["max_dual"], float(d[i]))
            e["blocks"].add(which)
    res = []
    for e in out.values():
        f = sorted(set(round(v, 4) for v in e["freq_hz"]))
        res.append({"constraint": e["constraint"], "freq_hz": f[:20], "max_dual": e["max_dual"],
                    "blocks": sorted(e["blocks"])})
    return res


def kkt_report(ctx: TuneContext, r: InnerResult, *, rel_step: float = 1e-3) -> dict[str, Any]:
    """Feasibility and optimality checks of a solution.

    * primal: every constraint's exact margin (from :func:`evaluate`) is >= 0;
    * the final cone programs are optimal, with their dual values (stationarity of the
      convex subproblem, whose gradient equals the true problem's at a fixed point);
    * fixed point: one more MM step changes the cost by less than a tolerance;
    * perturbation: no feasible relative step of ``rel_step`` along +-each coordinate of
      ``(theta, x, y)`` (the nonlinear parameters with the linear part fixed, and each linear
      coefficient) lowers the exact cost by more than 1e-6 dB;
    * ``at_bounds``: the coordinates that sit on their search box (a step outside it is not
      tried, so such a bound is active and named here, with the option that moves it).
    """
    ev = r.evaluation
    fam = ctx.family
    worst = min((v["margin"] for v in ev.values.values() if v.get("margin") is not None), default=np.inf)
    improving = []
    for name, vec in (("x", r.x), ("y", r.y)):
        for i in range(len(vec)):
            for sgn in (1, -1):
                z = vec.copy()
                z[i] += sgn * rel_step * max(abs(z[i]), 1e-2)
                lo, hi = fam.x_bounds() if name == "x" else fam.y_bounds()
                if z[i] < lo[i] or z[i] > hi[i]:
                    continue
                e = evaluate(ctx, r.theta, z, r.y) if name == "x" else evaluate(ctx, r.theta, r.x, z)
                if e.feasible and e.cost_db < ev.cost_db - 1e-6:
                    improving.append({"coord": f"{name}[{i}]", "sign": sgn, "gain_db": ev.cost_db - e.cost_db})
    bd = ctx.bounds or {}
    for key in ("f_fa_hz", "xi_fa", "T2_s"):
        for sgn in (1, -1):
            d = r.theta.to_dict()
            d[key] *= 1 + sgn * rel_step
            if key in bd and not (bd[key][0] <= d[key] <= bd[key][1]):
                continue
            e = evaluate(ctx, Theta(**d), r.x, r.y)
            if e.feasible and e.cost_db < ev.cost_db - 1e-6:
                improving.append({"coord": key, "sign": sgn, "gain_db": ev.cost_db - e.cost_db})
    at_bounds = []
    for name, vec, (lo, hi) in (("x", r.x, fam.x_bounds()), ("y", r.y, fam.y_bounds())):
        for i, v in enumerate(vec):
            for side, b in (("lower", lo[i]), ("upper", hi[i])):
                if abs(v - b) <= 1e-6 * max(1.0, abs(b)):
                    at_bounds.append({"coord": f"{name}[{i}]", "bound": side, "value": float(b),
                                      "option": "--coef-bound" if name == "x" else None})
    for key in ("f_fa_hz", "xi_fa", "T2_s"):
        if key in bd:
            v = getattr(r.theta, key)
            for side, b in (("lower", bd[key][0]), ("upper", bd[key][1])):
                if abs(v - b) <= 1e-6 * abs(b):
                    at_bounds.append({"coord": key, "bound": side, "value": float(b), "option": None})
    duals = {w: {"status": o["status"], "iterations": o["iterations"],
                 "max_row_dual": float(np.max(o["row_duals"])) if o.get("row_duals") is not None else None}
             for w, o in r.last.items()}
    fixed_point_change = float(r.history_db[-2] - r.history_db[-1]) if len(r.history_db) > 1 else 0.0
    return {"primal_feasible": bool(ev.feasible), "worst_margin": float(worst),
            "subproblems": duals, "mm_last_change_db": fixed_point_change,
            "improving_feasible_perturbations": improving, "at_bounds": at_bounds,
            "first_order_ok": bool(ev.feasible and not improving)}
