r"""The exchange loop: the pointwise goals held between the tuning grid's points too.

Every pointwise goal is a semi-infinite constraint: one row ``g(v, f) = c |N| / |M| - L <= 0``
for *every* frequency ``f`` of an interval (the band, the wide range, the region where
``|1 - Ga~ Cfa| <= limit`` is attainable), with ``v`` the search vector. The tuner imposes it on
a finite grid ``F`` (200 band and 120 wide points), so the design it returns can exceed a bound
between the points (a dense check on 20 000 points says by how much,
:func:`dualdob.tuning.problem.dense_check`). The classic method for such a program is the
*exchange method* (Remez' algorithm for minimax approximation is its first instance; Hettich and
Kortanek, "Semi-infinite programming: theory, methods, and applications", SIAM Review 35, 1993):

1. solve the problem discretised on ``F_k``: ``v_k``;
2. find where each row of ``v_k`` is largest over the continuum (here: its local maxima on the
   dense check's grid, refined between their neighbours);
3. stop if no row exceeds its limit there by more than the tolerance; otherwise add those
   points, ``F_{k+1} = F_k + {f*}``, and solve again from ``v_k`` (a warm start).

*Why the local maxima.* ``v_k`` satisfies every row on ``F_k``. Between the points the row
``g(v_k, .)`` is a smooth function of ``f``, so it is largest at its local maxima, and a local
maximum above the limit is the frequency whose row ``v_k`` violates most in its neighbourhood:
the deepest cut that frequency range offers (the most violated cutting plane, in the language of
cutting-plane methods). Imposing the row there removes ``v_k`` from the feasible set. Every
added point lies in the continuum, so the feasible set of the discretised problem still
contains that of the semi-infinite one: the optimum cost can only rise, and stays at or below
the semi-infinite optimum. Every local maximum above ``JOIN_FRACTION`` of the tolerance joins,
not only the largest: separated peaks (the in-band excess at 5.4 Hz, ``|1 - Ga~ Cfa|`` at
6.6 Hz) are independent cuts, and taking them together saves rounds. At most
:data:`PEAKS_PER_ROW` of each row join per round (the largest), so the grid grows by a bounded
number of points.

*Where exactly.* A local maximum of the dense grid locates the peak to one dense spacing (5.4e-4
relative on the reference platform). The maximiser is refined on :data:`N_REFINE` points between
its two dense neighbours, for the row's own points there, so an edge of the row's region (where
``Re Ga~ = 0`` ends the attainable region) is where it ends. Only the refined maximiser joins,
not its neighbours: once the next solve pushes the row down at ``f*`` the peak of the new design
moves a little, but rows a dense spacing apart are nearly the same row, and several of them
active at once make the multipliers of the certificate not unique (with the two neighbours
added, the cone program's duals and the KKT multipliers split them differently and disagreed
by 0.67 of the largest multiplier on the paper family). Measured on eight specifications
(docs/tuning.md), the neighbours saved no round. A peak that moves beyond the tolerance is
found by the next round's dense check and joins then.

*Nothing is dropped.* Remez' algorithm exchanges a reference set of fixed size because its
subproblem (an interpolation) needs exactly ``n + 2`` points. The subproblem here takes any
number of rows, and keeping every earlier point keeps the discretised feasible sets nested: the
cost is monotone and two peaks cannot hold one another up in turn (a point dropped can let its
peak back up, the cycling the dropping variants must rule out with a convexity this problem
lacks). The price is a few rows per round
(at most :data:`PEAKS_PER_ROW` per row).

The loop stops when no row exceeds its limit on the dense grid by more than
:data:`dualdob.tuning.problem.DENSE_TOLERANCE` (1e-3 dB for a dB row, 1e-3 of the limit for a
ratio row), or after ``rounds`` re-solves (:data:`EXCHANGE_ROUNDS`, 6), or when the warm-started
solve finds no point feasible on the enlarged grid (the last feasible point is kept). A design
that still exceeds the tolerance then is refused by the tuner (``--force`` writes it, marked).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dualdob.constraints import label_of

from .families import Theta
from .problem import DENSE_TOLERANCE, N_DENSE, Evaluation, TuneContext, dense_goals, evaluate, excess, wide_frequencies
from .runoptions import EXCHANGE_ROUNDS
from .search import refine

__all__ = ["EXCHANGE_ROUNDS", "JOIN_FRACTION", "PEAKS_PER_ROW", "N_REFINE", "Excess", "Violations", "ExchangeRecord",
           "Exchanged", "violations", "hold_between_points"]

#: A local maximum joins the grid when it is beyond its limit by more than this fraction of
#: :data:`DENSE_TOLERANCE`: the loop aims below the tolerance, so that a design it stops with
#: keeps a margin to the refusal.
JOIN_FRACTION = 0.1
#: Local maxima of one row that join per round at most (the largest).
PEAKS_PER_ROW = 8
#: Points between a peak's two dense neighbours on which its maximiser is refined.
N_REFINE = 21


@dataclass(frozen=True)
class Excess:
    """A row's worst point on the dense grid: its value and limit (the row's unit), where [Hz],
    and how far beyond the limit (:func:`dualdob.tuning.problem.excess`; negative: within)."""

    constraint: str
    value: float
    limit: float
    freq_hz: float
    excess: float
    unit: str

    def to_dict(self) -> dict[str, Any]:
        return {"constraint": label_of(self.constraint), "value": self.value, "limit": self.limit,
                "freq_hz": self.freq_hz, "excess": self.excess, "unit": self.unit}

    def describe(self) -> str:
        """``'<label>' reaches 0.5016 dB against the limit 0.5 dB at 5.441 Hz``."""
        u = " dB" if self.unit == "dB" else ""
        return (f"'{label_of(self.constraint)}' reaches {self.value:.5g}{u} against the limit {self.limit:.5g}{u} at "
                f"{self.freq_hz:.4g} Hz")


@dataclass(frozen=True)
class Violations:
    """What a dense check of one point finds: the worst row and the points to add.

    Attributes
    ----------
    worst : Excess or None
        The row furthest beyond its limit (or closest to it), over every imposed row.
    by_row : dict of str to Excess
        Each constrained row's worst point.
    peaks_hz : ndarray
        The refined local maxima above the join threshold [Hz].
    """

    worst: Excess | None
    by_row: dict[str, Excess]
    peaks_hz: np.ndarray


@dataclass
class ExchangeRecord:
    """What the exchange loop did (design.json ``dense_check``).

    Attributes
    ----------
    rounds : int
        Re-solves run.
    round_limit : int
    points_hz : list of float
        Every exchange point added [Hz], sorted.
    history : list of float
        The worst excess on the dense grid before the first round and after each.
    before, after : Excess or None
        The worst row before the loop and at its end.
    converged : bool
        No row beyond :data:`DENSE_TOLERANCE` at the end.
    stopped : str
        Why the loop ended.
    cost_before_db, cost_after_db : float
        The objective before and after the loop [dB].
    """

    rounds: int = 0
    round_limit: int = EXCHANGE_ROUNDS
    points_hz: list[float] = field(default_factory=list)
    history: list[float] = field(default_factory=list)
    before: Excess | None = None
    after: Excess | None = None
    converged: bool = True
    stopped: str = ""
    cost_before_db: float = float("nan")
    cost_after_db: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {"exchange_rounds": self.rounds, "exchange_round_limit": self.round_limit,
                "exchange_points_hz": [float(f) for f in self.points_hz],
                "exchange_history": [float(h) for h in self.history],
                "exchange_stopped": self.stopped, "converged": self.converged,
                "worst_before": self.before.to_dict() if self.before is not None else None,
                "worst_after": self.after.to_dict() if self.after is not None else None,
                "cost_change_db": float(self.cost_after_db - self.cost_before_db)}


@dataclass
class Exchanged:
    """The exchange loop's end: the context with its exchange points, the point, its evaluation there."""

    ctx: TuneContext
    theta: Theta
    x: np.ndarray
    y: np.ndarray
    evaluation: Evaluation
    record: ExchangeRecord
    slsqp_iterations: int = 0
    evaluations: int = 0


