r"""The cone program of one block (cvxpy + Clarabel): the certification stage's solver.

With one compensator held, every goal row ``|N(z)| <= b |M(z)|`` has ``N``, ``M`` affine in the
other's numerator coefficients ``z`` (:mod:`dualdob.tuning.goals`). The inner convex
approximation ``|M| >= Re(M conj M_p) / |M_p|`` (tight at the current point ``M_p``) makes each
row a second-order cone whose feasible set lies inside the true one. The objective terms
``w_k |N_k(z)|^2 / |M_k(z)|^2`` are majorised by ``w_k |N_k|^2 / l_k(z)`` with
``l = 2 Re(M conj M_p) - |M_p|^2 <= |M|^2`` (Karimi and Kammer's convex-concave step): a
quadratic-over-linear function, i.e. a rotated second-order cone, tight at ``z_p``. For the
band metric ``w_k = 1 / (K |E_k^p|^2)``, and minimising the majoriser never increases ``J``
(``log`` is concave: ``log |E|^2 <= log |E^p|^2 + |E|^2 / |E^p|^2 - 1``). At an optimum of the
true problem the cone program's answer is the point itself and its dual values are the
multipliers of the goal rows (the certificate reported in design.json).

The problem is compiled once per shape (cvxpy ``Parameter`` s, DPP) and re-solved with new
values; only the rows nearest their bounds enter it (the working set, :func:`block_step`).
cvxpy is imported here only, when a cone program is first built.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np

from .families import Theta
from .goals import ConeRows
from .problem import TuneContext
from .search import box

__all__ = ["ConeData", "ConeSolution", "BlockSolver", "block_step", "row_ratio", "ROW_CAP", "WS_RATIO",
           "clear_solvers", "duals_summary"]

#: Rows of every compiled block problem: the working set is the ``ROW_CAP`` rows nearest their
#: bounds (a power-of-two multiple of it if more rows are within :data:`WS_RATIO`).
ROW_CAP = 320
#: Every row with ``|N| / (b |M|)`` at least this at the linearisation point (within 3 dB of
#: its bound) is in the working set, and so is every row the step would violate.
WS_RATIO = 10 ** (-3 / 20)


@dataclass(frozen=True)
class ConeData:
    """Parameter values of one block problem, normalised (real and imaginary parts split).

    Objective terms ``|on + oN z|^2 / (ol0 + olz z)``; rows ``|cn + cN z| <= cl0 + clz z``;
    box ``zlo <= z <= zhi``.
    """

    on_r: np.ndarray
    on_i: np.ndarray
    oN_r: np.ndarray
    oN_i: np.ndarray
    ol0: np.ndarray
    olz: np.ndarray
    cn_r: np.ndarray
    cn_i: np.ndarray
    cN_r: np.ndarray
    cN_i: np.ndarray
    cl0: np.ndarray
    clz: np.ndarray
    zlo: np.ndarray
    zhi: np.ndarray

    @classmethod
    def linearised(cls, obj: tuple[np.ndarray, ...], rows: ConeRows, zp: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray) -> "ConeData":
        """The convex restriction at ``zp`` of objective terms ``(N0, Nz, M0, Mz, w)`` and ``rows``."""
        N0, Nz, M0, Mz, wt = obj
        Mp = M0 + Mz @ zp
        sc = np.sqrt(wt * len(N0)) / np.abs(Mp)
        cm = np.conj(Mp) / np.abs(Mp) ** 2           # l / |Mp|^2 = 2 Re(M conj Mp)/|Mp|^2 - 1
        Mpr = rows.M0 + rows.Mz @ zp
        cmr = np.conj(Mpr) / np.abs(Mpr) ** 2         # rows: |N / (b |Mp|)| <= Re(M conj Mp) / |Mp|^2
        nsc = 1.0 / (rows.b * np.abs(Mpr))
        return cls(on_r=np.real(N0 * sc), on_i=np.imag(N0 * sc), oN_r=np.real(Nz * sc[:, None]),
                   oN_i=np.imag(Nz * sc[:, None]), ol0=2 * np.real(M0 * cm) - 1.0, olz=2 * np.real(Mz * cm[:, None]),
                   cn_r=np.real(rows.N0 * nsc), cn_i=np.imag(rows.N0 * nsc), cN_r=np.real(rows.Nz * nsc[:, None]),
                   cN_i=np.imag(rows.Nz * nsc[:, None]), cl0=np.real(rows.M0 * cmr),
                   clz=np.real(rows.Mz * cmr[:, None]),
                   zlo=lo, zhi=hi)

    def padded(self, n: int) -> "ConeData":
        """Padded to ``n`` variables: a padded variable appears in no row and no cost term (box
        ``[-1, 1]``). Rows are never padded: a constant cone row such as ``|0| <= 1`` made
        Clarabel stop with InsufficientProgress."""
        out = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            if k in ("zlo", "zhi"):
                v = np.concatenate([v, np.full(n - len(v), -1.0 if k == "zlo" else 1.0)])
            elif v.ndim == 2 and v.shape[1] < n:
                v = np.concatenate([v, np.zeros((v.shape[0], n - v.shape[1]))], axis=1)
            out[k] = v
        return ConeData(**out)


@dataclass
class ConeSolution:
    """Outcome of one cone program: status, the step, its dual values and the rows it had."""

    status: str
    time_s: float
    iterations: int | None
    z: np.ndarray | None
    objective: float | None
    rows: ConeRows | None = None
    row_duals: np.ndarray | None = None
    box_duals: tuple[np.ndarray, np.ndarray] | None = None
    which: str = ""
    working_set: int = 0
    rows_total: int = 0
    #: indices of ``rows`` among all the block's rows (= the imposed rows of ``g`` in
    #: :meth:`dualdob.tuning.goals.GoalSet.slsqp`, same order)
    row_index: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.status in ("optimal", "optimal_inaccurate") and self.z is not None


class BlockSolver:
    """One compiled block problem (``n`` variables, ``K`` cost terms, ``R`` rows).

    ``solve`` sets the Parameters and re-solves with Clarabel; the problem is DPP, so from its
    second solve on cvxpy reuses its canonicalisation. The first solve is compiled without DPP,
    which is faster for a program solved once (the certificate); the DPP compilation is paid
    only by a program that is solved again.
    """

    def __init__(self, n: int, K: int, R: int) -> None:
        self.cp = cp
        self.n, self.K, self.R = n, K, R
        z = cp.Variable(n, name="z")
        r = cp.Variable(K, name="r")
        P = cp.Parameter
        shapes = {"on_r": K, "on_i": K, "oN_r": (K, n), "oN_i": (K, n), "ol0": K, "olz": (K, n),
                  "cn_r": R, "cn_i": R, "cN_r": (R, n), "cN_i": (R, n), "cl0": R, "clz": (R, n), "zlo": n, "zhi": n}
        self.p = {k: P(v) for k, v in shapes.items()}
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
        self.solves = 0
        assert self.problem.is_dpp(), "block problem must be DPP"

    def solve(self, data: ConeData) -> ConeSolution:
        for k in data.__dataclass_fields__:
            self.p[k].value = getattr(data, k)
        cp = self.cp
        t0 = time.perf_counter()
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
                    self.problem.solve(solver=cp.CLARABEL, ignore_dpp=self.solves == 0, **opts)
                status = self.problem.status
                break
            except cp.error.SolverError as exc:
                status = f"solver_error: {exc}"
        self.solves += 1
        st = self.problem.solver_stats
        out = ConeSolution(status=status, time_s=time.perf_counter() - t0, iterations=getattr(st, "num_iters", None),
                           z=None if self.z.value is None else np.array(self.z.value, float),
                           objective=self.problem.value)
        if out.ok and self.cone_rows.dual_value is not None:
            dv = self.cone_rows.dual_value
            out.row_duals = np.asarray(dv[0] if isinstance(dv, (list, tuple)) else dv, float).ravel()[: self.R]
            out.box_duals = (np.asarray(self.box_lo.dual_value, float), np.asarray(self.box_hi.dual_value, float))
        return out


_SOLVERS: dict[tuple[int, int, int], BlockSolver] = {}


def clear_solvers() -> None:
    """Forget the compiled programs: a call's result then does not depend on what ran before it
    (reusing an earlier call's compiled programs changed answers in the last bits, which a
    multi-modal search can amplify)."""
    _SOLVERS.clear()


def _solver(n: int, K: int, R: int) -> BlockSolver:
    key = (n, K, R)
    if key not in _SOLVERS:
        _SOLVERS[key] = BlockSolver(n, K, R)
    return _SOLVERS[key]


def row_ratio(rows: ConeRows, z: np.ndarray) -> np.ndarray:
    """``|N(z)| / (b |M(z)|)`` of every row (``<= 1`` is feasible)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.abs(rows.N0 + rows.Nz @ z) / (rows.b * np.abs(rows.M0 + rows.Mz @ z))
    return np.where(np.isfinite(q), q, np.inf)


