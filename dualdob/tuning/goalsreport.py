"""The goal fields of design.json: disk margins, fallback modes, firmware, jitter.

Everything here is recomputed from the design on the exact loop algebra (dense grids), for the
design, the three loops and the platform's paper design, so a report (``dualdob report``) can
show the trades without re-running anything. Field layout: docs/goals.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dualdob.loops.algebra import LoopBlocks, frequency_grid, hz_to_rad, loop_response
from dualdob.loops.diskmargin import BREAK_POINTS, alpha_for_margins, disk_gm_pm, disk_margins
from dualdob.loops.jitter import jitter_budget
from dualdob.platform import Design, Platform

__all__ = ["goals_report", "acc_only_excess"]


def acc_only_excess(platform: Platform, design: Design, band_hz: tuple[float, float], n: int = 2000) -> dict[str, float]:
    """Worst in-band ``20 log10 |E_acc / E_0|`` [dB] (``Cfp = 0``) on ``n`` log points, and where [Hz]."""
    f = frequency_grid(band_hz[0], band_hz[1], n)
    r = loop_response(LoopBlocks.from_platform(platform, design), hz_to_rad(f))
    v = 20 * np.log10(np.abs(r.Eacc / r.E0))
    i = int(np.argmax(v))
    return {"worst_db": float(v[i]), "freq_hz": float(f[i])}


def _jitter(platform: Platform, designs: dict[str, Design | None], psd: Any) -> dict[str, Any]:

    out = {}
    for k, d in designs.items():
        out[k] = jitter_budget(platform, d, psd, label=k).to_dict()
    return out


def goals_report(platform: Platform, design: Design, spec: Any, stability: dict[str, Any] | None = None,
                 paper: Design | None = None, ctx: Any = None) -> dict[str, Any]:
    """The goal fields of design.json (top-level keys of the document).

    Parameters
    ----------
    platform : Platform
        With the nominal models in place (the tuner's ``inputs.platform``).
    design : Design
    spec : TuneSpec
    stability : dict, optional
        ``TuneResult.stability`` (carries the exact check's ``cfa_off`` and ``firmware`` parts).
    paper : Design, optional
        The platform's paper design, evaluated beside.
    ctx : TuneContext, optional
        For the three loops' disk margins and the notch search box of the run.

    Returns
    -------
    dict
        ``{"disk_margins", "fallback", "firmware", "notch_box_hz", "jitter"}`` (layout in
        INTERFACES.md).
    """
    f = frequency_grid(0.01, platform.rates.nyquist_hz, 4000)   # the dense grid of `analyze`
    three = disk_margins(LoopBlocks.from_platform(platform, None), f)
    alpha3 = {p: three[p].alpha for p in BREAK_POINTS}
    goal = spec.disk_alpha(alpha3)
    dm_design = disk_margins(LoopBlocks.from_platform(platform, design), f)
    disk: dict[str, Any] = {
        "rule": ("alpha_p >= alpha(6 dB, 30 deg) = %.4f, or the three loops' own alpha at p when lower"
                 % alpha_for_margins(6.0, 30.0)) if spec.min_disk_gm_db is None and spec.min_disk_pm_deg is None
        else f"alpha_p >= alpha({spec.min_disk_gm_db} dB, {spec.min_disk_pm_deg} deg) as given",
        "goal": {p: {"alpha": a, "gain_margin_db": float(disk_gm_pm(a)[0]), "phase_margin_deg": float(disk_gm_pm(a)[1])}
                 for p, a in goal.items()},
        "design": dm_design.to_dict(), "three_loops": three.to_dict(),
        "met": bool(all(dm_design[p].alpha >= goal[p] * (1 - 1e-6) for p in BREAK_POINTS)),
    }
    acc = {"limit_db": None if not np.isfinite(spec.acc_only_excess_db) else spec.acc_only_excess_db,
           "design": acc_only_excess(platform, design, spec.band_hz)}
    fall: dict[str, Any] = {"acc_only": acc}
    st = stability or {}
    if "cfa_off" in st:
        fall["cfa_off"] = st["cfa_off"]
    if paper is not None:
        disk["paper"] = disk_margins(LoopBlocks.from_platform(platform, paper), f).to_dict()
        acc["paper"] = acc_only_excess(platform, paper, spec.band_hz)
    out: dict[str, Any] = {"disk_margins": disk, "fallback": fall,
                           "firmware": st.get("firmware", {"format": spec.firmware_format, "ok": None})}
    if ctx is not None and getattr(ctx, "bounds", None):
        out["notch_box_hz"] = list(ctx.bounds["f_fa_hz"])
    if spec.disturbance_psd is not None:
        designs: dict[str, Design | None] = {"three loops": None}
        if paper is not None:
            designs["paper"] = paper
        designs[design.name] = design
        out["jitter"] = {"psd": spec.disturbance_psd.to_dict(), "objective": spec.objective,
                         "budgets": _jitter(platform, designs, spec.disturbance_psd)}
    return out
