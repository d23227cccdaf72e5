r"""Screening of the paper family on a coarse grid: where the local refinement starts.

Nominally (``Ga = Ga~`` up to the half-sample hold) ``Den`` does not depend on ``Cfa``, so
``20 log10 |E_dual/E_0| = 20 log10 |Da| + 20 log10 |Dp/(Den E_0)|`` with ``Den`` taken at
``Cfa = 0``: a sum of a Cfa part (grid over ``f_fa, xi_fa, Kfa``) and a Cfp part (grid over
``T2, 1 - Kp``). The band cost of every pair is then a sum of two means, and the pointwise
rejection bounds are checked for every pair by broadcasting. The small-gain and
``|1 - Ga~ Cfa|`` rows separate too. The survivors are re-evaluated exactly by the refinement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualdob.loops.algebra import Grid, in_band, loop_terms

from .families import THETA_BOUNDS, PaperFamily, Theta
from .problem import TuneContext

__all__ = ["Start", "screen_paper_family"]


@dataclass(frozen=True)
class Start:
    """A start of the local refinement: ``theta`` and the linear coefficients, either in the
    run's family or in the paper family's coordinates (one coefficient each, embedded exactly)."""

    name: str
    theta: Theta
    x: np.ndarray
    y: np.ndarray
    screened_cost_db: float = float("nan")


def screen_paper_family(ctx: TuneContext, n_f: int = 14, n_xi: int = 7, n_T2: int = 10,
                        n_lin: int = 12, keep: int = 6) -> list[Start]:
    """Joint screening of the paper family on a coarse grid, best distinct candidates first
    (see the module docstring).

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> from dualdob.tuning.run import context_for
    >>> from dualdob.tuning.problem import TuneSpec
    >>> starts = screen_paper_family(context_for(load_platform(), TuneSpec(family="paper")), keep=2)
    >>> len(starts), starts[0].name
    (2, 'screen #1')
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
    g: Grid = Grid.concat([ctx.band, ctx.wide])
    s = g.s
    f_all = g.f_hz
    nb = len(ctx.band.w)
    lim_ratio = np.where(in_band(f_all, sp.band_hz), sp.max_inband_excess_db, sp.out_band_tol_db)
    logP3 = 20 * np.log10(np.abs(g.P3))
    lim_dual = np.minimum(lim_ratio, sp.peak_db + logP3)     # 20log10|Da| + 20log10|H/E0| <= lim_dual
    sgb = 1.0 - sp.small_gain_margin
    att = (g.Gam.real >= 0) & in_band(f_all, (0.0, sp.band_hz[1]))
    check_att = np.isfinite(sp.acc_dob_limit) and bool(att.any())
    # Cfa candidates
    LA, CA, TA = [], [], []
    for f in fs:
        for xi in xis:
            th = Theta(float(f), float(xi), 0.02)
            da = loop_terms(g, pf.cfa_resp(th, s) @ xl[None, :], 0.0).Da       # (K, m)
            ok = np.ones(len(xl), bool)
            if check_att:
                ok &= np.max(np.abs(da[att]), axis=0) <= sp.acc_dob_limit
            lda = 20 * np.log10(np.abs(da)).T                                  # (m, K)
            for j in np.nonzero(ok)[0]:
                LA.append(lda[j])
                CA.append(float(lda[j][:nb].mean()))
                TA.append((float(f), float(xi), xl[j]))
    # Cfp candidates (Cfa = 0, so A = A0)
    LH, CH, TH = [], [], []
    for T2 in T2s:
        th = Theta(20.0, 1.0, float(T2))
        t = loop_terms(g, 0.0, pf.cfp_resp(th, s) @ yl[None, :])
        h = 20 * np.log10(np.abs(t.Dp / t.Den * g.P3[:, None])).T
        ok = np.max(np.abs(t.sg_p) / np.abs(t.P0), axis=0) <= sgb
        for j in np.nonzero(ok)[0]:
            LH.append(h[j])
            CH.append(float(h[j][:nb].mean()))
            TH.append((float(T2), yl[j]))
    LA_, LH_ = np.array(LA), np.array(LH)
    CA_, CH_ = np.array(CA), np.array(CH)
    TA_idx, TH_idx = np.arange(len(LA_)), np.arange(len(LH_))
    if len(LA_) and len(LH_):
        # exact pruning: a Cfa candidate with LA + min_h LH above the bound somewhere has no
        # feasible partner (and likewise for Cfp); the in-band depth floor prunes the other way
        lim_depth = -sp.max_inband_depth_db if np.isfinite(sp.max_inband_depth_db) else -np.inf
        okA = (np.all(LA_ + LH_.min(axis=0) <= lim_dual, axis=1)
               & np.all(LA_[:, :nb] + LH_[:, :nb].max(axis=0) >= lim_depth, axis=1))
        okH = (np.all(LH_ + LA_.min(axis=0) <= lim_dual, axis=1)
               & np.all(LH_[:, :nb] + LA_[:, :nb].max(axis=0) >= lim_depth, axis=1))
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
    out: list[Start] = []
    seen = set()
    for c, ia, ih in best:
        f, xi, xa = TA[TA_idx[ia]]
        T2, ya = TH[TH_idx[ih]]
        key = (f, xi, T2)
        if key in seen:
            continue
        seen.add(key)
        out.append(Start(f"screen #{len(out) + 1}", Theta(f, xi, T2), np.array([xa]), np.array([ya]), c))
        if len(out) >= keep:
            break
    return out
