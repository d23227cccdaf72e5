"""What ``dualdob tune`` prints of the design it wrote: lines rendered from the design record.

Every figure comes from the :class:`dualdob.designdoc.DesignRecord` that design.json is written
from, except the solver's timing and certificate status, which come from the run itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dualdob.constraints import label_of
from dualdob.designdoc import BREAK_POINTS, DesignRecord
from dualdob.firmware.realisability import REFUSE_FACTOR

__all__ = ["summary_lines"]


def summary_lines(rec: DesignRecord, run: Any, platform_name: str, flag_of: Any) -> list[str]:
    """The printout of a tune, one string per line.

    Parameters
    ----------
    rec : DesignRecord
        The design record (what design.json holds).
    run : dualdob.tuning.TuneRun
        The run (compensator coefficients, solver timing and certificate).
    platform_name : str
    flag_of : callable
        A :class:`dualdob.tuning.TuneSpec` field to the command's flag (named on the search box line).
    """
    r = run.result
    band = rec.inputs.band_hz if rec.inputs is not None else None
    obj = rec.objective
    lo, hi = band if band is not None else (float("nan"), float("nan"))
    out = [f"platform {platform_name}; family {rec.family}; band {lo:g}-{hi:g} Hz"]
    for k in ("Cfa", "Cfp"):
        tf = getattr(r.design, k)
        out.append(f"{k} = {np.array2string(tf.num, precision=5)} / {np.array2string(tf.den, precision=5)}")
    out.append(f"band-average 20log10|E_dual/E_0| = {obj.band_average_db:+.2f} dB, worst in band {obj.worst_inband_db:+.2f} dB "
               f"at {obj.worst_inband_freq_hz:.3g} Hz" + (f"; minimised: LOS jitter {obj.minimised_db:+.2f} dB over three "
                                                         "loops" if obj.minimised == "jitter" else ""))
    pap = obj.paper_design
    if pap is not None:
        out.append(f"paper's design on the same metric: {pap.band_average_db:+.2f} dB, worst {pap.worst_inband_db:+.2f} dB ("
                   + ("feasible" if pap.feasible_under_spec else
                      "violates: " + ", ".join(sorted(label_of(k) for k in pap.violated)))
                   + ")")
    out += _noise_and_goals(rec)
    out += _solver(r)
    out += _constraints(rec)
    out += _active_and_optimality(rec, r.inner.cone is not None, flag_of)
    return out


def _noise_and_goals(rec: DesignRecord) -> list[str]:
    out = []
    pn = rec.predicted_noise
    out.append(f"predicted LOS RMS from sensor white noise ({pn.record_s:g} s record): {pn.tuned.rms_urad:.2f} urad "
               f"(three loops {pn.three_loops.rms_urad:.2f}"
               + (f", paper's design {pn.paper_design.rms_urad:.2f}" if pn.paper_design is not None else "")
               + (f"; {pn.increase_db:+.2f} dB over three loops)" if pn.increase_db is not None
                  else "; the platform's sensors have no white noise)"))
    dm = rec.disk_margins

    def margins(s: Any) -> str:
        return " / ".join(f"{s.point(p).gain_margin_db:.2f} dB {s.point(p).phase_margin_deg:.1f} deg" for p in BREAK_POINTS)
    out.append(f"disk margins u / r_a / v: {margins(dm.design)} (goal {margins(dm.goal)})")
    ao, co = rec.fallback.acc_only, rec.fallback.cfa_off
    out.append(f"fallbacks: ACC-DOB alone (Cfp = 0) worst in band {ao.design.worst_db:+.2f} dB over three loops at "
               f"{ao.design.freq_hz:.3g} Hz" + (f" (paper {ao.paper.worst_db:+.2f} dB)" if ao.paper is not None else "")
               + (f"; Cfa = 0: {'stable' if co.stable else 'UNSTABLE'}" if co is not None else ""))
    fw = rec.firmware
    if fw is not None and fw.checks:
        worst = max(fw.checks, key=lambda c: (c.error or float("inf")) / c.bound)
        within = worst.error is not None and worst.error <= worst.bound
        verdict = ("within its bound" if within else
                   f"above its bound {worst.bound:.3g} but within the refusal bound {REFUSE_FACTOR * worst.bound:.3g}: "
                   "export writes it with a warning")
        box = rec.notch_box_hz
        out.append(f"firmware {fw.format}: passes export's check; worst {worst.filter} {worst.realisation} "
                   f"{worst.error:.3g} of the output peak, {verdict}; notch box {box[0]:.3g}-{box[1]:.3g} Hz")
    if rec.jitter is not None:
        out.append("jitter budget [urad RMS] (total = disturbance + accel + gyro + ccd):")
        for k, b in rec.jitter.budgets.items():
            pu = b.parts_urad
            out.append(f"  {k:24s} {b.total_urad:7.2f} = " + " + ".join(f"{pu[c]:.2f}" for c in
                                                                     ("disturbance", "accel white", "gyro white", "ccd")))
    return out


def _solver(r: Any) -> list[str]:
    inner = r.inner
    cone = inner.cone
    if cone is None:
        return [f"solver: scipy SLSQP; certificate: {inner.method}, status {inner.status}, "
                f"{r.outer_evaluations} refinements and certifications, {r.time_s:.2f} s"]
    ag = cone.agreement
    out = [f"solver: scipy SLSQP finds the design ({r.outer_evaluations} refinements and certifications, "
           f"{r.time_s:.2f} s); certified by one cone program (cvxpy + CLARABEL, {cone.status}, "
           f"{cone.working_set} of {cone.rows_total} rows, solve {cone.solve_time_s:.2f} s) whose duals "
           + (f"satisfy the exact problem's stationarity as the KKT multipliers (scipy nnls) do (residual "
              f"{ag['cone_stationarity_residual']:.2g}, tolerance {ag['rtol']:g}); they split nearly parallel rows "
              f"differently (largest difference {ag['max_rel_diff']:.2g} of the largest): the multipliers are not "
              "unique" if ag.get("agree_by") == "stationarity" else
              f"agree with the KKT multipliers of the exact problem (scipy nnls; largest difference "
              f"{ag['max_rel_diff']:.2g} of the largest, tolerance {ag['rtol']:g})" if ag.get("agree") else
              "cannot be compared with the KKT multipliers of the exact problem (scipy nnls): an active goal "
              "has no cone form" if ag.get("active_without_cone_form") else
              "DISAGREE with the KKT multipliers of the exact problem (scipy nnls)")
           + f"; KKT stationarity residual {inner.kkt.residual:.2g}"]
    if cone.no_cone_form:
        out.append("  no cone form (KKT multiplier only): " + ", ".join(cone.no_cone_form))
    return out


def _constraints(rec: DesignRecord) -> list[str]:
    out = ["constraints (value / limit / margin):"]
    for k, v in rec.constraints.items():
        where = f" at {v.freq_hz:.3g} Hz" if v.freq_hz is not None else ""
        if v.margin is None:
            why = "cannot be bounded there" if v.freq_hz is not None else "reported, not bounded"
            out.append(f"  {label_of(k):48s} {v.value:9.4g}{where} ({why})")
        else:
            out.append(f"  {label_of(k):48s} {v.value:9.4g} / {v.limit:8.4g} / {v.margin:+9.3g} {where}")
    dc = rec.dense_check
    if dc.exceeded:
        out.append(f"dense check ({dc.points} points): between the tuning grid's points " + "; ".join(
            f"{label_of(k)} reaches {dc.values[k].value:.4g} (limit {dc.values[k].limit:.4g})"
            + (f" at {dc.values[k].freq_hz:.4g} Hz" if dc.values[k].freq_hz is not None else "")
            for k in dc.exceeded))
    else:
        out.append(f"dense check ({dc.points} points): every constraint holds between the tuning grid's points too"
                   + (f" (within {dc.tolerance:g} dB, or {dc.tolerance:g} of a ratio's limit)" if dc.tolerance else ""))
    if dc.exchange_rounds is not None:
        out.append(f"exchange loop: {dc.exchange_rounds} round(s) of at most {dc.exchange_round_limit}, "
                   f"{len(dc.exchange_points_hz)} point(s) added"
                   + (f" at {', '.join(f'{f:.4g}' for f in dc.exchange_points_hz[:6])} Hz" if dc.exchange_points_hz else "")
                   + (" (FORCED: beyond the tolerance)" if dc.forced else ""))
    return out


def _active_and_optimality(rec: DesignRecord, with_cone: bool, flag_of: Any) -> list[str]:
    act = rec.active_constraints
    if with_cone:
        out = ["active (cone dual / KKT multiplier, per unit of the row's slack): " + ("; ".join(
            f"{a.constraint} @ {a.freq_hz[:3]} Hz {a.max_dual:.4g} / "
            + (f"{a.kkt_multiplier:.4g}" if a.kkt_multiplier is not None else "-") for a in act) or "none")]
    else:
        out = ["active: " + ("; ".join(f"{a.constraint} @ {a.freq_hz[:3]} Hz" for a in act) or "none")]
    opt, st = rec.optimality, rec.stability
    if opt.at_bounds:
        out.append("on the search box: " + "; ".join(
            f"{b.coord} = {b.value:g} ({b.bound}{', ' + (flag_of(b.option) or b.option) if b.option else ''})"
            for b in opt.at_bounds))
    cont = st.continuous
    rho = st.spectral_radius if st.spectral_radius is not None else float("nan")
    out.append(f"optimality: first-order check {'passed' if opt.first_order_ok else 'FAILED'}; "
               f"stable: multi-rate discrete loop, spectral radius {rho:.6f} per CCD frame ({st.n_states} states)"
               + (f"; continuous Pade check: {'stable' if cont.stable else 'UNSTABLE'}, max Re(pole) "
                  f"{cont.max_real_part:.3g} rad/s" if cont is not None else ""))
    return out