def _row_ratio_convex(rows: ConeRows, z: np.ndarray, zp: np.ndarray) -> np.ndarray:
    """The same ratio for the rows' convex restriction at ``zp`` (what a cone program
    imposes): ``|N(z)| / (b Re(M(z) conj M(zp)) / |M(zp)|)``, ``inf`` where that bound is <= 0."""
    Mp = rows.M0 + rows.Mz @ zp
    lin = np.real((rows.M0 + rows.Mz @ z) * np.conj(Mp)) / np.abs(Mp)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.abs(rows.N0 + rows.Nz @ z) / (rows.b * lin)
    return np.where(np.isfinite(q) & (lin > 0), q, np.inf)


def _working_set(q: np.ndarray, must: np.ndarray | None = None, ws_ratio: float | None = None,
                 row_cap: int | None = None) -> np.ndarray:
    """The rows nearest their bounds (largest ``q``): all with ``q >= ws_ratio`` and those in
    ``must``, topped up to ``row_cap`` (or a power-of-two multiple of it), sorted (``None``: the
    module's :data:`WS_RATIO`, :data:`ROW_CAP`, read at the call)."""
    ws_ratio = WS_RATIO if ws_ratio is None else ws_ratio
    row_cap = ROW_CAP if row_cap is None else row_cap
    near = q >= ws_ratio
    if must is not None:
        near[must] = True
    cap = min(row_cap, len(q))
    while cap < near.sum():
        cap = min(2 * cap, len(q))
    order = np.argsort(-np.where(near, np.inf, q), kind="stable")
    return np.sort(order[:cap])


