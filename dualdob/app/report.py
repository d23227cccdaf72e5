"""The pipeline report: one self-contained HTML file of a working folder's results.

It opens with a verdict (stable or not, every constraint met or not, the band figures, and,
when design.json records the tuning goals, one line per goal: disk margins at the
tightest break point against the goal, the ACC-only fallback's worst excess against its limit,
stability with Cfa = 0, the firmware format check's worst realisation against its bound, the
predicted jitter beside the three loops' and the paper's; an older design.json gets the
classical margins instead; then the fit warnings). Then, each present when its input is:
identified models (parameters, confidence intervals, the truth of a simulated sweep, Bode fit
and residuals), the design (Cfa, Cfp parameters, predicted rejection, constraint values and
margins, rejection curves of the paper's and the tuned design in the paper's Fig. 12 style,
|1 - Ga~ Cfa|), robustness and fallback modes (disk-margin table of the three loops, the
paper's and the tuned design against the goal; |E_acc/E_0| with the position observer off),
the jitter budget (stacked bars and their table: design.json's ``jitter`` when tuned with a
disturbance PSD, else the white-noise ``predicted_noise``), the time-domain test (paper Table 1
comparison and Fig. 11-style error traces, simulated here with the verify settings) and the
exported firmware coefficients (second-order sections per filter).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from dualdob import __version__
from dualdob.constraints import label_of
from dualdob.designdoc import (
    BREAK_POINTS,
    DesignRecord,
    DiskMarginPoint,
    DiskMargins,
    DiskMarginSet,
    Fallback,
    Firmware,
    JitterPSD,
    Promise,
)
from dualdob.designfile import load_design, read_design_record
from dualdob.errors import DualdobInputError, Worded, template_of
from dualdob.firmware import InexactRealisationError, build_export, export_notes
from dualdob.loops.analysis import analyze
from dualdob.modelfile import load_model
from dualdob.platform import Design, Platform
from dualdob.platformtoml import format_rational
from dualdob.plotting import new_figure
from dualdob.sim import verify
from dualdob.sim.plots import STRUCTURE_LABELS, errors_figure
from dualdob.sniff import expect
from dualdob.sweepfile import read_sweep
from dualdob.sysid.plot import fit_figure
from dualdob.tuning.problem import N_BAND

from .bandfigures import band_figures
from .figures import (
    Budget,
    design_responses,
    draw_acc_dob,
    draw_rejection,
    fallback_figure,
    figure_grid_hz,
    jitter_figure,
    shown_designs,
)
from .htmlreport import Beside, Callout, Figure, Section, Table, figure_png, render

__all__ = ["ReportInputs", "build_report", "load_report_inputs", "verdict", "goal_verdicts", "band_verdicts",
           "promise_verdict", "promise_rows", "disk_margin_rows", "as_record", "Check", "NO_DESIGN", "PROMISE_PLANTS",
           "PLANT_MODEL", "PLANT_DENSE", "PLANT_MEASURED", "PLANT_REGION", "PLANT_TRUE", "PLANT_NONE"]

#: A constraint counts as met when its margin is at least this (the tuner stops on the boundary of
#: an active constraint, where rounding leaves margins of -1e-9).
MARGIN_TOL = 1e-6


@dataclass(frozen=True)
class ReportInputs:
    """What the report is made of; every part but the platform is optional.

    Attributes
    ----------
    platform : Platform
    model : ModelFile or None
    truth : mapping or None
        ``/truth`` of a simulated sweep (true Ga parameters).
    design : Design or None
        The tuned (or given) design.
    design_doc : DesignRecord, mapping or None
        The ``design.json`` document (predicted rejection, constraints, solver); the report
        reads it as :attr:`record`.
    verify_settings : mapping or None
        ``settings`` of a ``dualdob verify --json`` result (amplitude, duration, seed...).
    verified : VerifyResult or None
        A verification already run with traces (the demo's); without it the report runs one
        with ``verify_settings``.
    """

    platform: Platform
    model: Any = None
    truth: Mapping[str, Any] | None = None
    design: Design | None = None
    design_doc: Mapping[str, Any] | None = None
    verify_settings: Mapping[str, Any] | None = None
    verified: Any = None

    @cached_property
    def record(self) -> DesignRecord:
        """``design_doc`` as a typed record (an empty one without a design.json)."""
        return as_record(self.design_doc)


def as_record(doc: DesignRecord | Mapping[str, Any] | None) -> DesignRecord:
    """A design document as a :class:`DesignRecord` (read from ``{}`` when there is none).

    Raises
    ------
    DesignFileError
        A section of the wrong kind.
    """
    if isinstance(doc, DesignRecord):
        return doc
    return DesignRecord.from_json(doc or {})




def _g(x: Any, fmt: str = ".5g") -> str:
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, float, np.floating, np.integer)):
        return format(float(x), fmt)
    return str(x)


# ------------------------------------------------------------------------------------------- verdict
#: The plants a figure or verdict row is on, as the report names them.
PLANT_MODEL = "model"
PLANT_DENSE = "model, dense grid"
PLANT_MEASURED = "measured FRF"
PLANT_REGION = "confidence region"
PLANT_TRUE = "true plant"
PLANT_NONE = "-"
#: The promise table's plant sets (design.json ``promises[].cells[].plant``) and their column titles.
PROMISE_PLANTS = (("model", "model (tuning grid)"), ("dense", "model (dense grid)"), ("measured", "measured FRF"),
                  ("region", "confidence region"))
#: The verdict's line when there is no design (and what to run).
NO_DESIGN = "no design: run dualdob tune (dualdob tune --model model.json -o design.json), then dualdob report again"


@dataclass(frozen=True)
class Check:
    """One line of the verdict: what, whether it holds (None: information only), the figure, and
    the plant it is on (:data:`PLANT_MODEL`, :data:`PLANT_TRUE`...; :data:`PLANT_NONE`: no plant)."""

    what: str
    ok: bool | None
    figure: str
    plant: str = PLANT_NONE


def _analysis(inp: ReportInputs) -> Any:
    return analyze(inp.platform, inp.design, [1.0, 2.0, 3.0, 10.0])


def verdict(inp: ReportInputs, analysis: Any) -> tuple[str, bool, list[Check]]:
    """The headline and the checks of the report's first section.

    Returns
    -------
    headline : str
    ok : bool
        Every check that holds or fails holds: stable (both checks), every constraint met,
        every goal recorded in design.json met, every promise held, no fit warning.
    checks : list of Check
    """
    doc = inp.record
    checks: list[Check] = []
    mr, ct = analysis.multirate, analysis.stability
    stable = bool(mr.stable) and bool(ct.stable)
    checks.append(Check("closed loop stable (true plant of the platform file)", stable,
                        f"multi-rate discrete loop: spectral radius {mr.spectral_radius:.6f} per CCD frame; continuous "
                        f"loop with Pade delays: max Re(pole) {ct.max_real_part:.4g} rad/s", PLANT_TRUE))
    st = doc.stability
    if st is not None and st.has("stable"):
        checks.append(Check("closed loop stable (models the design was tuned on)", bool(st.stable),
                            f"spectral radius {_g(st.spectral_radius, '.6f')} per CCD frame", PLANT_MODEL))
    bounded = {label_of(k): v for k, v in doc.constraints.items() if v.margin is not None}
    violated = sorted(k for k, v in bounded.items() if float(v.margin) < -MARGIN_TOL)
    cons_ok = not violated
    if bounded:
        checks.append(Check("every constraint met (tuning grid)", cons_ok, _margin_text(bounded, violated), PLANT_MODEL))
    dc = doc.dense_check
    if dc is not None and dc.has("exceeded"):
        exceeded = [label_of(k) for k in dc.exceeded]
        cons_ok = cons_ok and not exceeded
        dense = {label_of(k): v for k, v in dc.values.items() if v.margin is not None}
        fig = _margin_text(dense, exceeded) if dense else ("yes" if not exceeded else "exceeded: " + ", ".join(exceeded))
        checks.append(Check(f"every constraint met between the grid's points ({_g(dc.points, 'g')} points)",
                            not exceeded, fig, PLANT_DENSE))
    checks.extend(band_verdicts(inp))
    goal_checks = goal_verdicts(doc)
    if not any(c.what.startswith("disk margins") for c in goal_checks):
        m = analysis.margins
        checks.append(Check("classical margins, dual-DOB loops (disk margins: not in this design.json)", None, "; ".join(
            f"{k} GM {m[k].gain_margin_db:.2f} dB, PM {m[k].phase_margin_deg:.1f} deg" for k in m), PLANT_TRUE))
    checks.extend(goal_checks)
    goals_ok = all(c.ok is not False for c in goal_checks)
    missed = [c.what.split(" (")[0] for c in goal_checks if c.ok is False]
    pn = doc.predicted_noise
    if doc.jitter is None and pn is not None and pn.tuned is not None and pn.three_loops is not None:
        pd = pn.paper_design
        checks.append(Check("predicted jitter: LOS RMS from the sensors' white noise", None,
                            f"{_g(pn.tuned.rms_urad, '.2f')} urad against {_g(pn.three_loops.rms_urad, '.2f')}"
                            " urad for three loops"
                            + (f", {_g(pd.rms_urad, '.2f')} urad for the paper's design" if pd is not None else "")
                            + f" ({_g(pn.increase_db, '+.2f')} dB; {_g(pn.record_s, 'g')} s "
                            "record, drift not included; no disturbance PSD given)", PLANT_MODEL))
    prom = promise_verdict(doc)
    if prom is not None:
        checks.append(prom)
    if inp.model is not None:
        checks.append(_fit_check(inp.model))
    ok = all(c.ok is not False for c in checks)
    name = inp.design.name if inp.design is not None else "-"
    headline = (f"Design '{name}': {'stable' if stable else 'NOT STABLE'}; "
                + ("every constraint met" if cons_ok and (bounded or (dc is not None and dc.keys != ())) else
                   ("no constraint record (not a design.json from dualdob tune)" if not bounded else "constraints NOT met"))
                + ("" if not goal_checks else ("; every goal met" if goals_ok else "; goal NOT met: " + ", ".join(missed))))
    if prom is not None:
        headline += "; every promise held" if prom.ok is not False else "; a promise NOT held (see 'Promises')"
    fit = [c for c in checks if c.what == _FIT_WHAT and c.ok is False]
    if fit:
        headline += f"; {len(_fit_warnings(inp.model))} fit warning(s) (see 'Identified models')"
    return headline, ok, checks


def _margin_text(values: Mapping[str, Any], violated: list[str]) -> str:
    """``"15 of 16 met; smallest margin -0.02 (label); violated: ..."``."""
    worst = min(values, key=lambda k: float(values[k].margin))
    met = sum(1 for k in values if k not in violated)
    fig = (f"{met} of {len(values)} met; smallest margin {float(values[worst].margin):+.3g} ({worst}"
           + (f", at {float(values[worst].freq_hz):.4g} Hz" if values[worst].freq_hz is not None else "") + ")")
    return fig + ("; violated: " + ", ".join(violated) if violated else "")


def band_verdicts(inp: ReportInputs) -> list[Check]:
    """The band figures, each on its plant: design.json's on the model, then the same figures on
    the platform file's true plant (each design with its own ``Ga~``, ``Gp~``; the paper's: the
    platform file's), both over the tuner's in-band grid.

    The two differ for the paper's design because design.json evaluates the paper's ``Cfa``,
    ``Cfp`` with the identified ``Ga~``, ``Gp~`` in the observers (as the tuned design runs),
    while the platform file's paper design runs with the file's own models.
    """
    doc = inp.record
    obj = doc.objective
    band = _band(doc)
    out = []
    span = f"{band[0]:g}-{band[1]:g} Hz, {N_BAND} log-spaced points" if band else f"{N_BAND} log-spaced in-band points"
    if obj is not None and obj.keys != ():
        pap = obj.paper_design
        out.append(Check(f"band figures on the model ({span}), 20log10|E_dual/E_0|", None,
                         f"band average {_g(obj.band_average_db, '+.2f')} dB, worst in band "
                         f"{_g(obj.worst_inband_db, '+.2f')} dB at {_g(obj.worst_inband_freq_hz, '.3g')} Hz"
                         + (f"; paper's design with this model's Ga~, Gp~ in its observers "
                            f"{_g(pap.band_average_db, '+.2f')} dB (worst {_g(pap.worst_inband_db, '+.2f')} dB)"
                            if pap is not None and pap.keys != () else ""), PLANT_MODEL))
    if band is not None and inp.design is not None:
        b = band_figures(inp.platform, inp.design, band)
        fig = (f"band average {b.band_average_db:+.2f} dB, worst in band {b.worst_db:+.2f} dB at {b.worst_freq_hz:.3g} Hz")
        if "paper" in inp.platform.designs and inp.design.name != "paper":
            bp = band_figures(inp.platform, inp.platform.design("paper"), band)
            fig += (f"; paper's design as the platform file defines it (its own Ga~, Gp~) {bp.band_average_db:+.2f} dB "
                    f"(worst {bp.worst_db:+.2f} dB)")
        out.append(Check(f"band figures on the true plant of the platform file ({span})", None, fig, PLANT_TRUE))
    return out


def promise_verdict(doc: DesignRecord | Mapping[str, Any]) -> Check | None:
    """The verdict line of design.json's promise table (None without one): how many rows hold on
    every plant set they were checked on, and the first that does not, with its plant and value."""
    doc = as_record(doc)
    if not doc.promises:
        return None
    plants = [t for k, t in PROMISE_PLANTS if any(p.on(k) is not None for p in doc.promises)]
    failed = [(p, c) for p in doc.promises for c in p.cells if c.holds is False]
    rows_ok = sum(1 for p in doc.promises if all(c.holds is not False for c in p.cells))
    fig = f"{rows_ok} of {len(doc.promises)} constraints hold on every plant set"
    if failed:
        p, c = failed[0]
        fig += (f"; not held: {p.label or label_of(p.constraint)} on {_plant_title(c.plant)} {_g(c.value, '.4g')}"
                f" (limit {_g(p.limit, '.4g')}) at {_g(c.freq_hz, '.4g')} Hz"
                + (f", on {c.share:.0%} of its plants" if c.share is not None else "")
                + (f" and {len(failed) - 1} more cell(s)" if len(failed) > 1 else ""))
    return Check("every promise held (design.json promise table)", not failed, fig, ", ".join(plants))


def _plant_title(plant: str) -> str:
    return dict(PROMISE_PLANTS).get(plant, plant)


_POINT_NAMES = {"u": "u (acceleration loop input)", "r_a": "r_a (acceleration reference)",
                "v": "v (velocity reference)"}


def _worst_disk_point(dm: DiskMargins) -> str | None:
    """The break point whose alpha is smallest relative to its goal (the tightest one)."""
    des = dm.design
    pts = [p for p in des.points() if des.point(p).alpha is not None]
    if not pts:
        return None
    goal = dm.goal if dm.goal is not None else DiskMarginSet()
    return min(pts, key=lambda p: float(des.point(p).alpha) / float(goal.point(p).alpha or 1.0))


def _gm_pm(x: DiskMarginPoint) -> str:
    return f"GM {_g(x.gain_margin_db, '.2f')} dB / PM {_g(x.phase_margin_deg, '.1f')} deg"


def _empty(r: Any) -> bool:
    """No record, or one read from an empty object."""
    return r is None or r.keys == ()


def _budgets(doc: DesignRecord | Mapping[str, Any]) -> tuple[str, list[Budget]]:
    """The jitter budgets to show: ``(source, [Budget, ...])`` from ``jitter`` (disturbance PSD +
    white noise) when design.json has it, else from ``predicted_noise`` (white noise only)."""
    doc = as_record(doc)
    j = doc.jitter
    if j is not None and j.budgets:
        out = [Budget(str(k), "three_loops" if b.structure == "no_dob" else ("paper" if k == "paper" else "tuned"),
                      float(b.total_urad), {kk: float(v) for kk, v in b.parts_urad.items()}) for k, b in j.budgets.items()]
        psd = j.psd if j.psd is not None else JitterPSD()
        rng = psd.range_hz or [None]
        src = (f"jitter (design.json): base disturbance PSD {Path(str(psd.source if psd.has('source') else '?')).name} "
               f"({psd.quantity if psd.has('quantity') else '?'}, {_g(rng[0], 'g')}-"
               f"{_g((psd.range_hz or [None, None])[-1], 'g')} Hz) through the loop plus the sensors' white noise")
        return src, out
    pn = doc.predicted_noise
    if pn is not None:
        out = []
        for b, label, role in ((pn.three_loops, "three loops", "three_loops"), (pn.paper_design, "paper", "paper"),
                               (pn.tuned, str(doc.name or "tuned"), "tuned")):
            if b is not None and isinstance(b.by_source_urad, Mapping):
                out.append(Budget(label, role, float(b.rms_urad), {kk: float(v) for kk, v in b.by_source_urad.items()}))
        src = Worded(f"predicted_noise (design.json): the sensors' white noise only ({_g(pn.record_s, 'g')} s record, "
                     "drift not included); no disturbance PSD was given to dualdob tune ({tune.disturbance_psd})")
        return src, out
    return "", []


def goal_verdicts(doc: DesignRecord | Mapping[str, Any]) -> list[Check]:
    """Verdict lines of the tuning goals recorded in design.json (none for an older file).

    One line each: disk margins (the tightest break point's GM/PM against its goal), the
    ACC-only fallback (worst in-band excess over three loops against the limit), stability with
    ``Cfa = 0``, the firmware format check (worst realisation error against its bound) and the
    predicted jitter (total, and the three loops' and paper's for comparison).
    """
    doc = as_record(doc)
    out: list[Check] = []
    dm = doc.disk_margins
    if dm is not None and dm.design is not None:
        p = _worst_disk_point(dm)
        if p is not None:
            d = dm.design.point(p)
            gl = dm.goal.point(p) if dm.goal is not None else DiskMarginPoint(keys=())
            t3 = dm.three_loops.point(p) if dm.three_loops is not None else DiskMarginPoint(keys=())
            fig = (f"tightest at {p}: {_gm_pm(d)} at {_g(d.freq_hz, '.3g')} Hz against the goal {_gm_pm(gl)}"
                   f" (alpha {_g(d.alpha, '.3f')} >= {_g(gl.alpha, '.3f')})" if not _empty(gl) else
                   f"tightest at {p}: {_gm_pm(d)} at {_g(d.freq_hz, '.3g')} Hz")
            if not _empty(t3):
                fig += f"; three loops {_gm_pm(t3)}"
            out.append(Check("disk margins met at u, r_a, v (balanced disks)", None if dm.met is None else bool(dm.met), fig,
                             PLANT_MODEL))
    fb = doc.fallback if doc.fallback is not None else Fallback()
    ao = fb.acc_only
    if ao is not None and ao.design is not None:
        d, lim, pap = ao.design, ao.limit_db, ao.paper
        fig = (f"worst in band {_g(d.worst_db, '+.2f')} dB over three loops at {_g(d.freq_hz, '.3g')} Hz"
               + (f" against the limit {lim:+.2f} dB" if lim is not None else " (no limit set)")
               + (f"; paper's design {_g(pap.worst_db, '+.2f')} dB at {_g(pap.freq_hz, '.3g')} Hz" if pap is not None else ""))
        ok = None if lim is None else float(d.worst_db) <= float(lim) + MARGIN_TOL
        out.append(Check("fallback ACC-DOB alone (Cfp = 0) within its limit", ok, fig, PLANT_MODEL))
    co = fb.cfa_off
    if co is not None and co.has("stable"):
        out.append(Check("fallback Cfa = 0 (Cfp on) stable", bool(co.stable),
                         f"multi-rate loop with CFA, CFA_GA zeroed: spectral radius {_g(co.spectral_radius, '.6f')} "
                         "per CCD frame", PLANT_MODEL))
    fw = doc.firmware
    if fw is not None and fw.format:
        out.append(_firmware_verdict(fw))
    src, budgets = _budgets(doc)
    if budgets and doc.jitter is not None:
        tuned = [b for b in budgets if b.role == "tuned"]
        others = [b for b in budgets if b.role != "tuned"]
        fig = (f"{tuned[-1].total_urad:.2f} urad RMS" if tuned else "-") + " against " + ", ".join(
            f"{b.total_urad:.2f} urad for {b.label}" for b in others) + " (disturbance PSD + sensors' white noise)"
        out.append(Check("predicted jitter: LOS RMS, disturbance PSD and white noise", None, fig, PLANT_MODEL))
    return out


def _firmware_verdict(fw: Firmware) -> Check:
    """The verdict line of the firmware format check: the worst realisation against its bound."""
    checks = [c for c in fw.checks if c.bound]
    if checks:
        worst = max(checks, key=lambda c: (float("inf") if c.error is None else float(c.error)) / float(c.bound))
        within = sum(1 for c in checks if c.ok)
        err = worst.error
        fig = (f"{fw.format}: worst {worst.filter if worst.has('filter') else None} "
               f"({worst.realisation if worst.has('realisation') else None}) "
               + (f"{float(err):.3g} of the output peak, {float(err) / float(worst.bound):.2f} x the bound "
                  if err is not None else "not representable, against the bound ")
               + f"{_g(worst.bound, '.2g')} (export refuses above {_g(worst.refuse_above, '.2g')}); "
               f"{within} of {len(checks)} realisations within the bound")
    else:
        fig = f"{fw.format}: " + ("no check recorded" if fw.ok is None else "checked")
    if fw.format == "none":
        fig = Worded("none: no format asked for ({tune.firmware_format} none); export checks its own format")
    return Check(f"firmware format check ({fw.format}) passed", None if fw.ok is None else bool(fw.ok), fig,
                 "- (the filters against float64)")


def _flat_text(obj: Any, prefix: str = "") -> str:
    if isinstance(obj, Mapping):
        return "; ".join(_flat_text(v, f"{prefix}{k} ") for k, v in obj.items())
    if isinstance(obj, (list, tuple)) and obj and not all(isinstance(v, (int, float)) for v in obj):
        return "; ".join(_flat_text(v, prefix) for v in obj)
    if isinstance(obj, float):
        return f"{prefix}{obj:.4g}"
    return f"{prefix}{obj}"


def _verdict_section(inp: ReportInputs, analysis: Any) -> Section:
    """The verdict: its banner green only when every row that can fail holds; amber when only the
    fit warns or there is no design; red when a stability, constraint, goal or promise row fails."""
    if inp.design is None:
        checks = [_fit_check(inp.model)] if inp.model is not None else []
        return Section("Verdict", (), [Callout(NO_DESIGN[0].upper() + NO_DESIGN[1:], "warn", name="verdict"),
                                       _verdict_table(checks)])
    headline, ok, checks = verdict(inp, analysis)
    failed = [c for c in checks if c.ok is False]
    kind = "ok" if ok else ("warn" if all(c.what == _FIT_WHAT for c in failed) else "fail")
    return Section("Verdict", (), [Callout(headline, kind, name="verdict"), _verdict_table(checks)])


def _verdict_table(checks: list[Check]) -> Table:
    rows = [[c.what, "-" if c.ok is None else ("yes" if c.ok else "NO"), c.figure, c.plant] for c in checks]
    return Table(["check", "holds", "figures", "on"], rows, name="verdict", text_columns=(0, 1, 2, 3),
                 caption="on: the plant each row is evaluated on (model: the models the design was tuned on; "
                         "true plant: the platform file's plant, the truth of a simulated platform)")


_FIT_WHAT = "identified models without fit warnings"


def _fit_check(model: Any) -> Check:
    warns = _fit_warnings(model)
    return Check(_FIT_WHAT, not warns, "none" if not warns else f"{len(warns)} warning(s): see 'Identified models'",
                 PLANT_MEASURED)


# ------------------------------------------------------------------------------------------ promises
def promise_rows(promises: list[Promise]) -> list[list[str]]:
    """Rows of the promise table: the constraint, its limit, one cell per plant set of
    :data:`PROMISE_PLANTS` (worst value, where, and ``NO`` where it does not hold; the region's
    share of plants on which it holds), and whether it holds on every set it was checked on.

    Examples
    --------
    >>> from dualdob.designdoc import Promise, PromiseCell
    >>> p = Promise("peak", "peak |E_dual| [dB]", "dB", 6.0, [PromiseCell("model", 5.2, 30.0, True),
    ...     PromiseCell("region", 6.3, 31.0, False, 0.93, 200)])
    >>> promise_rows([p])[0]
    ['peak |E_dual| [dB]', '6', '5.2 at 30 Hz', '-', '-', '6.3 at 31 Hz NO (holds on 93 % of 200)', 'NO']
    """
    rows = []
    for p in promises:
        row = [p.label or label_of(p.constraint), _g(p.limit, ".4g")]
        for key, _ in PROMISE_PLANTS:
            c = p.on(key)
            if c is None:
                row.append("-")
                continue
            text = _g(c.value, ".4g") + (f" at {c.freq_hz:.4g} Hz" if c.freq_hz is not None else "")
            if c.holds is False:
                text += " NO"
            if c.share is not None:
                text += f" (holds on {100 * c.share:.0f} %" + (f" of {c.n_plants})" if c.n_plants else ")")
            row.append(text)
        held = [c.holds for c in p.cells if c.holds is not None]
        row.append("-" if not held else ("yes" if all(held) else "NO"))
        rows.append(row)
    return rows


def _promise_section(inp: ReportInputs) -> Section | None:
    doc = inp.record
    if not doc.promises:
        return None
    table = Table(["constraint", "limit"] + [t for _, t in PROMISE_PLANTS] + ["holds everywhere"],
                  promise_rows(doc.promises), name="promises", text_columns=tuple(range(0, 7)),
                  caption="Each constraint's worst value and where [Hz] on every plant set it was checked on "
                          "(design.json promises; '-': not checked there)")
    return Section("Promises: each constraint on every plant set", [
        "model: the nominal model on the tuning grid; model (dense grid): the same between the grid's points; "
        "measured FRF: the measured lines of model.json; confidence region: plants drawn from the model's "
        "covariance (the share of them on which the row holds)."], [table])


# ------------------------------------------------------------------------------------------- models
def _fit_warnings(m: Any) -> list[str]:
    w = (m.diagnostics or {}).get("warnings") if isinstance(m.diagnostics, Mapping) else None
    return [str(x) for x in w] if isinstance(w, list) else []


def _model_section(inp: ReportInputs) -> Section:
    m = inp.model
    truth = inp.truth or {}
    rows, quality = [], []
    for name in ("Ga", "Gp"):
        fm = getattr(m, name)
        if fm is None:
            continue
        for k, p in fm.params.items():
            ci = "-" if p.ci95 is None else f"[{p.ci95[0]:.5g}, {p.ci95[1]:.5g}]"
            t = truth.get(k) if name == "Ga" else None
            rows.append([f"{name}.{k}", _g(p.value), p.unit, ci, _g(t) if t is not None else "-"])
        q = fm.quality if isinstance(fm.quality, Mapping) else {}
        band = q.get("fit_band_hz")
        quality.append([name, format_rational(fm.tf) + (f" e^(-{fm.delay_s:.4g} s)" if fm.delay_s else ""),
                        f"{band[0]:g}-{band[1]:g}" if band else "-", _g(q.get("chi2_per_dof"), ".3g"),
                        _g(q.get("sampling", "-"))])
    items: list[Any] = [
        Table(["parameter", "value", "unit", "95 % interval", "truth"], rows, name="params",
              caption="Identified parameters (truth: the simulation's, when the sweep has one)"),
        Table(["model", "transfer function", "fit band [Hz]", "chi2/dof", "sampling"], quality, name="fit_quality", text_columns=(0, 1, 4),
              caption="Fitted models and their goodness of fit (chi2/dof near 1: residuals at the stated noise)")]
    warns = _fit_warnings(m)
    if warns:
        items.append(Callout("Fit warnings", "warn", lines=warns, name="fit_warnings"))
    if any(getattr(m, n) is not None and getattr(m, n).frf is not None for n in ("Ga", "Gp")):
        items.append(Figure(figure_png(fit_figure(m)),
                            "Measured FRF (2-sigma bars) and the fitted model, unwrapped phase, and relative residuals", "fit"))
    src = m.source or m.path or ""
    return Section("Identified models", (f"identified from: {src}" if src else
                                         "identified from: not recorded in the model file",), items)


# ------------------------------------------------------------------------------------------- design
def _rejection_figures(inp: ReportInputs) -> list[Figure]:
    p = inp.platform
    band_t = _band(inp.record)
    f = figure_grid_hz(p, 800)
    e0, resp = design_responses(p, shown_designs(p, inp.design), f)
    fig, ax = new_figure(1, 1, figsize=(8.0, 4.8))
    draw_rejection(ax[0, 0], f, e0, resp, band_hz=band_t)
    ax[0, 0].set_xlabel("frequency [Hz]")
    out = [Figure(figure_png(fig), "Rejection of three loops, ACC-DOB and Dual-DOB on the true plant of the platform "
                  "file: tuned design solid (with its own Ga~, Gp~), paper's dashed (with the platform file's)",
                  "rejection")]
    fig, ax = new_figure(1, 1, figsize=(8.0, 3.6))
    draw_acc_dob(ax[0, 0], f, resp, band_hz=band_t)
    out.append(Figure(figure_png(fig), "|1 - Ga~ Cfa| (each design's own Ga~): where it exceeds 0 dB the "
                      "acceleration observer amplifies", "acc_dob"))
    return out


def _design_section(inp: ReportInputs, analysis: Any) -> Section:
    doc = inp.record
    items: list[Any] = []
    paras = []
    d = inp.design
    if d is not None:
        paras.append(f"Cfa = {format_rational(d.Cfa)};  Cfp = {format_rational(d.Cfp)}")
    obj = doc.objective
    if not _empty(obj):
        paras.append(f"objective on the model: {obj.definition or ''} = {_g(obj.band_average_db, '.3f')} dB; worst in band "
                     f"{_g(obj.worst_inband_db, '.3f')} dB at {_g(obj.worst_inband_freq_hz, '.3g')} Hz")
        pap = obj.paper_design
        if pap is not None:
            paras.append(f"paper's design on the same metric and model, with the model's Ga~, Gp~ in its observers: "
                         f"{_g(pap.band_average_db, '.3f')} dB "
                         f"(worst {_g(pap.worst_inband_db, '.3f')} dB)")
    pn = doc.predicted_noise
    if pn is not None and pn.tuned is not None and pn.three_loops is not None:
        pd = pn.paper_design
        paras.append(f"predicted line-of-sight RMS on the model from the sensors' white noise ({_g(pn.record_s, 'g')} s record; "
                     f"drift not included): {_g(pn.tuned.rms_urad, '.3g')} urad, three loops "
                     f"{_g(pn.three_loops.rms_urad, '.3g')} urad"
                     + (f", paper's design {_g(pd.rms_urad, '.3g')} urad" if pd is not None else "")
                     + f" ({_g(pn.increase_db, '+.2f')} dB over three loops)")
    phys = [[f"{blk}.{k}", _g(v)] for blk, c in (("Cfa", doc.Cfa), ("Cfp", doc.Cfp)) if c is not None
            for k, v in c.parameters().items()]
    if phys:
        items.append(Table(["parameter", "value"], phys, name="design_params", caption="Compensator parameters"))
    pr = doc.predicted_rejection
    if not _empty(pr):
        rows = [[_g(f, "g"), _g(a, ".2f"), _g(b, ".2f"), _g(c, ".2f"), _g(c - a, ".2f")]
                for f, a, b, c in zip(pr.freq_hz, pr.E0_db, pr.Eacc_db, pr.Edual_db)]
        items.append(Table(["f [Hz]", "E0 [dB]", "Eacc [dB]", "Edual [dB]", "Edual - E0 [dB]"], rows,
                           name="predicted_rejection", caption="Predicted rejection on the model (exact loop algebra)"))
    if doc.constraints:
        active = {a.constraint for a in doc.active_constraints}
        rows = []
        for k, v in doc.constraints.items():
            met = "-" if v.margin is None else ("yes" if float(v.margin) >= -MARGIN_TOL else "NO")
            rows.append([label_of(k), _g(v.value), _g(v.limit), _g(v.margin), _g(v.freq_hz, ".4g"),
                         met, "active" if label_of(k) in active else ""])
        items.append(Table(["constraint", "value", "limit", "margin", "at [Hz]", "met", ""], rows, name="constraints",
                           caption="Constraint values and margins on the model, tuning grid (margin >= 0: satisfied; '-': "
                                   "cannot be bounded there)"))
    if analysis is not None:
        m, m3 = analysis.margins, analysis.margins_three_loop
        rows = [[k, _g(m[k].gain_margin_db, ".2f"), _g(m[k].phase_crossover_hz, ".3g"), _g(m[k].phase_margin_deg, ".2f"),
                 _g(m[k].gain_crossover_hz, ".3g"), _g(m3[k].gain_margin_db, ".2f"), _g(m3[k].phase_margin_deg, ".2f")]
                for k in m]
        items.append(Table(["loop (broken at)", "GM [dB]", "at [Hz]", "PM [deg]", "at [Hz]", "three loops GM [dB]",
                            "three loops PM [deg]"], rows, name="margins",
                           caption="Classical margins of each loop broken at its actuator input, dual-DOB and three loops "
                                   "(exact loop algebra on the platform's true plant)"))
    items.extend(_rejection_figures(inp))
    return Section("Design", paras, items)


# ------------------------------------------------------------------------------- robustness, jitter
def _band(doc: DesignRecord) -> tuple[float, float] | None:
    return doc.inputs.band_hz if doc.inputs is not None else None


def disk_margin_rows(dm: DiskMargins | Mapping[str, Any]) -> list[list[str]]:
    """Rows u, r_a, v of the disk-margin table: GM [dB] / PM [deg] of the three loops, the
    paper's design, the tuned design and the goal, then whether the tuned design meets it."""
    if not isinstance(dm, DiskMargins):
        dm = DiskMargins.from_json(dm, "disk_margins")
    none = DiskMarginSet(keys=())
    rows = []
    for p in BREAK_POINTS:
        d, gl = (dm.design or none).point(p), (dm.goal or none).point(p)
        if _empty(d):
            continue
        row = [_POINT_NAMES[p]]
        for c in (dm.three_loops, dm.paper, dm.design, dm.goal):
            x = (c or none).point(p)
            row += [_g(x.gain_margin_db, ".2f"), _g(x.phase_margin_deg, ".1f")] if not _empty(x) else ["-", "-"]
        met = "-" if _empty(gl) or d.alpha is None else ("yes" if float(d.alpha) >= float(gl.alpha) * (1 - 1e-6) else "NO")
        rows.append(row + [_g(d.freq_hz, ".3g"), met])
    return rows


def _robustness_section(inp: ReportInputs) -> Section | None:
    doc = inp.record
    dm = doc.disk_margins if not _empty(doc.disk_margins) else None
    fb = doc.fallback if not _empty(doc.fallback) else None
    if dm is None and fb is None:
        return None
    items: list[Any] = []
    paras = []
    if dm is not None:
        paras.append("Balanced disk margins (alpha = 1/max|S - 1/2|) with the loop broken at each point "
                     "(DESIGN.md §9): the gain and phase a loop tolerates together. "
                     + (f"Goal: {dm.rule}." if dm.rule else ""))
        hdr = ["break point"] + ["GM [dB]", "PM [deg]"] * 4 + ["at [Hz]", "meets goal"]
        groups = [("", 1), ("three loops", 2), ("paper's design", 2), ("tuned design", 2), ("goal", 2), ("tuned design", 2)]
        items.append(Table(hdr, disk_margin_rows(dm), name="disk_margins", text_columns=(0, 10), groups=groups,
                           caption="Disk margins at each loop-breaking point on the model (design.json; exact loop "
                                   "algebra, dense grid)"))
    ao = fb.acc_only if fb is not None and not _empty(fb.acc_only) else None
    rows = []
    if ao is not None:
        lim = ao.limit_db
        for x, label in ((ao.design, "tuned design"), (ao.paper, "paper's design")):
            if x is not None:
                met = "-" if lim is None else ("yes" if float(x.worst_db) <= float(lim) + MARGIN_TOL else "NO")
                rows.append([f"ACC-DOB alone (Cfp = 0), {label}", f"worst in band {_g(x.worst_db, '+.2f')} dB at "
                             f"{_g(x.freq_hz, '.3g')} Hz", "-" if lim is None else f"<= {lim:+.2f} dB", met])
    co = fb.cfa_off if fb is not None else None
    if co is not None and co.has("stable"):
        rows.append(["Cfa = 0 (Cfp on), tuned design", f"spectral radius {_g(co.spectral_radius, '.6f')} per CCD frame",
                     "< 1", "yes" if co.stable else "NO"])
    if rows:
        items.append(Table(["fallback mode", "value", "goal", "met"], rows, name="fallback", text_columns=(0, 1, 2, 3),
                           caption="Fallback modes on the model: one observer switched off (sensor lost; design.json)"))
    band = _band(doc)
    if ao is not None and band is not None and inp.design is not None:
        lim = ao.limit_db
        fig = fallback_figure(inp.platform, shown_designs(inp.platform, inp.design), band,
                              limit_db=None if lim is None else float(lim))
        items.append(Figure(figure_png(fig), "ACC-DOB alone (position observer off) on the true plant of the platform "
                            "file: |E_acc/E_0| of the tuned design "
                            "(solid) and the paper's (dashed) against the three loops (0 dB) and the goal's limit over "
                            "the band (shaded), a decade either side", "fallback"))
    return Section("Robustness and fallback modes", paras, items)


_PART_ORDER = ("disturbance", "accel white", "gyro white", "ccd")


def _jitter_section(inp: ReportInputs) -> Section | None:
    src, budgets = _budgets(inp.record)
    if not budgets:
        return None
    parts = [k for k in _PART_ORDER if any(k in b.parts_urad for b in budgets)]
    parts += [k for b in budgets for k in b.parts_urad if k not in parts]
    rows = [[b.label, f"{b.total_urad:.2f}"] + [f"{b.parts_urad[k]:.2f}" if k in b.parts_urad else "-" for k in parts]
            for b in budgets]
    table = Table(["design", "total"] + parts, rows, name="jitter",
                  caption="Jitter [urad RMS]; total = sqrt(sum of the parts' squares)")
    fig = Figure(figure_png(jitter_figure(budgets)),
                 "Jitter budget per design on the model: bar height = total RMS, each segment the contribution's "
                 "share of the variance",
                 "jitter")
    return Section("Jitter budget", [Worded(f"On the model. Source: {template_of(src)}.")], [Beside([fig, table])])


# ------------------------------------------------------------------------------------------- verify
_SETTING_UNITS = {"amplitude_rad": "rad", "duration_s": "s", "transient_s": "s", "fast_hz": "Hz", "ccd_hz": "Hz",
                  "freqs_hz": "Hz"}


def _settings_rows(s: Mapping[str, Any]) -> list[list[str]]:
    rows = []
    for k, v in s.items():
        if isinstance(v, Mapping):
            text = "; ".join(f"{kk}: {_g(vv, '.6g') if not isinstance(vv, Mapping) else _flat_text(vv)}" for kk, vv in v.items())
        elif isinstance(v, (list, tuple)):
            text = ", ".join(_g(x, "g") for x in v)
        else:
            text = _g(v, "g")
        rows.append([k, text, _SETTING_UNITS.get(k, "")])
    return rows


def _verify_section(inp: ReportInputs) -> tuple[Section, Any]:
    s = dict(inp.verify_settings or {})
    freqs = s.get("freqs_hz") or [1.0, 2.0, 3.0, 10.0]
    amp = float(s.get("amplitude_rad", s.get("amplitude", 1e-2)))
    res = inp.verified
    if res is None or not getattr(res, "traces", None):
        res = verify(inp.platform, inp.design, freqs, amplitude=amp,
                     duration_s=float(s.get("duration_s", 20.0)), seed=int(s.get("seed", 0)),
                     noise=bool(s.get("noise", True)), keep_traces=True)
    keys = list(STRUCTURE_LABELS)
    rows = [[_g(r.freq_hz, "g")] + [_g(r.rms[k] * 1e6, ".4g") for k in keys] + [_g(r.peak[k] * 1e6, ".4g") for k in keys]
            for r in res.rows]
    hdr = ["f [Hz]"] + [f"RMS {STRUCTURE_LABELS[k]}" for k in keys] + [f"peak {STRUCTURE_LABELS[k]}" for k in keys]
    st = {**dict(res.settings), "freqs_hz": [r.freq_hz for r in res.rows]}
    paras = [f"simulated on the true plant of the platform file (multi-rate time-domain loop); sinusoidal base "
             f"disturbance, amplitude {_g(amp)} rad; errors in urad after the transient"]
    sec = Section("Time-domain verification (Table 1, Fig. 11 style)", paras,
                  [Table(hdr, rows, name="table1", caption="Line-of-sight error, urad (paper Table 1 layout)"),
                   Table(["setting", "value", "unit"], _settings_rows(st), name="settings", text_columns=(0, 1, 2),
                         caption="Simulation settings"),
                   Figure(figure_png(errors_figure(res)), "Error traces after the transient (simulated on the true plant "
                          "of the platform file)", "errors")])
    return sec, res


def _firmware_section(inp: ReportInputs) -> Section:
    """The coefficients as ``dualdob export`` writes them by default (its target, its checks, the
    CMSIS arrays it leaves out); a design it refuses is said, and shown as ``--allow-inexact`` writes it."""
    intro = ("Second-order sections in scipy order (b0 b1 b2 a0 a1 a2); CMSIS-DSP arrays negate a1, a2 and drop a0. "
             "Filters as discretised for the firmware (dualdob export, default target).")
    paras = [intro]
    try:
        exp = build_export(inp.platform, inp.design, formats=("f32", "q31"))
    except InexactRealisationError as exc:
        paras.append(Worded(f"dualdob export refuses this design: {template_of(exc, of='export')}. Shown as 'dualdob export "
                            "{export.on_inexact}' writes it."))
        exp = build_export(inp.platform, inp.design, formats=("f32", "q31"), on_inexact="warn")
    except DualdobInputError as exc:
        refusal = Worded(f"dualdob export refuses this design: {template_of(exc, of='export')}")
        return Section("Exported firmware coefficients", [intro, refusal])
    rows = []
    for ef in exp.filters:
        for i, s in enumerate(ef.filter.sos):
            rows.append([ef.key if i == 0 else "", _g(ef.filter.fs_hz, "g") if i == 0 else "", str(i)]
                        + [f"{v:.9g}" for v in s] + [str(ef.filter.delay_samples) if i == 0 else "",
                                                     f"{ef.worst_radius['f64']:.6f}" if i == 0 else ""])
    paras += [Worded(f"Export warning: {template_of(w)}") for w in export_notes(exp)]
    return Section("Exported firmware coefficients", paras,
                   [Table(["filter", "fs [Hz]", "stage", "b0", "b1", "b2", "a0", "a1", "a2", "delay [samples]",
                           "pole radius"], rows, name="coefficients")])


def build_report(inp: ReportInputs, *, title: str = "dualdob report",
                 name: Callable[[str], str | None] | None = None) -> str:
    """Assemble the HTML report (a string) from ``inp``: the verdict first, then the models, the
    design and its promises, the time-domain verification and the firmware coefficients (each
    when its input is). Without a design the verdict says so and no design is drawn. A line that
    names an option calls it ``name(field)`` (the command line's flags; default: the field)."""
    secs: list[Section] = []
    analysis = _analysis(inp) if inp.design is not None else None
    secs.append(_verdict_section(inp, analysis))
    if inp.model is not None:
        secs.append(_model_section(inp))
    if inp.design is None:
        secs.append(Section("Design", (NO_DESIGN + ".",)))
    else:
        secs.append(_design_section(inp, analysis))
        secs += [sec for sec in (_promise_section(inp), _robustness_section(inp), _jitter_section(inp))
                 if sec is not None]
        secs.append(_verify_section(inp)[0])
        secs.append(_firmware_section(inp))
    return render(title, secs, subtitle=f"dualdob {__version__}; platform {inp.platform.name} ({inp.platform.source})",
                  name=name)


def load_report_inputs(platform: Platform, folder: str | Path | None = None, *, model_path: str | None = None,
                       design_path: str | None = None, verify_path: str | None = None,
                       sweep_path: str | None = None) -> ReportInputs:
    """Read the report's inputs from explicit paths or the conventional names in ``folder``
    (``model.json``, ``design.json``, ``verify.json``, ``sweep.h5``); missing files are skipped,
    explicit paths must exist."""
    base = Path(folder) if folder else Path(".")

    def pick(explicit: str | None, name: str, kinds: set[str], option: str) -> Path | None:
        if explicit:
            expect(explicit, kinds, f"report {option}")
            return Path(explicit)
        p = base / name
        if not p.exists():
            return None
        expect(p, kinds, "report")
        return p

    mp = pick(model_path, "model.json", {"model"}, "{model_path}")
    dp = pick(design_path, "design.json", {"design"}, "{design_path}")
    vp = pick(verify_path, "verify.json", {"verify", "json"}, "{verify_path}")
    sp = pick(sweep_path, "sweep.h5", {"sweep"}, "{sweep_path}")
    model = load_model(mp) if mp else None
    design = load_design(dp) if dp else None
    doc = read_design_record(dp) if dp else None
    vset = None
    if vp:
        try:
            vdoc = json.loads(vp.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            raise DualdobInputError(f"{vp}: cannot read the verify file ({exc})") from None
        except json.JSONDecodeError as exc:
            raise DualdobInputError(f"{vp}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
        rows = vdoc.get("rows") if isinstance(vdoc, dict) else None
        vset = vdoc.get("settings") if isinstance(vdoc, dict) else None
        if (not isinstance(vset, dict) or not isinstance(rows, list)
                or not all(isinstance(r, dict) and isinstance(r.get("freq_hz"), (int, float)) for r in rows)):
            raise DualdobInputError.on(None, f"{vp}: not a 'dualdob verify {{verify.json}}' result (expected 'rows' with "
                                       "'freq_hz' and a 'settings' object); rerun dualdob verify {verify.json} > verify.json")
        vset = {**vset, "freqs_hz": [float(r["freq_hz"]) for r in rows]}
    truth = read_sweep(sp).truth if sp else None
    return ReportInputs(platform=platform, model=model, truth=truth, design=design, design_doc=doc, verify_settings=vset)
