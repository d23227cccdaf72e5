r"""The tuning goals as data: row families, integral goals and the objective, on one stacked grid.

Every frequency-wise goal of the tuner is a *row family*

.. math::

    r_k = c_k \, |N(j w_k)| / |M(j w_k)| \le L_k, \qquad k \in \text{pts},

with ``N`` and ``M`` loop quantities of the kernel (:data:`dualdob.loops.algebra.QUANTITIES`),
``c_k`` a fixed positive scale (e.g. ``|P3|`` turns ``E_dual`` into ``E_dual / E_0``) and the
limit ``L`` in dB (``unit="dB"``: ``20 log10 r <= L``) or as a plain ratio (``unit="1"``).
From that one description come

* its reported value (:meth:`RowFamily.value`, the worst over the points, in ``evaluate``);
* its SLSQP row ``g >= 0`` with the exact gradient (:meth:`RowFamily.slack`): for dB rows
  ``g = (L - 20 log10 r)/20``, else ``g = L - r``; with ``d|u| = Re(conj(u) du)/|u|``;
* its cone form ``|N(z)| <= (L / c) |M(z)|`` with ``N``, ``M`` affine in the block variable
  (:meth:`RowFamily.cone_rows`).

An :class:`IntegralGoal` is a weighted sum of squared magnitudes
``V = sum_k sum_i W_ik |N_i(j w_k)|^2 / |M(j w_k)|^2`` (the white-noise variance; a jitter
budget), bounded by a target or used as an objective. The objective of the band metric is
:class:`BandAverage`, ``J = mean_k 20 log10 (c_k |N_k| / |M_k|)``.

A :class:`GoalSet` stacks every grid of a run (band, wide, FRF, robust set, noise) into one
:class:`dualdob.loops.algebra.Grid` and holds the families, the integral goals and the
objective over it. Adding a goal is one function that returns a :class:`RowFamily` (or an
:class:`IntegralGoal`) and one line in :func:`dualdob.tuning.problem.build_goals`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from dualdob.constraints import Constraint
from dualdob.loops.algebra import Grid, LoopGrad, LoopTerms, loop_terms

from .families import Family, Theta

__all__ = ["RowFamily", "IntegralGoal", "BandAverage", "IntegralObjective", "GoalSet", "ConeRows", "Point"]

_LN10 = np.log(10.0)


def _dabs(u: np.ndarray, du: np.ndarray) -> np.ndarray:
    """``d|u|`` for ``du`` of shape ``(K, n)`` (0 where ``u = 0``)."""
    au = np.abs(u)
    c = np.where(au > 1e-300, np.conj(u) / np.where(au > 1e-300, au, 1.0), 0.0)
    return np.real(c[:, None] * du)


@dataclass(frozen=True)
class ConeRows:
    """Rows ``|N0 + Nz z| <= b |M0 + Mz z|`` (complex arrays; ``Nz``, ``Mz`` of shape ``(R, n)``).

    ``group`` names each row's goal and ``f_hz`` its frequency.
    """

    N0: np.ndarray
    Nz: np.ndarray
    M0: np.ndarray
    Mz: np.ndarray
    b: np.ndarray
    group: np.ndarray
    f_hz: np.ndarray

    def take(self, idx: np.ndarray) -> "ConeRows":
        return ConeRows(self.N0[idx], self.Nz[idx], self.M0[idx], self.Mz[idx], self.b[idx], self.group[idx],
                        self.f_hz[idx])

    @staticmethod
    def concat(parts: list["ConeRows"]) -> "ConeRows":
        return ConeRows(*(np.concatenate([getattr(p, k) for p in parts]) for k in ConeRows.__dataclass_fields__))


class _NamedByConstraint:
    """A goal is named by the constraint it bounds or reports (``id`` and the printed ``name``
    are the constraint's), so that rows and integrals of one constraint report under one name."""

    constraint: Constraint

    @property
    def id(self) -> str:
        return self.constraint.id

    @property
    def name(self) -> str:
        """The printed label."""
        return self.constraint.label


@dataclass(frozen=True)
class RowFamily(_NamedByConstraint):
    """Rows ``c_k |N_k| / |M_k| <= L_k`` at the points ``pts`` of a stacked grid.

    Attributes
    ----------
    constraint : Constraint
        What the rows bound (its id keys :attr:`dualdob.tuning.problem.Evaluation.values`).
    num, den : str
        Kernel quantities ``N`` and ``M`` (:data:`dualdob.loops.algebra.QUANTITIES`).
    pts : ndarray of int
        Points of the stacked grid.
    scale : ndarray
        ``c_k`` (> 0), one per point.
    limit : ndarray
        ``L_k`` (dB for ``unit="dB"``), one per point; ``inf`` rows are reported but imposed nowhere.
    unit : str
        ``"dB"`` or ``"1"``.
    imposed : bool
        ``False``: reported only (no limit, e.g. ``|1 - Ga~ Cfa|`` where it cannot hold).
    """

    constraint: Constraint
    num: str
    den: str
    pts: np.ndarray
    scale: np.ndarray
    limit: np.ndarray
    unit: str = "dB"
    imposed: bool = True

    @classmethod
    def make(cls, constraint: Constraint | str, num: str, den: str, pts: np.ndarray, scale: Any, limit: Any,
             unit: str | None = None, imposed: bool = True) -> "RowFamily":
        """Rows of ``constraint`` (a name makes a constraint of its own, in ``unit``, default dB)."""
        if isinstance(constraint, str):
            constraint = Constraint(constraint, constraint, unit or "dB")
        pts = np.asarray(pts, int)
        return cls(constraint, num, den, pts, np.broadcast_to(np.asarray(scale, float), pts.shape).copy(),
                   np.broadcast_to(np.asarray(limit, float), pts.shape).copy(), unit or constraint.unit, imposed)

    @property
    def active(self) -> bool:
        """Imposed in the search (some finite limit)."""
        return self.imposed and bool(np.any(np.isfinite(self.limit)))

    def ratio(self, t: LoopTerms) -> np.ndarray:
        """``c_k |N_k| / |M_k|`` (also for ``t`` of ``m`` candidates, shape ``(len(pts), m)``)."""
        N, M = t.get(self.num)[self.pts], t.get(self.den)[self.pts]
        sc = self.scale if N.ndim == 1 else self.scale[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            return sc * np.abs(N) / np.abs(M)

    def value(self, t: LoopTerms) -> np.ndarray:
        """The rows' values in the family's unit."""
        r = self.ratio(t)
        if self.unit == "dB":
            with np.errstate(divide="ignore"):
                return 20 * np.log10(r)
        return r

    def slack(self, t: LoopTerms, d: LoopGrad | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """SLSQP rows ``g >= 0`` and, with ``d``, their derivatives ``(len(pts), n)``."""
        N, M = t.get(self.num)[self.pts], t.get(self.den)[self.pts]
        with np.errstate(divide="ignore", invalid="ignore"):
            aN, aM = np.abs(N), np.abs(M)
            if self.unit == "dB":
                g = (self.limit - 20 * np.log10(self.scale * aN / aM)) / 20
            else:
                g = self.limit - self.scale * aN / aM
            if d is None:
                return g, None
            dN, dM = d.get(self.num)[self.pts], d.get(self.den)[self.pts]
            daN, daM = _dabs(N, dN), _dabs(M, dM)
            if self.unit == "dB":
                dg = -(daN / aN[:, None] - daM / aM[:, None]) / _LN10
            else:
                dg = -(self.scale / aM)[:, None] * daN + (self.scale * aN / aM ** 2)[:, None] * daM
        return g, dg

    def cone_rows(self, t: LoopTerms, d: LoopGrad, zp: np.ndarray, f_hz: np.ndarray) -> ConeRows:
        """The rows as ``|N(z)| <= b |M(z)|`` with ``N``, ``M`` the first-order forms at ``zp``."""
        p = self.pts
        N0, Nz = t.affine(self.num, d, zp)
        M0, Mz = t.affine(self.den, d, zp)
        lim = self.limit
        b = (10 ** (lim / 20) if self.unit == "dB" else lim) / self.scale
        return ConeRows(N0[p], Nz[p], M0[p], Mz[p], b, np.full(len(p), self.name, dtype=object), f_hz[p])

    def take(self, rows: np.ndarray, remap: np.ndarray) -> "RowFamily":
        """The rows ``rows`` (indices into this family), with points renumbered by ``remap``."""
        return replace(self, pts=remap[self.pts[rows]], scale=self.scale[rows], limit=self.limit[rows])


@dataclass(frozen=True)
class IntegralGoal(_NamedByConstraint):
    """``V = sum_i sum_k W[i, k] |N_i(j w_k)|^2 / |M(j w_k)|^2`` over ``pts``.

    Attributes
    ----------
    constraint : Constraint
        What the goal bounds or reports.
    nums : tuple of str
        Kernel quantities ``N_i``; ``den`` the common ``M``.
    pts : ndarray of int
    W : ndarray, shape ``(len(nums), len(pts))``
        Weights (e.g. trapezoidal weights times a PSD).
    reference : float
        ``V`` of three loops (the report is ``10 log10 (V / reference)`` [dB]).
    limit_db : float
        Reported limit [dB] on ``10 log10 (V / reference)`` (``inf``: not imposed).
    target : float
        What the search holds ``V`` below (the limit less a back-off).
    """

    constraint: Constraint
    nums: tuple[str, ...]
    den: str
    pts: np.ndarray
    W: np.ndarray
    reference: float
    limit_db: float
    target: float

    def variance(self, t: LoopTerms) -> float:
        M2 = np.abs(t.get(self.den)[self.pts]) ** 2
        return float(sum(np.sum(self.W[i] * np.abs(t.get(n)[self.pts]) ** 2 / M2) for i, n in enumerate(self.nums)))

    def variance_grad(self, t: LoopTerms, d: LoopGrad) -> tuple[float, np.ndarray]:
        """``V`` and ``dV`` (n,): ``d(|N|^2/|M|^2) = (2 Re(conj N dN) - |N/M|^2 2 Re(conj M dM)) / |M|^2``."""
        M = t.get(self.den)[self.pts]
        dM = d.get(self.den)[self.pts]
        M2 = np.abs(M) ** 2
        dM2 = 2 * np.real(np.conj(M)[:, None] * dM)
        V, dV = 0.0, 0.0
        for i, n in enumerate(self.nums):
            N, dN = t.get(n)[self.pts], d.get(n)[self.pts]
            v = self.W[i] * np.abs(N) ** 2 / M2
            V += float(np.sum(v))
            dV = dV + np.sum((self.W[i][:, None] * 2 * np.real(np.conj(N)[:, None] * dN) - v[:, None] * dM2)
                             / M2[:, None], axis=0)
        return V, np.asarray(dV)


@dataclass(frozen=True)
class BandAverage:
    """``J = mean_k 20 log10 (c_k |N_k| / |M_k|)`` [dB] over ``pts`` (the band metric:
    ``N = Num``, ``M = Den``, ``c = |P3|``, i.e. the mean of ``20 log10 |E_dual / E_0|``)."""

    pts: np.ndarray
    scale: np.ndarray
    num: str = "Num"
    den: str = "Den"

    def with_pts(self, pts: np.ndarray) -> "BandAverage":
        return replace(self, pts=pts)

    def values_db(self, t: LoopTerms) -> np.ndarray:
        N, M = t.get(self.num)[self.pts], t.get(self.den)[self.pts]
        sc = self.scale if N.ndim == 1 else self.scale[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            return 20 * np.log10(sc * np.abs(N) / np.abs(M))

    def value(self, t: LoopTerms) -> float:
        return float(np.mean(self.values_db(t)))

    def grad(self, t: LoopTerms, d: LoopGrad) -> np.ndarray:
        N, M = t.get(self.num)[self.pts], t.get(self.den)[self.pts]
        dN, dM = d.get(self.num)[self.pts], d.get(self.den)[self.pts]
        with np.errstate(divide="ignore", invalid="ignore"):
            dl = (20 / _LN10) * np.real(dN / N[:, None] - dM / M[:, None])
        return np.mean(dl, axis=0)

    def cone_terms(self, t: LoopTerms, d: LoopGrad, zp: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(N0, Nz, M0, Mz, w)``: the majoriser ``sum_k w_k |N_k(z)|^2 / l_k(z)`` with ``l`` the
        tangent minorant of ``|M|^2`` decreases ``J`` (``w_k = 1 / (K |E_k|^2)`` at ``zp``; the
        MM step of Karimi and Kammer)."""
        p = self.pts
        N0, Nz = t.affine(self.num, d, zp)
        M0, Mz = t.affine(self.den, d, zp)
        E = np.abs(t.get(self.num)[p] / t.get(self.den)[p])
        return N0[p], Nz[p], M0[p], Mz[p], 1.0 / (len(p) * np.maximum(E, 1e-300) ** 2)


@dataclass(frozen=True)
class IntegralObjective:
    """Minimise an integral goal: ``J = 10 log10 (V / V_ref)`` [dB] (e.g. a jitter budget).

    Its cone form is the MM step of ``log V <= log V_p + V / V_p - 1``: the terms
    ``(W_ik / V_p) |N_i(z)|^2 / |M(z)|^2`` of every source ``i`` and point ``k``, each with the
    tangent minorant of ``|M|^2`` (:meth:`BandAverage.cone_terms` has the same layout).
    """

    goal: IntegralGoal

    @property
    def pts(self) -> np.ndarray:
        return self.goal.pts

    def with_pts(self, pts: np.ndarray) -> "IntegralObjective":
        return IntegralObjective(replace(self.goal, pts=pts))

    def value(self, t: LoopTerms) -> float:
        V = self.goal.variance(t)
        return float(10 * np.log10(V / self.goal.reference)) if V > 0 else -np.inf

    def grad(self, t: LoopTerms, d: LoopGrad) -> np.ndarray:
        V, dV = self.goal.variance_grad(t, d)
        return (10 / _LN10) * dV / V

    def cone_terms(self, t: LoopTerms, d: LoopGrad, zp: np.ndarray) -> tuple[np.ndarray, ...]:
        q, p = self.goal, self.goal.pts
        V = q.variance(t)
        M0, Mz = t.affine(q.den, d, zp)
        parts = []
        for i, n in enumerate(q.nums):
            N0, Nz = t.affine(n, d, zp)
            parts.append((N0[p], Nz[p], M0[p], Mz[p], q.W[i] / V))
        return tuple(np.concatenate([pt[j] for pt in parts]) for j in range(5))


@dataclass(frozen=True)
class Point:
    """One design on a goal set: the compensator responses and the loop quantities."""

    terms: LoopTerms
    phi: np.ndarray
    psi: np.ndarray


@dataclass(frozen=True)
class GoalSet:
    """Every goal of a run on one stacked grid.

    Attributes
    ----------
    grid : Grid
        The stacked grid (band first: the objective's points).
    segments : dict of str to slice
        Which points came from which grid (``"band"``, ``"wide"``, ``"frf"``, ``"robust"``, ``"noise"``).
    rows : list of RowFamily
        In report order.
    integrals : list of IntegralGoal
        Imposed as ``V <= target`` when their limit is finite, reported always.
    band : BandAverage
        The band metric (always reported: ``Evaluation.cost_db`` is its value with the default
        objective, ``worst_inband_db`` its worst point).
    objective : BandAverage or IntegralObjective
        What the search minimises (any object with ``pts``, ``with_pts``, ``value``, ``grad``
        and ``cone_terms``); ``None``: the band metric.
    """

    grid: Grid
    segments: dict[str, slice]
    rows: list[RowFamily]
    integrals: list[IntegralGoal]
    band: BandAverage
    f_hz: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    objective: Any = None

    def __post_init__(self) -> None:
        if self.objective is None:
            object.__setattr__(self, "objective", self.band)

    # -- evaluation ------------------------------------------------------------------------------
    def point(self, fam: Family, th: Theta, x: np.ndarray, y: np.ndarray) -> Point:
        """Compensator responses of ``(th, x, y)`` and the loop quantities at every point."""
        s = self.grid.s
        phi, psi = fam.cfa_resp(th, s), fam.cfp_resp(th, s)
        return Point(loop_terms(self.grid, phi @ x, psi @ y), phi, psi)

    def terms(self, fam: Family, th: Theta, X: np.ndarray, Y: np.ndarray) -> LoopTerms:
        """Loop quantities of many candidates at once (``X (m, nx)``, ``Y (m, ny)``): shape ``(K, m)``."""
        s = self.grid.s
        return loop_terms(self.grid, fam.cfa_resp(th, s) @ X.T, fam.cfp_resp(th, s) @ Y.T)

    @cached_property
    def imposed_rows(self) -> list[RowFamily]:
        return [r for r in self.rows if r.active]

    @cached_property
    def imposed_integrals(self) -> list[IntegralGoal]:
        return [q for q in self.integrals if np.isfinite(q.limit_db)]

    @cached_property
    def _kinds(self) -> list[RowFamily]:
        """The imposed rows merged by ``(num, den, unit)``, each with the positions of its rows in
        ``g``: one vectorised pass per kind instead of one per goal."""
        groups: dict[tuple[str, str, str], list[tuple[RowFamily, int]]] = {}
        off = 0
        for r in self.imposed_rows:
            groups.setdefault((r.num, r.den, r.unit), []).append((r, off))
            off += len(r.pts)
        out = []
        for (num, den, unit), fams in groups.items():
            pts = np.concatenate([r.pts for r, _ in fams])
            pos = np.concatenate([o + np.arange(len(r.pts)) for r, o in fams])
            kind = Constraint(f"{num}/{den}", f"{num}/{den}", unit)
            out.append((RowFamily(kind, num, den, pts, np.concatenate([r.scale for r, _ in fams]),
                                  np.concatenate([r.limit for r, _ in fams]), unit), pos))
        return out

    # -- SLSQP -------------------------------------------------------------------------------------
    def slsqp(self, fam: Family, th: Theta, x: np.ndarray, y: np.ndarray, *, grad: bool = False,
              pt: Point | None = None) -> tuple[float, np.ndarray] | tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``(J [dB], g)``: cost and every imposed row (``g >= 0`` feasible), in family order, then
        one row ``1 - V / target`` per imposed integral goal.

        With ``grad=True`` also the exact derivatives with respect to
        ``v = (log f_fa, log xi_fa, log T2, x, y)``: ``(J, g, dJ, dG)``. Every quantity depends
        on ``v`` only through ``Cfa = phi(theta) x`` and ``Cfp = psi(theta) y``, so the kernel's
        chain rule (:meth:`LoopTerms.grad`) takes ``(dCfa, dCfp)`` = ``(dphi/dlog theta x,
        dpsi/dlog theta y)`` (:meth:`Family.resp_dlog`), ``(phi_i, 0)`` or ``(0, psi_j)``.
        ``pt``: :meth:`point` of the same design, when the caller has it already.
        """
        pt = self.point(fam, th, x, y) if pt is None else pt
        t = pt.terms
        d = None
        if grad:
            K = len(self.grid.w)
            nx, ny = pt.phi.shape[1], pt.psi.shape[1]
            dphi, dpsi = fam.resp_dlog(th, self.grid.s)
            dCfa = np.concatenate([(dphi @ x).T, pt.phi, np.zeros((K, ny), complex)], axis=1)
            dCfp = np.concatenate([(dpsi @ y).T, np.zeros((K, nx), complex), pt.psi], axis=1)
            d = t.grad(dCfa, dCfp)
        nr = sum(len(r.pts) for r in self.imposed_rows)
        nq = len(self.imposed_integrals)
        nv = 3 + len(x) + len(y)
        g = np.empty(nr + nq)
        dG = np.empty((nr + nq, nv)) if d is not None else None
        for kind, pos in self._kinds:
            gk, dgk = kind.slack(t, d)
            g[pos] = gk
            if dG is not None:
                dG[pos] = dgk
        for i, q in enumerate(self.imposed_integrals):
            if d is None:
                V = q.variance(t)
            else:
                V, dV = q.variance_grad(t, d)
                dG[nr + i] = -dV / q.target
            g[nr + i] = 1.0 - V / q.target
        g = np.where(np.isfinite(g), g, -1e3)
        J = self.objective.value(t)
        if not np.isfinite(J):
            J = 1e3
        if d is None:
            return J, g
        dJ = self.objective.grad(t, d)
        return J, g, np.where(np.isfinite(dJ), dJ, 0.0), np.where(np.isfinite(dG), dG, 0.0)

    @property
    def n_rows(self) -> int:
        return int(sum(len(r.pts) for r in self.imposed_rows)) + len(self.imposed_integrals)

    def row_offsets(self) -> list[tuple[RowFamily | IntegralGoal, int, int]]:
        """``(goal, first, stop)`` of each imposed goal's rows in ``g``."""
        out, off = [], 0
        for r in self.imposed_rows:
            out.append((r, off, off + len(r.pts)))
            off += len(r.pts)
        for q in self.imposed_integrals:
            out.append((q, off, off + 1))
            off += 1
        return out

    def rows_named(self, name: str) -> np.ndarray:
        """Indices into ``g`` of the rows of the goal ``name``."""
        return np.concatenate([np.arange(a, b) for gl, a, b in self.row_offsets() if gl.name == name]
                              + [np.zeros(0, int)])

    def restrict(self, rows: np.ndarray) -> "GoalSet":
        """The goal set of the rows ``rows`` (indices into ``g``) on only the points they and the
        objective need: ``restrict(W).slsqp(...)[1]`` equals ``slsqp(...)[1][W]``."""
        rows = np.unique(rows)
        offs = self.row_offsets()
        sel = [(gl, rows[(rows >= a) & (rows < b)] - a) for gl, a, b in offs]
        used_parts = [self.band.pts, self.objective.pts]
        for gl, j in sel:
            if isinstance(gl, RowFamily):
                used_parts.append(gl.pts[j])
            elif j.size:
                used_parts.append(gl.pts)
        used = np.unique(np.concatenate(used_parts))
        remap = np.full(len(self.grid.w), -1)
        remap[used] = np.arange(len(used))
        fams = [gl.take(j, remap) for gl, j in sel if isinstance(gl, RowFamily)]
        ints = [replace(gl, pts=remap[gl.pts]) for gl, j in sel if isinstance(gl, IntegralGoal) and j.size]
        obj = None if self.objective is self.band else self.objective.with_pts(remap[self.objective.pts])
        return GoalSet(self.grid.take(used), {}, fams, ints, self.band.with_pts(remap[self.band.pts]), self.f_hz[used],
                       obj)

    # -- cone programs -----------------------------------------------------------------------------
    def cone_problem(self, fam: Family, th: Theta, which: str, x: np.ndarray, y: np.ndarray
                     ) -> tuple[tuple[np.ndarray, ...], ConeRows]:
        """Objective terms and rows of the block problem ``which`` (``"x"``: Cfa's numerator with
        Cfp held, ``"y"``, ``"xy"`` both, products linearised, or ``"v"``: the whole search vector
        ``v = (log f_fa, log xi_fa, log T2, x, y)`` of :meth:`slsqp`, first-order in ``v``) at
        ``(th, x, y)``."""
        pt = self.point(fam, th, x, y)
        K = len(self.grid.w)
        nx, ny = pt.phi.shape[1], pt.psi.shape[1]
        if which == "v":
            dphi, dpsi = fam.resp_dlog(th, self.grid.s)
            dCfa = np.concatenate([(dphi @ x).T, pt.phi, np.zeros((K, ny), complex)], axis=1)
            dCfp = np.concatenate([(dpsi @ y).T, np.zeros((K, nx), complex), pt.psi], axis=1)
            zp = np.concatenate([np.log([th.f_fa_hz, th.xi_fa, th.T2_s]), x, y])
        elif which == "x":
            dCfa, dCfp, zp = pt.phi, np.zeros((K, nx), complex), x
        elif which == "y":
            dCfa, dCfp, zp = np.zeros((K, ny), complex), pt.psi, y
        else:
            dCfa = np.concatenate([pt.phi, np.zeros((K, ny), complex)], axis=1)
            dCfp = np.concatenate([np.zeros((K, nx), complex), pt.psi], axis=1)
            zp = np.concatenate([x, y])
        d = pt.terms.grad(dCfa, dCfp)
        rows = ConeRows.concat([r.cone_rows(pt.terms, d, zp, self.f_hz) for r in self.imposed_rows])
        return self.objective.cone_terms(pt.terms, d, zp), rows

    # -- construction ------------------------------------------------------------------------------
    @classmethod
    def stack(cls, grids: list[tuple[str, Grid]]) -> tuple[Grid, dict[str, slice]]:
        seg, off = {}, 0
        for name, g in grids:
            n = len(g.w)
            prev = seg.get(name)
            seg[name] = slice(prev.start if prev else off, off + n)
            off += n
        return Grid.concat([g for _, g in grids]), seg
