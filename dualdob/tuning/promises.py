"""The promise table: each performance and margin constraint on every plant set it was checked on.

Plant sets (the ``plant`` of a :class:`dualdob.designdoc.PromiseCell`):

* ``model``: the nominal model on the tuning grid (the exact evaluation the tuner returns);
* ``dense``: the nominal model on the dense grid (:func:`dualdob.tuning.problem.dense_check`);
* ``measured``: the measured FRF lines of model.json, the lines' ``Ga`` in place of the model's
  in the loop algebra. Checked and reported, not imposed (docs/tuning.md measures why): a line
  carries noise of variance ``E|dH|^2``, so the row holds there when its value minus
  :data:`NOISE_SIGMAS` standard deviations of the noise's effect on it is within the limit. The
  effect is first order: every row is ``c |N| / |M|`` with ``N``, ``M`` affine in ``Ga``, so
  ``d log(N/M) / dGa`` is one complex number per line and the row's standard deviation is
  ``|d log(N/M)/dGa| sqrt(E|dH|^2 / 2)`` in log units (circular complex noise);
* ``region``: :data:`N_DRAWS` plants drawn from ``N(p, C)`` of ``Ga~``'s covariance (seeded,
  :meth:`dualdob.tuning.region.ConfidenceRegion.draws`), on a grid of their own
  (:data:`N_BAND` band points and :data:`N_WIDE_CHECK` wide points, not the tuner's); ``share``
  the fraction of them on which the row holds, ``value`` its worst over them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dualdob.constraints import CONSTRAINTS, PLANT_ROWS
from dualdob.loops.algebra import Grid, frequency_grid, in_band, loop_terms

from .families import Theta
from .problem import N_BAND, TuneContext, plant_rows, wide_frequencies
from .region import region_grid

__all__ = ["promise_table", "measured_rows", "region_rows", "N_DRAWS", "NOISE_SIGMAS", "N_WIDE_CHECK", "SLACK"]

#: Plants drawn from the covariance for the ``region`` cells.
N_DRAWS = 200
#: A measured row holds when ``value - NOISE_SIGMAS sd <= limit`` at every line.
NOISE_SIGMAS = 2.0
#: Wide points of the region cells' grid (the tuner's has 120).
N_WIDE_CHECK = 400
#: A row holds on the model when its margin is at least ``-SLACK`` (the exact evaluation's slack).
SLACK = 1e-6
#: Relative step of the derivative of a measured row in ``Ga`` (the rows are ratios of affine
#: forms in ``Ga``: the forward difference is exact to ``O(step)`` relative, 1e-7 here).
_STEP = 1e-7


def _responses(ctx: TuneContext, w: np.ndarray, th: Theta, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Cfa, Cfp)`` of the design at ``w`` [rad/s]."""
    s = 1j * w
    return ctx.family.cfa_resp(th, s) @ x, ctx.family.cfp_resp(th, s) @ y