def _local_maxima(d: np.ndarray, e: np.ndarray, floor: float) -> np.ndarray:
    """Positions (into ``d``) of the local maxima of ``e`` above ``floor``; ``d`` are increasing
    indices of the dense grid, and a gap in them (the row has no point there) is an edge."""
    if not d.size:
        return np.zeros(0, int)
    prev_ok = np.ones(d.size, bool)
    next_ok = np.ones(d.size, bool)
    adj = np.diff(d) == 1
    prev_ok[1:] = ~adj | (e[1:] >= e[:-1])
    next_ok[:-1] = ~adj | (e[:-1] > e[1:])   # a flat top counts once, at its last point
    return np.flatnonzero(prev_ok & next_ok & (e > floor))


def violations(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray, *, n: int = N_DENSE,
               join: float = JOIN_FRACTION * DENSE_TOLERANCE) -> Violations:
    """The dense check of ``(theta, x, y)`` on ``n`` points and where each row peaks above ``join``.

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> from dualdob.tuning import TuneSpec
    >>> from dualdob.tuning.run import context_for
    >>> ctx = context_for(load_platform(), TuneSpec(family="paper"))
    >>> v = violations(ctx, Theta(40.0, 1.0, 0.02), np.zeros(1), np.zeros(1), n=2000)   # three loops
    >>> v.worst.excess < 0, v.peaks_hz.size
    (True, 0)
    """
    f = wide_frequencies(ctx.nyquist_hz, n)
    goals = dense_goals(ctx, f)
    t = goals.point(ctx.family, th, x, y).terms
    seg = goals.segments["wide"]
    by_row: dict[str, Excess] = {}
    windows: list[tuple[int, int]] = []     # (row position, dense index of the peak)
    for k, r in enumerate(goals.rows):
        if not (r.active and r.pts.size):
            continue
        v = r.value(t)
        e = excess(v, r.limit, r.unit)
        i = int(np.argmax(e))
        if r.id not in by_row or e[i] > by_row[r.id].excess:
            by_row[r.id] = Excess(r.id, float(v[i]), float(r.limit[i]), float(goals.f_hz[r.pts[i]]), float(e[i]), r.unit)
        on = (r.pts >= seg.start) & (r.pts < seg.stop)
        d, ed = r.pts[on] - seg.start, e[on]
        pk = _local_maxima(d, ed, join)
        pk = pk[np.argsort(-ed[pk])][:PEAKS_PER_ROW]
        windows += [(k, int(d[j])) for j in pk]
    worst = max(by_row.values(), key=lambda q: q.excess, default=None)
    return Violations(worst, by_row, _refined_peaks(ctx, th, x, y, f, windows, goals.rows))


