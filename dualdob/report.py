"""The pipeline report: one self-contained HTML file of a working folder's results.

Sections (each present when its input is): identified models (parameters, confidence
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

from .htmlreport import Figure, Section, Table, figure_png, render
from .platform import Design, Platform
from .plotting import new_figure

__all__ = ["ReportInputs", "build_report"]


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
    """

    platform: Platform
    model: Any = None
    truth: Mapping[str, Any] | None = None
    design: Design | None = None
    design_doc: Mapping[str, Any] | None = None
    verify_settings: Mapping[str, Any] | None = None


def _g(x: Any, fmt: str = ".5g") -> str:
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, float, np.floating, np.integer)):
        return format(float(x), fmt)
    return str(x)


def _model_section(inp: ReportInputs) -> Section:
    from dualdob.sysid.plot import fit_figure

    m = inp.model
    truth = inp.truth or {}
    rows = []
    for name in ("Ga", "Gp"):
        fm = getattr(m, name)
        if fm is None:
            continue
        for k, p in fm.params.items():
            ci = "-" if p.ci95 is None else f"[{p.ci95[0]:.5g}, {p.ci95[1]:.5g}]"
            t = truth.get(k) if name == "Ga" else None
            rows.append([f"{name}.{k}", _g(p.value), p.unit, ci, _g(t) if t is not None else "-"])
    items: list[Figure | Table] = [
        Table(["parameter", "value", "unit", "95 % interval", "truth"], rows, name="params",
              caption="Identified parameters (truth: the simulation's, when the sweep has one)")]
    if any(getattr(m, n) is not None and getattr(m, n).frf is not None for n in ("Ga", "Gp")):
        items.append(Figure(figure_png(fit_figure(m)), "Measured FRF (2-sigma bars), fit, and relative residuals", "fit"))
    return Section("Identified models", (f"model file source: {m.source or '-'}",), items)


def _rejection_figures(inp: ReportInputs) -> list[Figure]:
    from dualdob.tuning.loops import LoopBlocks, hz_to_rad, loop_response

    p = inp.platform
    f = np.logspace(-1, np.log10(p.rates.fast_hz / 2 * 0.8), 800)
    w = hz_to_rad(f)
    designs = []
    if "paper" in p.designs:
        designs.append(("paper", p.design("paper"), "--"))
    if inp.design is not None:
        designs.append((inp.design.name or "tuned", inp.design, "-"))
    resp = [(label, loop_response(LoopBlocks.from_platform(p, d), w), ls) for label, d, ls in designs]
    fig, ax = new_figure(1, 1, figsize=(8.0, 4.8))
    a = ax[0, 0]
    e0 = loop_response(LoopBlocks.from_platform(p, None), w).E0
    a.semilogx(f, 20 * np.log10(np.abs(e0)), color="k", label="three loops (NO-DOB)")
    for label, r, ls in resp:
        a.semilogx(f, 20 * np.log10(np.abs(r.Eacc)), color="tab:blue", ls=ls, label=f"ACC-DOB ({label})")
        a.semilogx(f, 20 * np.log10(np.abs(r.Edual)), color="tab:red", ls=ls, label=f"Dual-DOB ({label})")
    band = (inp.design_doc or {}).get("inputs", {}).get("options", {}).get("band_hz") if inp.design_doc else None
    if band:
        a.axvspan(band[0], band[1], color="0.92", zorder=0)
    a.set_xlabel("frequency [Hz]")
    a.set_ylabel("|theta / theta_d| [dB]")
    a.set_title("Disturbance rejection (Fig. 12 style)")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=8, loc="lower right")
    out = [Figure(figure_png(fig), "Rejection of three loops, ACC-DOB and Dual-DOB: paper design (dashed) and tuned (solid)",
                  "rejection")]
    fig, ax = new_figure(1, 1, figsize=(8.0, 3.6))
    a = ax[0, 0]
    for label, r, ls in resp:
        a.semilogx(f, 20 * np.log10(np.abs(r.Da)), ls=ls, label=label)
    a.axhline(0.0, color="k", lw=0.8, ls=":")
    a.set_xlabel("frequency [Hz]")
    a.set_ylabel("|1 - Ga~ Cfa| [dB]")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=8)
    out.append(Figure(figure_png(fig), "|1 - Ga~ Cfa|: where it exceeds 0 dB the acceleration observer amplifies", "acc_dob"))
    return out