def _per_plant_max(v: np.ndarray, pts: np.ndarray, m: int, n_per: int) -> np.ndarray:
    """The largest of ``v`` over each plant's points ``pts`` (plant ``pts // n_per``), ``-inf`` where it has none."""
    A = np.full((m, n_per), -np.inf)
    A[pts // n_per, pts % n_per] = v
    return A.max(axis=1)


def measured_rows(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray) -> dict[str, dict[str, Any]]:
    """Every plant row on the measured FRF lines: ``{id: {value, limit, freq_hz, holds, noise_sd}}``
    (empty without lines).

    ``value`` is the worst line's, ``noise_sd`` the standard deviation of the noise's effect at
    that line (None without the lines' variance: ``holds`` is then ``value <= limit``).
    """
    G = ctx.frf
    if G is None or not len(G.w):
        return {}
    pts = np.arange(len(G.w))
    # the lines are the wide points of every row; those inside the band carry the depth floor too
    # (as band points they would count twice in the in-band excess)
    inb = pts[in_band(G.f_hz, ctx.spec.band_hz)]
    rows = plant_rows(ctx, G, np.zeros(0, int), pts, pts, lambda k: CONSTRAINTS[k], depth=inb)
    cfa, cfp = _responses(ctx, G.w, th, x, y)
    t = loop_terms(G, cfa, cfp)
    var = ctx.frf_var
    t2 = None
    if var is not None:
        G2 = Grid.build(ctx.blocks, G.w, G.Ga * (1 + _STEP))
        t2 = loop_terms(G2, cfa, cfp)
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        if not r.imposed:
            continue
        v = r.value(t)
        lim = r.limit
        sd = np.zeros_like(v)
        if t2 is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                L1 = np.log(t.get(r.num)[r.pts] / t.get(r.den)[r.pts])
                L2 = np.log(t2.get(r.num)[r.pts] / t2.get(r.den)[r.pts])
                dlog = np.abs((L2 - L1) / (_STEP * G.Ga[r.pts]))
                sd_log = dlog * np.sqrt(var[r.pts] / 2)
            sd = sd_log * 20 / np.log(10) if r.unit == "dB" else sd_log * v
            # a line whose term is zero (log -inf) or whose variance is zero has no first-order noise effect
            sd = np.where(np.isfinite(sd), sd, 0.0)
        i = int(np.argmax(v))
        out[r.id] = {"value": float(v[i]), "limit": float(lim[i]), "freq_hz": float(G.f_hz[r.pts[i]]),
                     "holds": bool(np.all(v - NOISE_SIGMAS * sd <= lim + SLACK)),
                     "noise_sd": float(sd[i]) if t2 is not None else None}
    return out


def region_rows(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray, P: np.ndarray | None = None, *,
                n_draws: int = N_DRAWS, seed: int = 0, tol: float = SLACK) -> dict[str, dict[str, Any]]:
    """Every plant row on plants of the confidence region: ``{id: {value, limit, freq_hz, share, n_plants, values}}``.

    ``P`` the plants' parameter vectors (default: ``n_draws`` drawn from the covariance with
    ``seed``; unstable draws left out and counted in ``n_unstable``); ``values`` each plant's
    worst value; a plant holds a row when it exceeds the limit by at most ``tol`` (the row's unit).
    Empty without a confidence region.
    """
    reg = ctx.confidence
    if reg is None:
        return {}
    if P is None:
        P = reg.draws(n_draws, seed)
    ok = np.array([reg.stable(p) for p in P], bool)
    P = P[ok]
    lo, hi = ctx.spec.band_hz
    fb = frequency_grid(lo, hi, N_BAND)
    w = 2 * np.pi * np.concatenate([fb, wide_frequencies(ctx.nyquist_hz, N_WIDE_CHECK)])
    # every drawn plant on one stacked grid: the compensators, which do not depend on the plant, once
    G = region_grid(ctx.blocks, reg, w, P)
    n_per, nb, m = len(w), len(fb), len(P)
    idx = np.arange(m * n_per).reshape(m, n_per)
    band, wide = idx[:, :nb].ravel(), idx[:, nb:].ravel()
    rows = plant_rows(ctx, G, band, wide, np.concatenate([wide, band]), lambda k: CONSTRAINTS[k])
    cfa, cfp = _responses(ctx, w, th, x, y)
    t = loop_terms(G, np.tile(cfa, m), np.tile(cfp, m))
    f_hz = G.f_hz
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        if not r.imposed:
            continue
        v = r.value(t)
        worst = _per_plant_max(v, r.pts, m, n_per)
        over = _per_plant_max(v - r.limit, r.pts, m, n_per)
        i = int(np.argmax(v))
        out[r.id] = {"value": float(v[i]), "limit": float(r.limit[i]), "freq_hz": float(f_hz[r.pts[i]]),
                     "share": float(np.mean(over <= tol)), "n_plants": int(m), "n_unstable": int((~ok).sum()),
                     "values": worst}
    return out


def promise_table(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray, values: dict[str, dict[str, Any]],
                  dense: dict[str, Any]) -> list[dict[str, Any]]:
    """The ``promises`` of design.json: one entry per imposed plant row (and the noise bound).

    Parameters
    ----------
    ctx : TuneContext
    th, x, y : the design's parameters
    values : dict
        The exact evaluation's values by constraint id (``Evaluation.values``).
    dense : dict
        :func:`dualdob.tuning.problem.dense_check`'s result.

    Returns
    -------
    list of dict
        ``{"constraint", "label", "unit", "limit", "cells": [{"plant", "value", "freq_hz", "holds", ...}]}``.

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> from dualdob.tuning.run import context_for
    >>> from dualdob.tuning.problem import TuneSpec, dense_check, evaluate
    >>> ctx = context_for(load_platform(), TuneSpec(family="paper"))
    >>> th, x, y = Theta(40.0, 1.0, 0.02), np.zeros(1), np.zeros(1)     # three loops
    >>> tab = promise_table(ctx, th, x, y, evaluate(ctx, th, x, y).values, dense_check(ctx, th, x, y, n=2000))
    >>> tab[0]["constraint"], [c["plant"] for c in tab[0]["cells"]]
    ('inband_excess', ['model', 'dense'])
    """
    tol = float(dense.get("tolerance", SLACK))
    meas = measured_rows(ctx, th, x, y)
    # the drawn plants are checked between the tuner's grid points, like the dense grid: its tolerance
    reg = region_rows(ctx, th, x, y, tol=tol)
    out = []
    for cid in [*PLANT_ROWS, "noise_increase"]:
        v = values.get(cid)
        if v is None or v.get("limit") is None:
            continue
        c = CONSTRAINTS[cid]
        cells = [{"plant": "model", "value": v["value"], "freq_hz": v.get("freq_hz"), "holds": v["margin"] >= -SLACK}]
        dv = dense.get("values", {}).get(cid)
        if dv is not None and dv.get("margin") is not None:
            cells.append({"plant": "dense", "value": dv["value"], "freq_hz": dv.get("freq_hz"),
                          "holds": dv["margin"] >= -tol, "n_points": int(dense.get("points", 0))})
        if cid in meas:
            m = meas[cid]
            cells.append({"plant": "measured", "value": m["value"], "freq_hz": m["freq_hz"], "holds": m["holds"],
                          "noise_sd": m["noise_sd"]})
        if cid in reg:
            g = reg[cid]
            cells.append({"plant": "region", "value": g["value"], "freq_hz": g["freq_hz"],
                          "holds": g["share"] >= ctx.confidence.level, "share": g["share"], "n_plants": g["n_plants"]})
        out.append({"constraint": cid, "label": c.label, "unit": c.unit, "limit": v["limit"], "cells": cells})
    return out
