"""The pipeline report: one self-contained HTML file of a working folder's results.

It opens with a verdict (stable or not, every constraint met or not, the band figures, the
margins, the predicted jitter, the fit warnings). Then, each present when its input is: identified models (parameters, confidence
intervals, the truth of a simulated sweep, Bode fit and residuals), the design (Cfa, Cfp
parameters, predicted rejection, constraint values and margins, rejection curves of the paper's
and the tuned design in the paper's Fig. 12 style, |1 - Ga~ Cfa|), the time-domain test (paper
Table 1 comparison and Fig. 11-style error traces, simulated here with the verify settings)
and the exported firmware coefficients (second-order sections per filter).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .htmlreport import Callout, Figure, Section, Table, figure_png, render
from dualdob.platform import Design, Platform
from dualdob.plotting import new_figure

__all__ = ["ReportInputs", "build_report", "load_report_inputs", "tf_text", "verdict"]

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
    design_doc : mapping or None
        The raw ``design.json`` object (predicted rejection, constraints, solver).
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


def _g(x: Any, fmt: str = ".5g") -> str:
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, float, np.floating, np.integer)):
        return format(float(x), fmt)
    return str(x)


def _poly(c: Any) -> str:
    """``0.287 s^2 + 8.75 s + 484`` (descending powers of s; zero terms left out)."""
    c = np.asarray(c, dtype=float)
    n = len(c) - 1
    terms = []
    for i, v in enumerate(c):
        pw = n - i
        if v == 0:
            continue
        terms.append(f"{v:.6g}" + ("" if pw == 0 else (" s" if pw == 1 else f" s^{pw}")))
    text = " + ".join(terms) or "0"
    return text.replace("+ -", "- ")


def tf_text(num: Any, den: Any) -> str:
    """A transfer function as text, each polynomial of more than one term in brackets.

    Examples
    --------
    >>> tf_text([0.27, 7.8, 463.0], [1.0, 2.0])
    '(0.27 s^2 + 7.8 s + 463) / (1 s + 2)'
    >>> tf_text([2.0], [0.5, 1.0])
    '2 / (0.5 s + 1)'
    """
    def part(c: Any) -> str:
        text = _poly(c)
        return f"({text})" if (" + " in text or " - " in text) else text
    return f"{part(num)} / {part(den)}"


# ------------------------------------------------------------------------------------------- verdict
@dataclass(frozen=True)
class Check:
    """One line of the verdict: what, whether it holds (None: information only), the figure."""

    what: str
    ok: bool | None
    figure: str


def _analysis(inp: ReportInputs) -> Any:
    from dualdob.tuning.analysis import analyze

    return analyze(inp.platform, inp.design, [1.0, 2.0, 3.0, 10.0])


def verdict(inp: ReportInputs, analysis: Any) -> tuple[str, bool, list[Check]]:
    """The headline and the checks of the report's first section.

    Returns
    -------
    headline : str
    ok : bool
        Stable (both checks) and every constraint met.
    checks : list of Check
    """
    doc = inp.design_doc or {}
    checks: list[Check] = []
    mr, ct = analysis.multirate, analysis.stability
    stable = bool(mr.stable) and bool(ct.stable)
    checks.append(Check("closed loop stable (true plant of the platform file)", stable,
                        f"multi-rate discrete loop: spectral radius {mr.spectral_radius:.6f} per CCD frame; continuous "
                        f"loop with Pade delays: max Re(pole) {ct.max_real_part:.4g} rad/s"))
    st = doc.get("stability")
    if isinstance(st, Mapping) and "stable" in st:
        checks.append(Check("closed loop stable (models the design was tuned on)", bool(st["stable"]),
                            f"spectral radius {_g(st.get('spectral_radius'), '.6f')} per CCD frame"))
    cons = doc.get("constraints") if isinstance(doc.get("constraints"), Mapping) else {}
    bounded = {k: v for k, v in cons.items() if isinstance(v, Mapping) and v.get("margin") is not None}
    violated = sorted(k for k, v in bounded.items() if float(v["margin"]) < -MARGIN_TOL)
    cons_ok = not violated
    if bounded:
        worst = min(bounded, key=lambda k: float(bounded[k]["margin"]))
        fig = (f"{len(bounded) - len(violated)} of {len(bounded)} met; smallest margin {float(bounded[worst]['margin']):+.3g} "
               f"({worst})")
        if violated:
            fig += "; violated: " + ", ".join(violated)
        checks.append(Check("every constraint met (tuning grid)", cons_ok, fig))
    dc = doc.get("dense_check")
    if isinstance(dc, Mapping) and "exceeded" in dc:
        exceeded = list(dc.get("exceeded") or [])
        cons_ok = cons_ok and not exceeded
        checks.append(Check(f"every constraint met between the grid's points ({_g(dc.get('points'), 'g')} points)",
                            not exceeded, "yes" if not exceeded else "exceeded: " + ", ".join(exceeded)))
    obj = doc.get("objective") if isinstance(doc.get("objective"), Mapping) else {}
    band = (doc.get("inputs") or {}).get("options", {}).get("band_hz") if isinstance(doc.get("inputs"), Mapping) else None
    if obj:
        pap = obj.get("paper_design") if isinstance(obj.get("paper_design"), Mapping) else None
        checks.append(Check(f"band figures{f' ({band[0]:g}-{band[1]:g} Hz)' if band else ''}, 20log10|E_dual/E_0|", None,
                            f"band average {_g(obj.get('band_average_db'), '+.2f')} dB, worst in band "
                            f"{_g(obj.get('worst_inband_db'), '+.2f')} dB at {_g(obj.get('worst_inband_freq_hz'), '.3g')} Hz"
                            + (f"; paper's design {_g(pap.get('band_average_db'), '+.2f')} dB (worst "
                               f"{_g(pap.get('worst_inband_db'), '+.2f')} dB)" if pap else "")))
    dm = doc.get("disk_margins")
    if isinstance(dm, Mapping) and dm:
        checks.append(Check("disk margins (design.json)", None, _flat_text(dm)))
    else:
        m = analysis.margins
        checks.append(Check("classical margins, dual-DOB loops (disk margins: not in this design.json)", None, "; ".join(
            f"{k} GM {m[k].gain_margin_db:.2f} dB, PM {m[k].phase_margin_deg:.1f} deg" for k in m)))
    for key in ("fallback", "jitter", "predicted_jitter"):
        if key in doc and doc[key] is not None:
            checks.append(Check(f"{key.replace('_', ' ')} (design.json)", None, _flat_text(doc[key])))
    pn = doc.get("predicted_noise")
    if isinstance(pn, Mapping) and isinstance(pn.get("tuned"), Mapping) and isinstance(pn.get("three_loops"), Mapping):
        checks.append(Check("predicted jitter: LOS RMS from the sensors' white noise", None,
                            f"{_g(pn['tuned'].get('rms_urad'), '.2f')} urad against {_g(pn['three_loops'].get('rms_urad'), '.2f')}"
                            f" urad for three loops ({_g(pn.get('increase_db'), '+.2f')} dB; {_g(pn.get('record_s'), 'g')} s "
                            "record, drift not included)"))
    if inp.model is not None:
        warns = _fit_warnings(inp.model)
        checks.append(Check("identified models without fit warnings", not warns,
                            "none" if not warns else f"{len(warns)} warning(s): see 'Identified models'"))
    ok = stable and cons_ok
    name = inp.design.name if inp.design is not None else "-"
    headline = (f"Design '{name}': {'stable' if stable else 'NOT STABLE'}; "
                + ("every constraint met" if cons_ok and (bounded or dc) else
                   ("no constraint record (not a design.json from dualdob tune)" if not bounded else "constraints NOT met")))
    return headline, ok, checks


def _flat_text(obj: Any, prefix: str = "") -> str:
    if isinstance(obj, Mapping):
        return "; ".join(_flat_text(v, f"{prefix}{k} ") for k, v in obj.items())
    if isinstance(obj, (list, tuple)) and obj and not all(isinstance(v, (int, float)) for v in obj):
        return "; ".join(_flat_text(v, prefix) for v in obj)
    if isinstance(obj, float):
        return f"{prefix}{obj:.4g}"
    return f"{prefix}{obj}"


def _verdict_section(inp: ReportInputs, analysis: Any) -> Section:
    headline, ok, checks = verdict(inp, analysis)
    rows = [[c.what, "-" if c.ok is None else ("yes" if c.ok else "NO"), c.figure] for c in checks]
    return Section("Verdict", (), [Callout(headline, "ok" if ok else "fail", name="verdict"),
                                   Table(["check", "holds", "figures"], rows, name="verdict", text_columns=(0, 1, 2))])


# ------------------------------------------------------------------------------------------- models
def _fit_warnings(m: Any) -> list[str]:
    w = (m.diagnostics or {}).get("warnings") if isinstance(m.diagnostics, Mapping) else None
    return [str(x) for x in w] if isinstance(w, list) else []


def _model_section(inp: ReportInputs) -> Section:
    from dualdob.sysid.plot import fit_figure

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
        quality.append([name, tf_text(fm.tf.num, fm.tf.den) + (f" e^(-{fm.delay_s:.4g} s)" if fm.delay_s else ""),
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
                            "Measured FRF (2-sigma bars), fit, unwrapped phase, and relative residuals", "fit"))
    src = m.source or m.path or ""
    return Section("Identified models", (f"identified from: {src}" if src else
                                         "identified from: not recorded in the model file",), items)


# ------------------------------------------------------------------------------------------- design
def _rejection_figures(inp: ReportInputs) -> list[Figure]:
    from .figures import _responses, draw_acc_dob, draw_rejection, figure_grid_hz, shown_designs

    p = inp.platform
    doc = inp.design_doc or {}
    band = doc.get("inputs", {}).get("options", {}).get("band_hz") if isinstance(doc.get("inputs"), Mapping) else None
    band_t = (float(band[0]), float(band[1])) if band else None
    f = figure_grid_hz(p, 800)
    e0, resp = _responses(p, shown_designs(p, inp.design), f)
    fig, ax = new_figure(1, 1, figsize=(8.0, 4.8))
    draw_rejection(ax[0, 0], f, e0, resp, band_hz=band_t)
    ax[0, 0].set_xlabel("frequency [Hz]")
    out = [Figure(figure_png(fig), "Rejection of three loops, ACC-DOB and Dual-DOB: tuned design solid, paper's dashed",
                  "rejection")]
    fig, ax = new_figure(1, 1, figsize=(8.0, 3.6))
    draw_acc_dob(ax[0, 0], f, resp, band_hz=band_t)
    out.append(Figure(figure_png(fig), "|1 - Ga~ Cfa|: where it exceeds 0 dB the acceleration observer amplifies",
                      "acc_dob"))
    return out


def _design_section(inp: ReportInputs, analysis: Any) -> Section:
    doc = inp.design_doc or {}
    items: list[Any] = []
    paras = []
    d = inp.design
    if d is not None:
        paras.append(f"Cfa = {tf_text(d.Cfa.num, d.Cfa.den)};  Cfp = {tf_text(d.Cfp.num, d.Cfp.den)}")
    obj = doc.get("objective", {})
    if obj:
        paras.append(f"objective: {obj.get('definition', '')} = {_g(obj.get('band_average_db'), '.3f')} dB; worst in band "
                     f"{_g(obj.get('worst_inband_db'), '.3f')} dB at {_g(obj.get('worst_inband_freq_hz'), '.3g')} Hz")
        pap = obj.get("paper_design")
        if isinstance(pap, Mapping):
            paras.append(f"paper design on the same metric: {_g(pap.get('band_average_db'), '.3f')} dB "
                         f"(worst {_g(pap.get('worst_inband_db'), '.3f')} dB)")
    pn = doc.get("predicted_noise")
    if isinstance(pn, Mapping) and isinstance(pn.get("tuned"), Mapping) and isinstance(pn.get("three_loops"), Mapping):
        pd = pn.get("paper_design")
        paras.append(f"predicted line-of-sight RMS from the sensors' white noise ({_g(pn.get('record_s'), 'g')} s record; "
                     f"drift not included): {_g(pn['tuned'].get('rms_urad'), '.3g')} urad, three loops "
                     f"{_g(pn['three_loops'].get('rms_urad'), '.3g')} urad"
                     + (f", paper's design {_g(pd.get('rms_urad'), '.3g')} urad" if isinstance(pd, Mapping) else "")
                     + f" ({_g(pn.get('increase_db'), '+.2f')} dB over three loops)")
    phys = []
    for blk in ("Cfa", "Cfp"):
        for k, v in (doc.get(blk) or {}).items():
            if k not in ("num", "den") and isinstance(v, (int, float)) and not isinstance(v, bool):
                phys.append([f"{blk}.{k}", _g(v)])
    if phys:
        items.append(Table(["parameter", "value"], phys, name="design_params", caption="Compensator parameters"))
    pr = doc.get("predicted_rejection")
    if pr:
        rows = [[_g(f, "g"), _g(a, ".2f"), _g(b, ".2f"), _g(c, ".2f"), _g(c - a, ".2f")]
                for f, a, b, c in zip(pr["freq_hz"], pr["E0_db"], pr["Eacc_db"], pr["Edual_db"])]
        items.append(Table(["f [Hz]", "E0 [dB]", "Eacc [dB]", "Edual [dB]", "Edual - E0 [dB]"], rows,
                           name="predicted_rejection", caption="Predicted rejection (exact loop algebra)"))
    cons = doc.get("constraints")
    if isinstance(cons, Mapping) and cons:
        act = doc.get("active_constraints") if isinstance(doc.get("active_constraints"), list) else []
        active = {a.get("constraint") if isinstance(a, Mapping) else str(a) for a in act}
        rows = []
        for k, v in cons.items():
            if isinstance(v, Mapping):
                met = "-" if v.get("margin") is None else ("yes" if float(v["margin"]) >= -MARGIN_TOL else "NO")
                rows.append([k, _g(v.get("value")), _g(v.get("limit")), _g(v.get("margin")), _g(v.get("freq_hz"), ".4g"),
                             met, "active" if k in active else ""])
        items.append(Table(["constraint", "value", "limit", "margin", "at [Hz]", "met", ""], rows, name="constraints",
                           caption="Constraint values and margins (margin >= 0: satisfied; '-': cannot be bounded there)"))
    if analysis is not None:
        m, m3 = analysis.margins, analysis.margins_three_loop
        rows = [[k, _g(m[k].gain_margin_db, ".2f"), _g(m[k].phase_crossover_hz, ".3g"), _g(m[k].phase_margin_deg, ".2f"),
                 _g(m[k].gain_crossover_hz, ".3g"), _g(m3[k].gain_margin_db, ".2f"), _g(m3[k].phase_margin_deg, ".2f")]
                for k in m]
        items.append(Table(["loop (broken at)", "GM [dB]", "at [Hz]", "PM [deg]", "at [Hz]", "three loops GM [dB]",
                            "three loops PM [deg]"], rows, name="margins",
                           caption="Classical margins of each loop broken at its actuator input, dual-DOB and three loops "
                                   "(exact loop algebra on the platform's true plant)"))
        dm = doc.get("disk_margins")
        if isinstance(dm, Mapping) and dm:
            items.append(Table(["disk margins (design.json)", "value"], _flat_rows(dm), name="disk_margins"))
    items.extend(_rejection_figures(inp))
    return Section("Design", paras, items)


def _flat_rows(obj: Any, prefix: str = "") -> list[list[str]]:
    if isinstance(obj, Mapping):
        out: list[list[str]] = []
        for k, v in obj.items():
            out += _flat_rows(v, f"{prefix}{k}." if isinstance(v, Mapping) else f"{prefix}{k}")
        return out
    return [[prefix.rstrip("."), _g(obj) if not isinstance(obj, (list, tuple)) else ", ".join(_g(v) for v in obj)]]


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
    from dualdob.sim import verify
    from dualdob.sim.plots import STRUCTURE_LABELS, errors_figure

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
    paras = [f"sinusoidal base disturbance, amplitude {_g(amp)} rad; errors in urad after the transient"]
    sec = Section("Time-domain verification (Table 1, Fig. 11 style)", paras,
                  [Table(hdr, rows, name="table1", caption="Line-of-sight error, urad (paper Table 1 layout)"),
                   Table(["setting", "value", "unit"], _settings_rows(st), name="settings", text_columns=(0, 1, 2),
                         caption="Simulation settings"),
                   Figure(figure_png(errors_figure(res)), "Error traces after the transient", "errors")])
    return sec, res


def _firmware_section(inp: ReportInputs) -> Section:
    from dualdob.firmware import build_export

    exp = build_export(inp.platform, inp.design, formats=("f32", "q31"), on_inexact="warn")
    rows = []
    for ef in exp.filters:
        for i, s in enumerate(ef.filter.sos):
            rows.append([ef.key if i == 0 else "", _g(ef.filter.fs_hz, "g") if i == 0 else "", str(i)]
                        + [f"{v:.9g}" for v in s] + [str(ef.filter.delay_samples) if i == 0 else "",
                                                     f"{ef.worst_radius['f64']:.6f}" if i == 0 else ""])
    return Section("Exported firmware coefficients", [
        "Second-order sections in scipy order (b0 b1 b2 a0 a1 a2); CMSIS-DSP arrays negate a1, a2 and drop a0. "
        "Filters as discretised for the firmware (dualdob export)."]
        + [f"Export warning: {w}" for w in exp.warnings],
        [Table(["filter", "fs [Hz]", "stage", "b0", "b1", "b2", "a0", "a1", "a2", "delay [samples]", "pole radius"], rows,
               name="coefficients")])


def build_report(inp: ReportInputs, *, title: str = "dualdob report") -> str:
    """Assemble the HTML report (a string) from ``inp``: the verdict first, then the models, the
    design, the time-domain verification and the firmware coefficients (each when its input is)."""
    from dualdob import __version__

    secs: list[Section] = []
    analysis = _analysis(inp) if inp.design is not None else None
    if analysis is not None:
        secs.append(_verdict_section(inp, analysis))
    if inp.model is not None:
        secs.append(_model_section(inp))
    if inp.design is not None or "paper" in inp.platform.designs:
        secs.append(_design_section(inp, analysis))
    if inp.design is not None:
        secs.append(_verify_section(inp)[0])
        secs.append(_firmware_section(inp))
    return render(title, secs, subtitle=f"dualdob {__version__}; platform {inp.platform.name} ({inp.platform.source})")


def load_report_inputs(platform: Platform, folder: str | Path | None = None, *, model_path: str | None = None,
                       design_path: str | None = None, verify_path: str | None = None,
                       sweep_path: str | None = None) -> ReportInputs:
    """Read the report's inputs from explicit paths or the conventional names in ``folder``
    (``model.json``, ``design.json``, ``verify.json``, ``sweep.h5``); missing files are skipped,
    explicit paths must exist."""
    from dualdob.designfile import load_design
    from dualdob.errors import DualdobInputError
    from dualdob.modelfile import load_model
    from dualdob.sweepfile import read_sweep

    from dualdob.sniff import expect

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

    mp = pick(model_path, "model.json", {"model"}, "--model")
    dp = pick(design_path, "design.json", {"design"}, "--design")
    vp = pick(verify_path, "verify.json", {"verify", "json"}, "--verify")
    sp = pick(sweep_path, "sweep.h5", {"sweep"}, "--sweep")
    model = load_model(mp) if mp else None
    design = load_design(dp) if dp else None
    doc = json.loads(dp.read_text()) if dp else None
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
            raise DualdobInputError(f"{vp}: not a 'dualdob verify --json' result (expected 'rows' with 'freq_hz' "
                                    "and a 'settings' object); rerun dualdob verify --json > verify.json")
        vset = {**vset, "freqs_hz": [float(r["freq_hz"]) for r in rows]}
    truth = read_sweep(sp).truth if sp else None
    return ReportInputs(platform=platform, model=model, truth=truth, design=design, design_doc=doc, verify_settings=vset)