def _refined_peaks(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray, f: np.ndarray,
                   windows: list[tuple[int, int]], rows: list[Any]) -> np.ndarray:
    """Each window's row maximised on :data:`N_REFINE` points between the peak's dense neighbours [Hz]
    (one evaluation of every window at once)."""
    if not windows:
        return np.zeros(0)
    nb = [(f[max(i - 1, 0)], f[min(i + 1, f.size - 1)]) for _, i in windows]
    fine = np.concatenate([np.geomspace(a, b, N_REFINE) for a, b in nb])
    goals = dense_goals(ctx, fine)
    t = goals.point(ctx.family, th, x, y).terms
    seg = goals.segments["wide"]
    # rows are matched by id: a row with no point on the fine grid is left out of its goal set
    by_id = {r.id: r for r in goals.rows}
    out = [np.zeros(0)]
    for j, (k, _) in enumerate(windows):
        r = by_id.get(rows[k].id)
        if r is None:
            continue
        lo = seg.start + j * N_REFINE
        on = (r.pts >= lo) & (r.pts < lo + N_REFINE)
        if np.any(on):
            e = excess(r.value(t)[on], r.limit[on], r.unit)
            out.append(np.array([goals.f_hz[r.pts[on][int(np.argmax(e))]]]))
    return np.unique(np.concatenate(out))


def hold_between_points(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray, *,
                        rounds: int = EXCHANGE_ROUNDS, iters: int = 200, tau: float = 0.1) -> Exchanged:
    """The exchange loop (module docstring) from a point feasible on ``ctx``'s grids.

    Parameters
    ----------
    ctx : TuneContext
    th, x, y
        The refined point (feasible on ``ctx``).
    rounds : int
        Re-solves at most (0: only the dense check).
    iters, tau
        SLSQP iterations and working-set slack of each re-solve (:func:`dualdob.tuning.search.refine`).

    Returns
    -------
    Exchanged
        The context with the exchange points (the one the returned point is feasible on), the
        point, its evaluation on that context and the :class:`ExchangeRecord`.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    ev = evaluate(ctx, th, x, y)
    viol = violations(ctx, th, x, y)
    rec = ExchangeRecord(round_limit=int(rounds), before=viol.worst, cost_before_db=ev.cost_db,
                         history=[viol.worst.excess if viol.worst is not None else -np.inf])
    nit = nfev = 0
    pts = np.asarray(ctx.exchange_hz, float)
    while True:
        if viol.worst is None or viol.worst.excess <= DENSE_TOLERANCE:
            rec.stopped = "every row within the tolerance on the dense grid"
            break
        if rec.rounds >= rounds:
            rec.stopped = f"round limit {rounds}"
            break
        if not viol.peaks_hz.size:    # beyond the tolerance where no dense point of the row is (cannot add a cut)
            rec.stopped = "no local maximum to add"
            break
        cand_pts = np.unique(np.concatenate([pts, viol.peaks_hz]))
        nctx = ctx.with_exchange(cand_pts)
        r = refine(nctx, nctx.goals, th, x, y, total_iter=iters, tau=tau)
        nit, nfev = nit + r.nit, nfev + r.nfev
        nev = evaluate(nctx, r.theta, r.x, r.y)
        rec.rounds += 1
        if not nev.feasible:
            rec.stopped = "the warm-started solve found no point feasible on the enlarged grid"
            break
        ctx, th, x, y, ev, pts = nctx, r.theta, np.asarray(r.x, float), np.asarray(r.y, float), nev, cand_pts
        viol = violations(ctx, th, x, y)
        rec.history.append(viol.worst.excess if viol.worst is not None else -np.inf)
    rec.after = viol.worst
    rec.converged = viol.worst is None or viol.worst.excess <= DENSE_TOLERANCE
    rec.points_hz = sorted(float(v) for v in pts)
    rec.cost_after_db = ev.cost_db
    return Exchanged(ctx, th, x, y, ev, rec, nit, nfev)