def block_step(ctx: TuneContext, th: Theta, which: str, x: np.ndarray, y: np.ndarray,
               radius: float | None = None, *, ws_ratio: float | None = None, row_cap: int | None = None
               ) -> ConeSolution:
    """One cone program of block ``which`` ("x", "y", the joint "xy", or "v": ``(log theta, x, y)``
    with ``theta`` first-order, the certificate's program) linearised at ``(th, x, y)``.

    Working set: only the rows within :data:`WS_RATIO` of their bound at the linearisation point
    enter the cone program (every row is affine in the block variable, so its exact value at the
    step is cheap); a row outside the set that the step would violate is added and the program
    re-solved. Left-out rows satisfy their convex restriction at the answer (that is what is
    checked), inactive ones with zero multipliers, so the answer solves the full program.
    All blocks share one compiled shape per working-set size (``nx + ny`` variables,
    :data:`ROW_CAP` rows or a power-of-two multiple). ``radius``: relative trust region.
    ``ws_ratio``, ``row_cap``: a smaller working set (the certificate at a refined point, where
    no step is taken, needs only the rows at their bound; a row the step would violate still joins).
    """
    fam = ctx.family
    obj, rows = ctx.goals.cone_problem(fam, th, which, x, y)
    n = fam.nx + fam.ny
    if which == "v":
        zp = np.concatenate([np.log([th.f_fa_hz, th.xi_fa, th.T2_s]), x, y])
        lo, hi = box(ctx)
        n = len(zp)
    elif which == "xy":
        zp = np.concatenate([x, y])
        lo = np.concatenate([fam.x_bounds()[0], fam.y_bounds()[0]])
        hi = np.concatenate([fam.x_bounds()[1], fam.y_bounds()[1]])
    else:
        zp = x if which == "x" else y
        lo, hi = fam.x_bounds() if which == "x" else fam.y_bounds()
    if radius is not None:
        r = radius * np.maximum(np.abs(zp), 0.05)
        lo, hi = np.maximum(lo, zp - r), np.minimum(hi, zp + r)
    q0 = row_ratio(rows, zp)
    ws = _working_set(q0, None, ws_ratio, row_cap)
    out = ConeSolution("unsolved", 0.0, None, None, None)
    for _ in range(4):
        sub = rows.take(ws)
        out = _solver(n, len(obj[0]), len(ws)).solve(ConeData.linearised(obj, sub, zp, lo, hi).padded(n))
        out.rows = sub
        if out.z is not None:
            out.z = out.z[: len(zp)]
        if not out.ok:
            break
        # a row outside the working set whose convex restriction the step violates (1e-9
        # relative slack) joins it: then the reduced program is the full one at the answer
        assert out.z is not None
        q = _row_ratio_convex(rows, out.z, zp)
        new = np.setdiff1d(np.flatnonzero(q > 1.0 + 1e-9), ws)
        if not new.size:
            break
        ws = _working_set(np.maximum(q0, q), np.union1d(ws, new), ws_ratio, row_cap)
    out.which = which
    out.row_index = np.asarray(ws, int)
    out.working_set = int(len(ws))
    out.rows_total = int(len(rows.b))
    return out


def duals_summary(sol: dict[str, ConeSolution], rel: float = 1e-6) -> list[dict[str, Any]]:
    """Active goal rows of the final cone programs (dual value above ``rel`` of the largest)."""
    out: dict[str, dict[str, Any]] = {}
    for which, o in sol.items():
        d = o.row_duals
        if d is None or o.rows is None:
            continue
        thr = rel * max(1.0, float(np.max(np.abs(d))))
        for i in np.nonzero(d > thr)[0]:
            g = str(o.rows.group[i])
            e = out.setdefault(g, {"constraint": g, "freq_hz": [], "max_dual": 0.0, "blocks": set()})
            e["freq_hz"].append(float(o.rows.f_hz[i]))
            e["max_dual"] = max(e["max_dual"], float(d[i]))
            e["blocks"].add(which)
    res = []
    for e in out.values():
        f = sorted(set(round(v, 4) for v in e["freq_hz"]))
        res.append({"constraint": e["constraint"], "freq_hz": f[:20], "max_dual": e["max_dual"],
                    "blocks": sorted(e["blocks"])})
    return res