def _design_section(inp: ReportInputs) -> Section:
    doc = inp.design_doc or {}
    items: list[Figure | Table] = []
    paras = []
    d = inp.design
    if d is not None:
        paras.append(f"Cfa = {_poly(d.Cfa.num)} / ({_poly(d.Cfa.den)});  Cfp = {_poly(d.Cfp.num)} / ({_poly(d.Cfp.den)})")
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
                rows.append([k, _g(v.get("value")), _g(v.get("limit")), _g(v.get("margin")), _g(v.get("freq_hz"), ".4g"),
                             "active" if k in active else ""])
        items.append(Table(["constraint", "value", "limit", "margin", "at [Hz]", ""], rows, name="constraints",
                           caption="Constraint values and margins (margin >= 0: satisfied)"))
    items.extend(_rejection_figures(inp))
    return Section("Design", paras, items)


def _poly(c: np.ndarray) -> str:
    n = len(c) - 1
    terms = []
    for i, v in enumerate(c):
        pw = n - i
        if v == 0:
            continue
        terms.append(f"{v:.6g}" + ("" if pw == 0 else (" s" if pw == 1 else f" s^{pw}")))
    return " + ".join(terms) or "0"


def _verify_section(inp: ReportInputs) -> tuple[Section, Any]:
    from dualdob.sim import verify
    from dualdob.sim.plots import STRUCTURE_LABELS, errors_figure

    s = dict(inp.verify_settings or {})
    freqs = s.get("freqs_hz") or [1.0, 2.0, 3.0, 10.0]
    amp = float(s.get("amplitude_rad", s.get("amplitude", 1e-2)))
    res = verify(inp.platform, inp.design, freqs, amplitude=amp,
                 duration_s=float(s.get("duration_s", 20.0)), seed=int(s.get("seed", 0)),
                 noise=bool(s.get("noise", True)), keep_traces=True)
    keys = list(STRUCTURE_LABELS)
    rows = [[_g(r.freq_hz, "g")] + [_g(r.rms[k] * 1e6, ".4g") for k in keys] + [_g(r.peak[k] * 1e6, ".4g") for k in keys]
            for r in res.rows]
    hdr = ["f [Hz]"] + [f"RMS {STRUCTURE_LABELS[k]}" for k in keys] + [f"peak {STRUCTURE_LABELS[k]}" for k in keys]
    st = res.settings if hasattr(res, "settings") else {}
    paras = [f"sinusoidal base disturbance, amplitude {_g(amp)} rad; errors in urad after the "
             f"transient; settings {json.dumps(st, default=str)}"]
    sec = Section("Time-domain verification (Table 1, Fig. 11 style)", paras,
                  [Table(hdr, rows, name="table1", caption="Line-of-sight error, urad (paper Table 1 layout)"),
                   Figure(figure_png(errors_figure(res)), "Error traces after the transient", "errors")])
    return sec, res


def _firmware_section(inp: ReportInputs) -> Section:
    from dualdob.firmware import build_export

    exp = build_export(inp.platform, inp.design, formats=("f32", "q31"), on_inexact="warn")
    rows = []
    for ef in exp.filters:
        for i, s in enumerate(ef.filter.sos):
            rows.append([ef.key if i == 0 else "", _g(ef.filter.fs_hz, "g") if i == 0 else "", str(i)]
                        + [f"{v:.9g}" for v in s] + [str(ef.filter.delay_samples) if i == 0 else ""])
    return Section("Exported firmware coefficients", [
        "Second-order sections in scipy order (b0 b1 b2 a0 a1 a2); CMSIS-DSP arrays negate a1, a2 and drop a0. "
        "Filters as discretised for the firmware (dualdob export)."]
        + [f"Export warning: {w}" for w in exp.warnings],
        [Table(["filter", "fs [Hz]", "stage", "b0", "b1", "b2", "a0", "a1", "a2", "delay [samples]"], rows,
               name="coefficients")])


def build_report(inp: ReportInputs, *, title: str = "dualdob report") -> str:
    """Assemble the HTML report (a string) from ``inp``."""
    from dualdob import __version__

    secs: list[Section] = []
    if inp.model is not None:
        secs.append(_model_section(inp))
    if inp.design is not None or "paper" in inp.platform.designs:
        secs.append(_design_section(inp))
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
    from .designfile import load_design
    from .errors import DualdobInputError
    from .modelfile import load_model
    from .sweepfile import read_sweep

    base = Path(folder) if folder else Path(".")

    def pick(explicit: str | None, name: str) -> Path | None:
        if explicit:
            if not Path(explicit).exists():
                raise DualdobInputError(f"{explicit}: file not found")
            return Path(explicit)
        p = base / name
        return p if p.exists() else None

    mp, dp, vp, sp = (pick(model_path, "model.json"), pick(design_path, "design.json"),
                      pick(verify_path, "verify.json"), pick(sweep_path, "sweep.h5"))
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
